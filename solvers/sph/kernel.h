#pragma once
/// The M4 cubic spline of Mao & Yang 2006 with support radius h (PHYSICS.md §2.1):
/// W = 8/(pi h^3) F(q), q = 2 r / h, F = 1 - 1.5 q^2 + 0.75 q^3 (q <= 1), 0.25 (2 - q)^3
/// (q <= 2), 0 beyond; its integral over space is 1.
#include <cmath>
#include <numbers>

#include "core/types.h"

namespace tide::solvers {

struct CubicKernel {
    Real h = 1;
    Real w0 = 0, g0 = 0;  ///< 8 / (pi h^3) and 16 / (pi h^4)

    explicit CubicKernel(Real support) : h(support) {
        w0 = Real(8 / std::numbers::pi) / (h * h * h);
        g0 = Real(16 / std::numbers::pi) / (h * h * h * h);
    }
    Real value(Real r) const {
        const Real q = 2 * r / h;
        if (q >= 2) return 0;
        if (q <= 1) return w0 * (1 - Real(1.5) * q * q + Real(0.75) * q * q * q);
        const Real t = 2 - q;
        return w0 * Real(0.25) * t * t * t;
    }
    /// grad W = slope(r) d at d = x_i - x_j, |d| = r: W'(r) / r, 0 at r = 0 and beyond h.
    Real slope(Real r) const {
        const Real q = 2 * r / h;
        if (q >= 2 || !(r > 0)) return 0;
        const Real f = q <= 1 ? -3 * q + Real(2.25) * q * q : -Real(0.75) * (2 - q) * (2 - q);
        return g0 * f / r;
    }
    /// grad W at d = x_i - x_j, |d| = r.
    Vec3 gradient(const Vec3& d, Real r) const { return slope(r) * d; }
};

}  // namespace tide::solvers
