#include "solvers/sph/obstacle_lattice.h"

#include <algorithm>
#include <cmath>

#include "core/parallel.h"

namespace tide::solvers {
namespace {

Aabb overlap(const Aabb& a, const Aabb& b) {
    return {a.min.cwiseMax(b.min), a.max.cwiseMin(b.max)};
}

}  // namespace

ObstacleLattice::ObstacleLattice(const ObstacleSet& obstacles, const Aabb& domain, Real spacing,
                                 Real support)
    : domain_(domain),
      spacing_(spacing),
      support_(support),
      layers_(int(std::ceil(support / spacing))) {
    // The fluid's start lattice has a site half a spacing off the domain's least corner.
    const Vec3 anchor = domain.min + Vec3::Constant(spacing / 2);
    for (std::size_t k = 0; k < obstacles.size(); ++k) {
        const Obstacle& o = obstacles[k];
        Body body;
        body.obstacle = k;
        if (const auto* moving = dynamic_cast<const MovingObstacle*>(&o)) {
            // In the body's own frame, its lattice aligned with the fluid's at the pose of
            // now; within the box the domain's pre-image spans, widened by the domain's size
            // (a plane is unbounded).
            const Pose& pose = moving->pose();
            Aabb clip;
            const Aabb around = domain.padded(support + domain.size().norm());
            for (int c = 0; c < 8; ++c) clip.extend(pose.to_body(around.corner(c)));
            body.rigid = true;
            body.local = sample(moving->body(), overlap(moving->body().bounds(), clip),
                                pose.to_body(anchor), spacing / pose.scale);
            moves_ |= o.moves();
        } else if (o.moves()) {
            moves_ = true;  // sampled again at each pose
        } else {
            body.local = sample(o, overlap(o.bounds(), domain), anchor, spacing);
        }
        bodies_.push_back(std::move(body));
    }
    collect(obstacles);
}

std::vector<Vec3> ObstacleLattice::sample(const Obstacle& o, const Aabb& region, const Vec3& anchor,
                                          Real spacing) const {
    if (region.empty()) return {};
    const Vec3i lo = ((region.min - anchor) / spacing).array().floor().cast<int>();
    const Vec3i hi = ((region.max - anchor) / spacing).array().ceil().cast<int>();
    const Real deepest = -Real(layers_) * spacing;
    std::vector<std::vector<Vec3>> slabs(std::size_t(hi.z() - lo.z() + 1));
    parallel_for(
        0, slabs.size(),
        [&](std::size_t slab) {
            const int k = lo.z() + int(slab);
            for (int j = lo.y(); j <= hi.y(); ++j)
                for (int i = lo.x(); i <= hi.x(); ++i) {
                    const Vec3 q = anchor + spacing * Vec3(Real(i), Real(j), Real(k));
                    const Real d = o.distance(q);
                    if (!(d <= 0 && d > deepest)) continue;
                    // Onto its layer's offset surface, at depth (layer + 1/2) spacings.
                    const int layer = std::min(layers_ - 1, int(-d / spacing));
                    const Real depth = (Real(layer) + Real(0.5)) * spacing;
                    slabs[slab].push_back(q - (depth + d) * o.normal(q));
                }
        },
        1);
    std::vector<Vec3> sites;
    for (const auto& s : slabs) sites.insert(sites.end(), s.begin(), s.end());
    return sites;
}

void ObstacleLattice::collect(const ObstacleSet& obstacles) {
    x_.clear(), v_.clear();
    const Vec3 anchor = domain_.min + Vec3::Constant(spacing_ / 2);
    auto keep = [&](const Vec3& p, const Vec3& v) {
        // (beyond the domain's faces the box's own continued lattice stands)
        if ((p.array() > domain_.min.array()).all() && (p.array() < domain_.max.array()).all())
            x_.push_back(p), v_.push_back(v);
    };
    for (const Body& body : bodies_) {
        const Obstacle& o = obstacles[body.obstacle];
        if (body.rigid) {
            const Pose& pose = static_cast<const MovingObstacle&>(o).pose();
            for (const Vec3& l : body.local) {
                const Vec3 p = pose.to_world(l);
                keep(p, pose.velocity_at(p));
            }
        } else if (o.moves()) {
            for (const Vec3& p : sample(o, overlap(o.bounds(), domain_), anchor, spacing_))
                keep(p, o.velocity(p));
        } else {
            for (const Vec3& p : body.local) keep(p, Vec3::Zero());
        }
    }
    grid_.build(x_, support_);
}

void ObstacleLattice::pose(const ObstacleSet& obstacles) {
    if (moves_) collect(obstacles);
}

ObstacleLattice::Sums ObstacleLattice::sums(const Vec3& x, const CubicKernel& W) const {
    Sums s;
    grid_.for_each_neighbor(x, support_, [&](std::uint32_t j, Real d2) {
        const Real r = std::sqrt(d2);
        const Vec3 g = W.gradient(x_[j] - x, r);
        s.density += W.value(r);
        s.push += g;
        s.rate += v_[j].dot(g);
    });
    return s;
}

}  // namespace tide::solvers
