#include "solvers/sph/obstacle_lattice.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <memory>
#include <optional>

#include "core/mesh.h"
#include "core/parallel.h"

namespace tide::solvers {
namespace {

using V3 = Eigen::Vector3d;

Aabb overlap(const Aabb& a, const Aabb& b) {
    return {a.min.cwiseMax(b.min), a.max.cwiseMin(b.max)};
}

/// A sphere as a mesh for its layers' quadrature: an icosphere of edges under two spacings
/// (its facets' sag, edge^2 / 8 R, is then under spacing^2 / 2 R).
std::unique_ptr<MeshObstacle> sphere_mesh(const SphereObstacle& sphere, Real spacing) {
    const Aabb b = sphere.bounds();
    const double radius = double(b.size().x()) / 2;
    const int levels =
        std::clamp(int(std::ceil(std::log2(1.05 * radius / (2 * double(spacing))))), 2, 7);
    return std::make_unique<MeshObstacle>(
        sphere.name(), icosphere_mesh(b.center().cast<float>(), float(radius), levels),
        sphere.name());
}

/// The mesh an obstacle is, if it is one: itself, a moving body's, an animated mesh's.
const MeshObstacle* mesh_of(const Obstacle& o) {
    if (const auto* moving = dynamic_cast<const MovingObstacle*>(&o))
        return mesh_of(moving->body());
    if (const auto* animated = dynamic_cast<const AnimatedMeshObstacle*>(&o))
        return &animated->mesh();
    return dynamic_cast<const MeshObstacle*>(&o);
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
        const MeshObstacle* mesh = mesh_of(o);
        // (a sphere, a moving body's too, is sampled as a fine mesh: the lattice's points
        // moved onto its layers read from 0.5 to 1.5 of a flat wall's share)
        std::unique_ptr<MeshObstacle> tessellated;
        const auto* moving_body = dynamic_cast<const MovingObstacle*>(&o);
        // (a moving body is sampled at the pose of its first key, whatever the time now: a
        // run resumed from a checkpoint samples it as the uninterrupted run did)
        const Pose written =
            moving_body ? moving_body->motion().at(moving_body->motion().keys().front().time)
                        : Pose();
        const Real scale = written.scale;
        if (const auto* sphere =
                dynamic_cast<const SphereObstacle*>(moving_body ? &moving_body->body() : &o)) {
            tessellated = sphere_mesh(*sphere, spacing / scale);
            mesh = tessellated.get();
        }
        Body body;
        body.obstacle = k;
        if (dynamic_cast<const AnimatedMeshObstacle*>(&o)) {
            body.kind = Kind::skinned;
            // (every site of every triangle: which ones a pose keeps is decided at each pose,
            // so a resumed run keeps the same ones)
            body.skin = mesh_sites(*mesh, std::nullopt, spacing);
            moves_ = true;
        } else if (const auto* moving = dynamic_cast<const MovingObstacle*>(&o)) {
            // In the body's own frame (its lattice aligned with the fluid's at its first key's
            // pose), within the domain's pre-images over the keys' span (a plane is unbounded).
            body.kind = Kind::rigid;
            body.scale = scale;
            const Real body_spacing = spacing / scale;
            const Motion& motion = moving->motion();
            const Real first = motion.keys().front().time, last = motion.keys().back().time;
            const Aabb around = domain.padded(2 * support);
            Aabb clip;
            constexpr int kPoses = 64;
            for (int p = 0; p <= kPoses; ++p) {
                const Pose at = motion.at(first + (last - first) * Real(p) / kPoses);
                for (int c = 0; c < 8; ++c) clip.extend(at.to_body(around.corner(c)));
            }
            if (mesh) {
                lay_out(*mesh, mesh_sites(*mesh, clip, body_spacing), body_spacing, body.local,
                        body.volume, nullptr);
            } else {
                body.local = shape_sites(moving->body(), overlap(moving->body().bounds(), clip),
                                         written.to_body(anchor), body_spacing);
                body.volume.assign(body.local.size(), 1);
            }
            moves_ |= o.moves();
        } else if (mesh) {
            lay_out(*mesh, mesh_sites(*mesh, domain, spacing), spacing, body.local, body.volume,
                    nullptr);
        } else if (const auto* plane = dynamic_cast<const PlaneObstacle*>(&o)) {
            body.local = plane_sites(*plane, spacing);
            body.volume.assign(body.local.size(), 1);
        } else {
            body.local = shape_sites(o, overlap(o.bounds(), domain), anchor, spacing);
            body.volume.assign(body.local.size(), 1);
        }
        if (body.kind == Kind::fixed) {
            for (std::size_t i = 0; i < body.local.size(); ++i)
                keep(still_, body.local[i], Vec3::Zero(), body.volume[i]);
            continue;  // (sampled once: nothing of it is needed again)
        }
        if (body.kind == Kind::rigid) {
            body.grid.build(body.local, support_ / scale);
            for (const Vec3& p : body.local) body.local_bounds.extend(p);
            rigid_.push_back(bodies_.size());
        }
        bodies_.push_back(std::move(body));
    }
    still_.grid.build(still_.x, support_);
    pose(obstacles);
}

std::size_t ObstacleLattice::size() const {
    std::size_t n = still_.x.size() + skinned_.x.size();
    for (std::size_t b : rigid_) n += bodies_[b].local.size();
    return n;
}

std::vector<Vec3> ObstacleLattice::shape_sites(const Obstacle& o, const Aabb& region,
                                               const Vec3& anchor, Real spacing) const {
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
                    // Onto its layer's middle surface, at depth (layer + 1/2) spacings.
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

std::vector<Vec3> ObstacleLattice::plane_sites(const PlaneObstacle& plane, Real spacing) const {
    // The lattice in the plane's own frame (its normal the frame's y), rows at the layers'
    // depths: exact at any tilt.
    const Vec3 centre = domain_.center();
    const Vec3 n = plane.normal(centre).normalized();
    const Vec3 foot = centre - plane.distance(centre) * n;
    const Vec3 t1 =
        (std::abs(n.x()) < Real(0.9) ? Vec3::UnitX() : Vec3::UnitZ()).cross(n).normalized();
    Mat3 frame;
    frame << t1, n, n.cross(t1);
    Aabb region;
    for (int c = 0; c < 8; ++c)
        region.extend(frame.transpose() * (domain_.padded(support_).corner(c) - foot));
    const PlaneObstacle level("level", Vec3::Zero(), Vec3::UnitY());
    std::vector<Vec3> sites = shape_sites(level, region, Vec3(0, -spacing / 2, 0), spacing);
    for (Vec3& x : sites) x = foot + frame * x;
    return sites;
}

std::vector<ObstacleLattice::MeshSite> ObstacleLattice::mesh_sites(
    const MeshObstacle& mesh, const std::optional<Aabb>& region, Real spacing) const {
    const auto& x = mesh.vertices();
    const auto& triangles = mesh.triangles();
    const Aabb near = region ? region->padded(2 * Real(layers_) * spacing)
                             : Aabb{Vec3::Constant(std::numeric_limits<Real>::lowest()),
                                    Vec3::Constant(std::numeric_limits<Real>::max())};
    std::vector<std::vector<MeshSite>> per(triangles.size());
    parallel_for(
        0, triangles.size(),
        [&](std::size_t t) {
            const Tri& tri = triangles[t];
            const V3 &a = x[std::size_t(tri[0])], &b = x[std::size_t(tri[1])],
                     &c = x[std::size_t(tri[2])];
            Aabb box;
            for (const V3* corner : {&a, &b, &c}) box.extend(corner->cast<Real>());
            if (!box.overlaps(near)) return;
            const double longest = std::max({(b - a).norm(), (c - b).norm(), (a - c).norm()});
            // (sub-triangles under 2/3 spacing across: the layer's kernel sum is then even)
            const int n = std::max(1, int(std::ceil(1.5 * longest / double(spacing))));
            const Real share = Real(1) / Real(n * n);
            for (int layer = 0; layer < layers_; ++layer) {
                const Real depth = (Real(layer) + Real(0.5)) * spacing;
                for (int i = 0; i < n; ++i)
                    for (int j = 0; i + j < n; ++j) {
                        // The centres of the sub-triangle up and, but on the diagonal, down.
                        for (int down = 0; down < (i + j < n - 1 ? 2 : 1); ++down) {
                            const Real u = (Real(3 * i + 1 + down)) / Real(3 * n);
                            const Real w = (Real(3 * j + 1 + down)) / Real(3 * n);
                            per[t].push_back({std::uint32_t(t), u, w, depth, share});
                        }
                    }
            }
        },
        64);
    std::vector<MeshSite> all;
    for (const auto& p : per) all.insert(all.end(), p.begin(), p.end());
    if (!region) return all;
    // A site nearer another face than its depth (beside a convex edge, where the faces'
    // layers overlap; past the middle of a thin wall or a narrow limb) is that face's: out.
    std::vector<Vec3> at;
    std::vector<Real> volume;
    lay_out(mesh, all, spacing, at, volume, nullptr);
    std::vector<char> keep(all.size());
    parallel_for(
        0, all.size(),
        [&](std::size_t i) {
            keep[i] = volume[i] > 0 && std::abs(mesh.distance(at[i]) + all[i].depth) < spacing / 4;
        },
        256);
    std::vector<MeshSite> kept;
    for (std::size_t i = 0; i < all.size(); ++i)
        if (keep[i]) kept.push_back(all[i]);
    return kept;
}

void ObstacleLattice::lay_out(const MeshObstacle& mesh, const std::vector<MeshSite>& sites,
                              Real spacing, std::vector<Vec3>& x, std::vector<Real>& volume,
                              std::vector<Vec3>* v) const {
    const auto& p = mesh.vertices();
    const auto& velocity = mesh.vertex_velocities();
    const auto& triangles = mesh.triangles();
    x.resize(sites.size()), volume.resize(sites.size());
    if (v) v->resize(sites.size());
    const double cell = double(spacing) * double(spacing);
    parallel_for(
        0, sites.size(),
        [&](std::size_t i) {
            const MeshSite& s = sites[i];
            const Tri& tri = triangles[s.triangle];
            const V3 &a = p[std::size_t(tri[0])], &b = p[std::size_t(tri[1])],
                     &c = p[std::size_t(tri[2])];
            // On the triangle moved inwards by the site's depth along its normal (a vertex
            // normal at a box's corner points along the diagonal, and moved the layers under
            // its faces to 0.58 of their depth); its area times a spacing in particle volumes.
            const V3 n = (b - a).cross(c - a);
            const double area = 0.5 * n.norm();
            const double b0 = double(s.b0), b1 = double(s.b1), b2 = 1 - b0 - b1;
            const V3 on = b0 * a + b1 * b + b2 * c;
            x[i] = (area > 0 ? V3(on - double(s.depth) * n / (2 * area)) : on).cast<Real>();
            volume[i] = Real(double(s.share) * area / cell);
            if (v) {
                if (velocity.empty()) {
                    (*v)[i].setZero();
                } else {
                    const V3 u = b0 * velocity[std::size_t(tri[0])] +
                                 b1 * velocity[std::size_t(tri[1])] +
                                 b2 * velocity[std::size_t(tri[2])];
                    (*v)[i] = u.cast<Real>();
                }
            }
        },
        1024);
}

void ObstacleLattice::keep(Sites& sites, const Vec3& x, const Vec3& v, Real volume) const {
    // (beyond the domain's faces the box's own continued lattice stands)
    if (in_domain(x)) sites.x.push_back(x), sites.v.push_back(v), sites.volume.push_back(volume);
}

std::vector<Vec3> ObstacleLattice::moving_sites() const {
    std::vector<Vec3> x = skinned_.x;
    for (std::size_t b : rigid_)
        for (const Vec3& p : bodies_[b].local) {
            const Vec3 world = bodies_[b].pose.to_world(p);
            if (in_domain(world)) x.push_back(world);
        }
    return x;
}

void ObstacleLattice::collect_skinned(const ObstacleSet& obstacles) {
    skinned_.clear();
    std::vector<Vec3> x, v;
    std::vector<Real> volume;
    std::vector<char> inside;
    for (const Body& body : bodies_) {
        if (body.kind != Kind::skinned) continue;
        // A site is kept in a pose only at its depth: the layers past the middle of a limb
        // (the leg is five spacings across) belong to the other side, and linear blend
        // skinning folds the back of a bent knee into itself.
        const MeshObstacle& mesh = *mesh_of(obstacles[body.obstacle]);
        lay_out(mesh, body.skin, spacing_, x, volume, &v);
        inside.resize(x.size());
        parallel_for(
            0, x.size(),
            [&](std::size_t i) {
                inside[i] = std::abs(mesh.distance(x[i]) + body.skin[i].depth) < spacing_ / 2;
            },
            256);
        for (std::size_t i = 0; i < x.size(); ++i)
            if (inside[i]) keep(skinned_, x[i], v[i], volume[i]);
    }
    skinned_.grid.build(skinned_.x, support_);
}

void ObstacleLattice::pose(const ObstacleSet& obstacles) {
    for (std::size_t b : rigid_) {
        Body& body = bodies_[b];
        body.pose = static_cast<const MovingObstacle&>(obstacles[body.obstacle]).pose();
        body.grown = std::pow(body.pose.scale / body.scale, 3);
        body.reach = Aabb();
        if (body.local.empty()) continue;
        for (int c = 0; c < 8; ++c)
            body.reach.extend(body.pose.to_world(body.local_bounds.corner(c)));
        body.reach = overlap(body.reach.padded(support_), domain_.padded(support_));
    }
    if (moves_) collect_skinned(obstacles);
}

void ObstacleLattice::add_rigid(const Body& body, const Vec3& x, const CubicKernel& W,
                                Sums& s) const {
    if (!body.reach.contains(x)) return;
    const Pose& pose = body.pose;
    body.grid.for_each_neighbor(
        pose.to_body(x), support_ / pose.scale, [&](std::uint32_t j, Real d2) {
            const Vec3 p = pose.to_world(body.local[j]);
            if (!in_domain(p)) return;  // (as keep())
            const Real r = pose.scale * std::sqrt(d2), volume = body.grown * body.volume[j];
            const Vec3 g = volume * W.gradient(p - x, r);
            s.density += volume * W.value(r);
            s.push += g;
            s.rate += pose.velocity_at(p).dot(g);
        });
}

ObstacleLattice::Sums ObstacleLattice::sums(const Vec3& x, const CubicKernel& W) const {
    Sums s;
    for (const Sites* sites : {&still_, &skinned_})
        sites->grid.for_each_neighbor(x, support_, [&](std::uint32_t j, Real d2) {
            const Real r = std::sqrt(d2);
            const Vec3 g = sites->volume[j] * W.gradient(sites->x[j] - x, r);
            s.density += sites->volume[j] * W.value(r);
            s.push += g;
            s.rate += sites->v[j].dot(g);
        });
    for (std::size_t b : rigid_) add_rigid(bodies_[b], x, W, s);
    return s;
}

}  // namespace tide::solvers
