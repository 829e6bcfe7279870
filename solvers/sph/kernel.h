#pragma once
/// The M4 cubic spline of Mao & Yang 2006 with support radius h (PHYSICS.md §2.1):
/// W = 8/(pi h^3) F(q), q = 2 r / h, F = 1 - 1.5 q^2 + 0.75 q^3 (q <= 1), 0.25 (2 - q)^3
/// (q <= 2), 0 beyond; its integral over space is 1.
#include <algorithm>
#include <cmath>
#include <numbers>

#include "core/types.h"

namespace tide::solvers {

struct CubicKernel {
    Real h = 1;
    Real w0 = 0, g0 = 0;  ///< 8 / (pi h^3) and 16 / (pi h^4)
    Real two_over_h = 0;

    explicit CubicKernel(Real support) : h(support) {
        w0 = Real(8 / std::numbers::pi) / (h * h * h);
        g0 = Real(16 / std::numbers::pi) / (h * h * h * h);
        two_over_h = 2 / h;
    }
    // F = 0.25 (2 - q)^3 - (1 - q)^3 with each cube taken at 0 beyond its knot, which is
    // 1 - 1.5 q^2 + 0.75 q^3 on [0, 1]: no branch on q, whose side a neighbour falls on is
    // a coin toss for the CPU.
    Real value(Real r) const {
        const Real q = r * two_over_h;
        const Real t = std::max(2 - q, Real(0)), u = std::max(1 - q, Real(0));
        return w0 * (Real(0.25) * t * t * t - u * u * u);
    }
    /// grad W = slope(r) d at d = x_i - x_j, |d| = r: W'(r) / r, 0 at r = 0 and beyond h.
    Real slope(Real r) const {
        const Real q = r * two_over_h;
        const Real t = std::max(2 - q, Real(0)), u = std::max(1 - q, Real(0));
        // dF/dq = -0.75 (2 - q)^2 + 3 (1 - q)^2, dq/dr = 2 / h
        return r > 0 ? g0 * (3 * u * u - Real(0.75) * t * t) / r : Real(0);
    }
    /// grad W at d = x_i - x_j, |d| = r.
    Vec3 gradient(const Vec3& d, Real r) const { return slope(r) * d; }
};

}  // namespace tide::solvers
