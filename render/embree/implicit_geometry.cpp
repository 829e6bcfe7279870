#include "render/embree/implicit_geometry.h"

#include <algorithm>

namespace tide::render::embree {

void ImplicitBricks::bounds(std::size_t primitive, Vec3f& lo, Vec3f& hi) const {
    // Padded a hair: a ray lying exactly in a face between two bricks (an axis-aligned ray at
    // a multiple of R) would otherwise miss both in Embree's box test. intersect() clips the
    // ray to the unpadded brick, so neighbours still never report the same crossing.
    const Aabb& b = field_.bricks()[primitive];
    const float pad = 1e-4f * float(b.size().maxCoeff());
    lo = b.min.cast<float>() - Vec3f::Constant(pad);
    hi = b.max.cast<float>() + Vec3f::Constant(pad);
}

bool ImplicitBricks::intersect(std::size_t primitive, const Ray& ray, float& t,
                               Vec3f& normal) const {
    // The ray's segment inside the brick (slab test), within (t_near, t_far).
    const Aabb& b = field_.bricks()[primitive];
    const Vec3 o = ray.origin.cast<Real>(), d = ray.direction.cast<Real>();
    Real t0 = ray.t_near, t1 = ray.t_far;
    for (int a = 0; a < 3; ++a) {
        const Real inv = 1 / d[a];
        Real lo = (b.min[a] - o[a]) * inv, hi = (b.max[a] - o[a]) * inv;
        if (lo > hi) std::swap(lo, hi);
        t0 = std::max(t0, lo);
        t1 = std::min(t1, hi);
        if (t0 > t1) return false;
    }
    Real hit;
    if (!field_.first_crossing(o, d, t0, t1, hit)) return false;
    const Vec3 g = field_.gradient(o + d * hit);
    const Real len = g.norm();
    // The field grows inwards: the outward normal is -grad / |grad|.
    normal = len > 0 ? Vec3f((-g / len).cast<float>()) : Vec3f(-ray.direction.normalized());
    t = float(hit);
    return true;
}

}  // namespace tide::render::embree
