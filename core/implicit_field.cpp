#include "core/implicit_field.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <set>

namespace tide {

Real FieldProfile::value(Real r) const {
    const Real e = thickness, R = scope, k = this->k();
    if (r <= e) return iso + k * (e - r) + nonlinear * (e - r) * (e - r);
    if (r >= R) return 0;
    const Real L = R - e, s = (r - e) / L;
    return iso * (2 * s * s * s - 3 * s * s + 1) - k * L * (s * s * s - 2 * s * s + s);
}

Real FieldProfile::derivative(Real r) const {
    const Real e = thickness, R = scope, k = this->k();
    if (r <= e) return -k - 2 * nonlinear * (e - r);
    if (r >= R) return 0;
    const Real L = R - e, s = (r - e) / L;
    return (iso * (6 * s * s - 6 * s) - k * L * (3 * s * s - 4 * s + 1)) / L;
}

bool FieldProfile::admissible() const {
    return thickness < scope && k() * (scope - thickness) <= 3 * iso;
}

Real Attenuation::rise_end() const { return std::min(2 * peak / k, width / 2); }

Real Attenuation::value(Real x) const {
    if (x <= 0 || x >= width) return 0;
    const Real xm = rise_end(), a0 = std::min(peak, k * width / 4);
    if (x <= xm) return k * x - k * k / (4 * a0) * x * x;
    const Real t = (x - xm) / (width - xm);
    return a0 * (1 - 3 * t * t + 2 * t * t * t);
}

Real Attenuation::derivative(Real x) const {
    if (x <= 0 || x >= width) return x <= 0 ? k : 0;
    const Real xm = rise_end(), a0 = std::min(peak, k * width / 4);
    if (x <= xm) return k - k * k / (2 * a0) * x;
    const Real t = (x - xm) / (width - xm);
    return a0 * (-6 * t + 6 * t * t) / (width - xm);
}

ImplicitLiquid::ImplicitLiquid(std::vector<Vec3> particles, Real radius,
                               const ImplicitParams& params, const ObstacleSet* obstacles)
    : particles_(std::move(particles)), obstacles_(obstacles) {
    profile_.thickness = params.thickness_scale * radius;
    profile_.scope = params.scope_scale * radius;
    profile_.stiffness = params.stiffness;
    profile_.nonlinear = params.nonlinear;
    const Real e = profile_.thickness, R = profile_.scope, d0 = 2 * radius;
    // Steps below the thinnest feature (an isolated particle's surface radius e), §3.5.
    step_ = std::min(e, R - e) / 4;
    tolerance_ = 1e-4 * d0;
    epsilon_ = 1e-3 * d0;
    grid_.build(particles_, R);

    // The propagation bulge beside each obstacle the undeformed liquid presses into: its
    // peak is `attenuation` times the deepest compression k * delta_max (§3.4).
    if (obstacles_ && params.bulge_width_scale > 0) {
        std::vector<Real> deepest(obstacles_->size(), 0);
        for (const Vec3& x : particles_) {
            const ObstacleHit hit = obstacles_->closest(x);
            if (hit.index >= 0 && hit.distance < e)
                deepest[std::size_t(hit.index)] =
                    std::max(deepest[std::size_t(hit.index)], e - hit.distance);
        }
        for (std::size_t j = 0; j < deepest.size(); ++j) {
            if (deepest[j] <= 0) continue;
            bulging_.push_back(int(j));
            bulge_.push_back({profile_.k(), params.bulge_width_scale * radius,
                              params.attenuation * profile_.k() * deepest[j]});
        }
    }

    // Bricks: the grid cells (side R) within one cell of a particle's cell; a bulge reaches
    // at most w beyond the liquid's own support, so the dilation covers it while w <= R.
    std::set<std::array<long, 3>> cells;
    for (const Vec3& x : particles_) {
        const std::array<long, 3> c = {long(std::floor(x.x() / R)), long(std::floor(x.y() / R)),
                                       long(std::floor(x.z() / R))};
        for (long dz = -1; dz <= 1; ++dz)
            for (long dy = -1; dy <= 1; ++dy)
                for (long dx = -1; dx <= 1; ++dx) cells.insert({c[0] + dx, c[1] + dy, c[2] + dz});
    }
    bricks_.reserve(cells.size());
    for (const auto& c : cells) {
        const Vec3 lo = R * Vec3(Real(c[0]), Real(c[1]), Real(c[2]));
        bricks_.push_back({lo, lo + Vec3::Constant(R)});
    }
}

Real ImplicitLiquid::particles_field(const Vec3& p) const {
    Real sum = 0;
    grid_.for_each_neighbor(p, profile_.scope,
                            [&](std::uint32_t, Real d2) { sum += profile_.value(std::sqrt(d2)); });
    return sum;
}

Real ImplicitLiquid::field(const Vec3& p) const {
    Real phi = particles_field(p);
    if (obstacles_ && !obstacles_->empty()) {
        if (obstacles_->distance(p) < 0) return -std::numeric_limits<Real>::infinity();
        if (phi > 0)  // the bulge only swells liquid that is there (no field: no bulge)
            for (std::size_t b = 0; b < bulging_.size(); ++b)
                phi += bulge_[b].value((*obstacles_)[std::size_t(bulging_[b])].distance(p));
    }
    return phi - profile_.iso;
}

Vec3 ImplicitLiquid::gradient(const Vec3& p) const {
    Vec3 g;
    for (int a = 0; a < 3; ++a) {
        Vec3 h = Vec3::Zero();
        h[a] = epsilon_;
        const Real fp = field(p + h), fm = field(p - h);
        // Beside an obstacle (one side -inf) fall back to the one-sided difference.
        if (std::isinf(fp) || std::isinf(fm)) {
            const Real f0 = field(p);
            g[a] = std::isinf(fp) ? (f0 - fm) / epsilon_ : (fp - f0) / epsilon_;
            if (std::isinf(f0)) g[a] = std::isinf(fp) ? -1 : 1;
        } else {
            g[a] = (fp - fm) / (2 * epsilon_);
        }
    }
    return g;
}

bool ImplicitLiquid::first_crossing(const Vec3& o, const Vec3& d, Real t0, Real t1, Real& t) const {
    if (!(t1 > t0)) return false;
    const Real speed = d.norm();
    const Real dt = step_ / speed;
    Real a = t0;
    const Real start = field(o + d * a);
    if (std::isinf(start)) return false;  // inside a rigid obstacle: its own surface counts
    const bool inside = start > 0;
    while (a < t1) {
        const Real b = std::min(a + dt, t1);
        const Real fb = field(o + d * b);
        // Where the liquid meets a rigid obstacle, the surface is the obstacle's (the renderer
        // draws it); the liquid only has surfaces towards the air.
        if (std::isinf(fb)) return false;
        if ((fb > 0) != inside) {
            // Bisection to the tolerance in length.
            Real lo = a, hi = b;
            while ((hi - lo) * speed > tolerance_) {
                const Real mid = 0.5 * (lo + hi);
                const Real fm = field(o + d * mid);
                if (std::isinf(fm)) return false;
                if ((fm > 0) == inside)
                    lo = mid;
                else
                    hi = mid;
            }
            t = 0.5 * (lo + hi);
            return true;
        }
        a = b;
    }
    return false;
}

}  // namespace tide
