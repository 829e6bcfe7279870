#include "solvers/mac_liquid/mac_liquid.h"

#include <cmath>
#include <optional>
#include <random>

#include "core/checkpoint.h"
#include "core/log.h"
#include "core/parallel.h"

namespace tide::solvers {
namespace {

constexpr const char* kName = "mac_liquid_genevaux2003";

Vec3i unit(int axis) { return Vec3i::Unit(axis); }

/// The smallest fractional surface distance of the ghost-fluid boundary: closer surfaces are
/// clamped, which keeps the Poisson matrix's diagonal within 1/kThetaMin of its off-diagonals.
constexpr Real kThetaMin = Real(0.05);

/// Fractional walls: a face open by less is closed. A sliver of a face lets almost no flux
/// through, so the solve barely constrains its velocity, which the free surface's ghost
/// pressure in a sliver of a cell beside it would then drive to metres per second, and the
/// markers beside the wall read it.
constexpr Real kOpenMin = Real(0.1);

/// Deterministic jitter in [-1/2, 1/2) from three integers (SplitMix64 finaliser), so emitted
/// and reseeded markers do not depend on a random-number stream that a checkpoint would need.
Real hash_unit(std::uint64_t a, std::uint64_t b, std::uint64_t c) {
    std::uint64_t z = a * 0x9E3779B97F4A7C15ull ^
                      (b + 0xBF58476D1CE4E5B9ull) * 0x94D049BB133111EBull ^
                      (c + 1) * 0xD6E8FEB86659FD93ull;
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
    z ^= z >> 31;
    return Real(double(z >> 11) * 0x1.0p-53 - 0.5);
}

/// The centre of marker site b of a cell split n x n x n, in sub-cell units from its corner.
Vec3 site_centre(int b, int n) {
    return Vec3(b % n + Real(0.5), (b / n) % n + Real(0.5), b / (n * n) + Real(0.5));
}

std::string where(const Vec3& p) {
    return "(" + std::to_string(double(p.x())) + ", " + std::to_string(double(p.y())) + ", " +
           std::to_string(double(p.z())) + ") m";
}

/// Calls body(i, j, k) for every node of a grid of `dims`, z slabs in parallel.
template <class Body>
void for_each_node(const Vec3i& dims, Body&& body) {
    parallel_for(
        0, std::size_t(dims.z()),
        [&](std::size_t k) {
            for (int j = 0; j < dims.y(); ++j)
                for (int i = 0; i < dims.x(); ++i) body(i, j, int(k));
        },
        1);
}

}  // namespace

MacLiquid::MacLiquid(MacLiquidParams params, const SceneContext& context)
    : params_(std::move(params)), context_(context) {
    const Aabb& d = context_.domain;
    const Real h = params_.cell_size;
    if (d.empty() || !d.min.allFinite() || !d.max.allFinite())
        throw ConfigError(std::string(kName) + ": the domain must be a finite box");
    const Vec3 n = d.size() / h;
    if (double(n.x()) * double(n.y()) * double(n.z()) > 512.0 * 512 * 512)
        throw ConfigError(std::string(kName) + ": cell_size " + std::to_string(double(h)) +
                          " gives more than 512^3 cells over the domain; raise it");
    // A few ulps of slack: a 1 m domain with h = 0.02 is 50 cells, not 51.
    cells_ = ((d.size() / h).array() - Real(1e-4)).ceil().max(Real(1)).cast<int>();
    {
        // Before anything is allocated: per cell the face grids (state, advection copy,
        // coupling field), pressure, the solver's system and workspace, labels and counts
        // (about 25 Reals and 8 bytes), the walls' open fractions, velocities and node
        // distances (7 Reals), the multigrid's coarse levels and residual (2 Reals); per marker its
        // position and phase, the frame's copy with velocity and radius, and the sort (about 12
        // Reals and 16 bytes). The markers are counted from the sources' bounds, an upper bound.
        const double cells = double(cells_.prod());
        double volume = 0;
        for (const Region& r : params_.liquid) {
            const Aabb b = r.bounds();
            volume += double((b.max.cwiseMin(d.max) - b.min.cwiseMax(d.min)).cwiseMax(0).prod());
        }
        const double markers = volume / double(h * h * h) * params_.markers_per_cell;
        const double bytes =
            cells * (34.0 * sizeof(Real) + 8) + markers * (12.0 * sizeof(Real) + 16);
        check_memory_budget(
            context_, kName, bytes,
            std::to_string(long(cells)) + " cells, " + std::to_string(long(markers)) + " markers");
    }
    origin_ = d.min;
    MacGrid layout(cells_, origin_, h);
    external_ = layout;

    label_static_solids(layout);
    if (context_.obstacles && context_.obstacles->moves()) pose_moving_solids();
    const auto centres = layout.make_cell_grid<std::uint8_t>();
    for (const MacInflow& nozzle : params_.inflow) {
        std::vector<std::uint32_t> cells;
        for (std::size_t c = 0; c < solid_.size(); ++c) {
            const Vec3i q = cell_coords(c);
            if (!solid_[c] && nozzle.region.contains(centres.position(q.x(), q.y(), q.z())))
                cells.push_back(std::uint32_t(c));
        }
        if (cells.empty())
            throw ConfigError(std::string(kName) + ": an inflow region holds no cell centre " +
                              "of the grid outside the obstacles; enlarge it to at least one " +
                              "cell (" + std::to_string(double(h)) + " m)");
        inflow_cells_.push_back(std::move(cells));
    }
}

namespace {

/// The obstacle nearest to x among the static ones (moving = false) or the moving ones, if
/// within `reach`: its index, else -1.
int nearest_obstacle(const ObstacleSet& obstacles, const Vec3& x, Real reach, bool moving) {
    int best = -1;
    Real distance = reach;
    for (std::size_t o = 0; o < obstacles.size(); ++o) {
        if (obstacles[o].moves() != moving) continue;
        const Real d = obstacles[o].distance(x);
        if (d < distance) distance = d, best = int(o);
    }
    return best;
}

}  // namespace

namespace {

/// Fraction of a triangle's area where psi, linear over it from its corner values, is > 0.
Real triangle_open_fraction(Real a, Real b, Real c) {
    const int open = (a > 0) + (b > 0) + (c > 0);
    if (open == 0 || open == 3) return Real(open / 3);
    // The corner alone on its side (a after the rotation) cuts off a similar triangle.
    if ((open == 1) != (a > 0)) {
        if ((open == 1) == (b > 0))
            std::swap(a, b);
        else
            std::swap(a, c);
    }
    const Real corner = a / (a - b) * (a / (a - c));
    return open == 1 ? corner : 1 - corner;
}

/// Fraction of a square face open to the liquid from psi at its corners in turn and at its
/// centre, psi linear over each of the four triangles the centre makes with a side: the
/// exact area for a plane. (The centre tells a face lying on a wall, psi = 0 all over, from
/// one along the edge where two walls meet, psi = 0 on two sides and > 0 inside.)
Real square_open_fraction(const Real (&corner)[4], Real centre) {
    Real sum = 0;
    for (int n = 0; n < 4; ++n)
        sum += triangle_open_fraction(centre, corner[n], corner[(n + 1) % 4]);
    return sum / 4;
}

}  // namespace

Real MacLiquid::static_distance(const Vec3& x) const {
    const Aabb& d = context_.domain;
    Real psi = std::min((x - d.min).minCoeff(), (d.max - x).minCoeff());
    if (const ObstacleSet* obstacles = context_.obstacles) {
        // Farther than two cells an obstacle cuts no face whose corner is here.
        const Real reach = 2 * params_.cell_size;
        for (std::size_t o = 0; o < obstacles->size(); ++o) {
            const Obstacle& ob = (*obstacles)[o];
            if (ob.moves() || !ob.bounds().padded(reach).contains(x)) continue;
            psi = std::min(psi, ob.distance(x));
        }
    }
    return psi;
}

Real MacLiquid::snapped(Real psi) const {
    // A wall through a node (a tank's side on the grid's edge, a box on the lattice) gives
    // psi = 0 there up to round-off; on either side of 0 it would close half of every face
    // along the wall.
    return std::abs(psi) < Real(1e-5) * params_.cell_size ? Real(0) : psi;
}

template <class Psi, class Centre>
Real MacLiquid::face_open_fraction(int axis, const Vec3i& face, Psi&& psi, Centre&& centre) const {
    if (face[axis] == 0 || face[axis] == cells_[axis]) return 0;  // the grid box's walls
    const Vec3i b = unit((axis + 1) % 3), c = unit((axis + 2) % 3);
    const Real corner[4] = {psi(face), psi(face + b), psi(face + b + c), psi(face + c)};
    int open = 0, closed = 0;
    for (Real v : corner) open += v > 0, closed += v < 0;
    if (open == 4) return 1;
    if (closed == 4) return 0;
    // The centre is read where a corner lies on a wall (psi = 0: a face on a wall or along
    // two walls' edge, which the corners cannot tell apart); elsewhere the corners' mean,
    // exact for a plane, saves a distance query per cut face.
    const bool on_wall = corner[0] == 0 || corner[1] == 0 || corner[2] == 0 || corner[3] == 0;
    const Real fraction = square_open_fraction(
        corner, on_wall ? centre() : (corner[0] + corner[1] + corner[2] + corner[3]) / 4);
    return fraction < kOpenMin ? Real(0) : fraction;
}

template <class Psi, class Distance>
Real MacLiquid::cell_open_volume(const Vec3i& c, Psi&& psi, Distance&& distance) const {
    // The share of the sub-cell centres where markers are seeded (markers_per_cell of them)
    // outside the walls: what a full cut cell holds. Only cells whose corners differ in
    // sign are cut.
    int open = 0;
    for (int n = 0; n < 8; ++n) open += psi(c + Vec3i(n & 1, n >> 1 & 1, n >> 2)) >= 0;
    if (open == 8) return 1;
    if (open == 0) return 0;
    const int per_axis = int(std::lround(std::cbrt(double(params_.markers_per_cell))));
    const Real h = params_.cell_size, sub = h / Real(per_axis);
    int inside = 0;
    for (int b = 0; b < params_.markers_per_cell; ++b)
        inside += distance(origin_ + h * c.cast<Real>() + sub * site_centre(b, per_axis)) >= 0;
    return Real(inside) / Real(params_.markers_per_cell);
}

std::optional<Vec3> MacLiquid::open_marker_site(const Vec3& jittered, const Vec3& centre) const {
    const ObstacleSet* obstacles = context_.obstacles;
    if (!obstacles) return jittered;
    if (!fractional())
        return obstacles->distance(jittered) >= 0 ? std::optional(jittered) : std::nullopt;
    // Fractional walls: a site whose sub-cell centre is open, at the centre if the jitter
    // took it inside, so a full cut cell holds what cell_open_volume counts.
    if (obstacles->distance(centre) < 0) return std::nullopt;
    return obstacles->distance(jittered) >= 0 ? jittered : centre;
}

bool MacLiquid::cell_closed(const Vec3i& c) const {
    for (int a = 0; a < 3; ++a) {
        const ScalarGrid<Real>& f = external_.face(a);
        const Vec3i hi = c + unit(a);
        if (open_[a][f.index(c.x(), c.y(), c.z())] > 0 ||
            open_[a][f.index(hi.x(), hi.y(), hi.z())] > 0)
            return false;
    }
    return true;
}

Real MacLiquid::open_fraction(int axis, const Vec3i& face) const {
    return open_[axis][external_.face(axis).index(face.x(), face.y(), face.z())];
}

void MacLiquid::label_static_solids(const MacGrid& layout) {
    // Voxel walls: a cell is solid when its centre is inside an obstacle or outside the
    // domain, and its faces are walls. Fractional walls: each face is open by the fraction
    // of it outside, from psi at the grid nodes, and a cell is solid when all its faces are
    // closed. Faces on the grid boundary are walls either way, so the domain is a closed box.
    // A moving obstacle's cells and faces are added at each step (pose_moving_solids).
    const Aabb& d = context_.domain;
    const Real h = params_.cell_size;
    const auto centres = layout.make_cell_grid<std::uint8_t>();
    static_solid_.assign(layout.cell_count(), 0);
    const ObstacleSet* obstacles = context_.obstacles;
    for (int a = 0; a < 3; ++a) {
        static_open_[a].assign(layout.face(a).size(), Real(1));
        wall_velocity_[a].assign(layout.face(a).size(), Real(0));
    }
    open_volume_.assign(layout.cell_count(), Real(1));
    if (fractional()) {
        const Vec3i nodes = cells_ + Vec3i::Ones();
        static_node_distance_.resize(std::size_t(nodes.prod()));
        for_each_node(nodes, [&](int i, int j, int k) {
            static_node_distance_[node_index({i, j, k})] =
                snapped(static_distance(origin_ + h * Vec3(i, j, k)));
        });
        for (int a = 0; a < 3; ++a)
            for_each_node(layout.face(a).dims(), [&](int i, int j, int k) {
                static_open_[a][layout.face(a).index(i, j, k)] = face_open_fraction(
                    a, {i, j, k},
                    [&](const Vec3i& q) { return static_node_distance_[node_index(q)]; },
                    [&] { return snapped(static_distance(layout.face(a).position(i, j, k))); });
            });
        open_[0] = static_open_[0], open_[1] = static_open_[1], open_[2] = static_open_[2];
        for_each_node(cells_, [&](int i, int j, int k) {
            static_solid_[centres.index(i, j, k)] = cell_closed({i, j, k});
            open_volume_[centres.index(i, j, k)] = cell_open_volume(
                {i, j, k}, [&](const Vec3i& q) { return static_node_distance_[node_index(q)]; },
                [&](const Vec3& x) { return static_distance(x); });
        });
        solid_ = static_solid_;
    } else {
        for_each_node(cells_, [&](int i, int j, int k) {
            const Vec3 c = centres.position(i, j, k);
            bool solid = !d.contains(c);
            if (!solid && obstacles)
                for (std::size_t o = 0; o < obstacles->size() && !solid; ++o)
                    solid = !(*obstacles)[o].moves() && (*obstacles)[o].distance(c) < 0;
            static_solid_[centres.index(i, j, k)] = solid ? 1 : 0;
        });
        solid_ = static_solid_;
        for (int a = 0; a < 3; ++a)
            for_each_node(layout.face(a).dims(), [&](int i, int j, int k) {
                if (face_touches_solid(a, {i, j, k}))
                    static_open_[a][layout.face(a).index(i, j, k)] = 0;
            });
        open_[0] = static_open_[0], open_[1] = static_open_[1], open_[2] = static_open_[2];
    }
    // Each closed face is a wall at rest; which condition it imposes on tangential flow:
    // the nearest obstacle's within a cell, else the grid box's.
    for (int a = 0; a < 3; ++a) {
        const ScalarGrid<Real>& f = layout.face(a);
        face_boundary_[a].assign(f.size(), 0);
        for (int k = 0; k < f.dims().z(); ++k)  // (in order: the lists grow)
            for (int j = 0; j < f.dims().y(); ++j)
                for (int i = 0; i < f.dims().x(); ++i) {
                    const std::uint32_t n = std::uint32_t(f.index(i, j, k));
                    if (static_open_[a][n] > 0) continue;
                    const int o = obstacles
                                      ? nearest_obstacle(*obstacles, f.position(i, j, k), h, false)
                                      : -1;
                    const BoundaryCondition bc =
                        o >= 0 ? (*obstacles)[std::size_t(o)].boundary : params_.domain_boundary;
                    solid_faces_[a].push_back(n);
                    face_boundary_[a][n] = std::uint8_t(1 + int(bc));
                }
    }
    static_face_boundary_[0] = face_boundary_[0], static_face_boundary_[1] = face_boundary_[1],
    static_face_boundary_[2] = face_boundary_[2];
    moving_lo_ = posed_lo_ = cells_;  // no moving obstacle posed yet
    moving_hi_ = posed_hi_ = Vec3i::Zero();
}

bool MacLiquid::face_touches_solid(int axis, const Vec3i& face) const {
    auto solid_at = [&](const Vec3i& c) {
        return (c.array() < 0).any() || (c.array() >= cells_.array()).any() ||
               solid_[(std::size_t(c.z()) * cells_.y() + c.y()) * cells_.x() + c.x()];
    };
    return solid_at(face - unit(axis)) || solid_at(face);
}

bool MacLiquid::face_touches_moving_solid(int axis, const Vec3i& face) const {
    auto moving_at = [&](const Vec3i& c) {
        if ((c.array() < 0).any() || (c.array() >= cells_.array()).any()) return false;
        const std::size_t n = (std::size_t(c.z()) * cells_.y() + c.y()) * cells_.x() + c.x();
        return solid_[n] && !static_solid_[n];
    };
    return moving_at(face - unit(axis)) || moving_at(face);
}

void MacLiquid::pose_moving_solids() {
    // Where the moving obstacles are now (the driver posed them at the step's start): their
    // cells and faces over the static ones, and their walls' velocity, the surface velocity
    // at each face (free slip takes its normal component from it, no slip all of it). Only
    // the cells within a cell of the obstacles' bounds now or at the last pose are visited,
    // so the cost follows the obstacles, not the grid. (Farther out a face or cell has all
    // its corners outside the moving obstacles, and keeps what the walls at rest give it.)
    const ObstacleSet& obstacles = *context_.obstacles;
    const Real h = params_.cell_size;
    Aabb now;
    for (std::size_t o = 0; o < obstacles.size(); ++o)
        if (obstacles[o].moves()) now.extend(obstacles[o].bounds());
    // The cell box [lo, hi) of `now` padded by `pad`, empty when lo >= hi.
    auto cell_box = [&](Real pad, Vec3i& lo, Vec3i& hi) {
        lo = cells_, hi = Vec3i::Zero();
        if (now.empty()) return;
        // (clamped to the grid before the cast: an obstacle keyed far away is no overflow)
        const Eigen::Array<Real, 3, 1> top = cells_.cast<Real>().array();
        const Aabb b = now.padded(pad);
        lo = ((b.min - origin_) / h).array().floor().cwiseMax(Real(0)).cwiseMin(top).cast<int>();
        hi = ((b.max - origin_) / h).array().ceil().cwiseMax(Real(0)).cwiseMin(top).cast<int>();
    };
    cell_box(2 * h, moving_lo_, moving_hi_);
    Vec3i lo, hi;
    cell_box(h, lo, hi);
    const Vec3i visit_lo = lo.cwiseMin(posed_lo_), visit_hi = hi.cwiseMax(posed_hi_);
    posed_lo_ = lo, posed_hi_ = hi;
    if ((visit_lo.array() >= visit_hi.array()).any()) {
        for (int a = 0; a < 3; ++a) moving_faces_[a].clear();
        return;
    }
    const MacGrid layout(cells_, origin_, h);
    const auto centres = layout.make_cell_grid<std::uint8_t>();
    std::vector<std::size_t> movers;
    for (std::size_t o = 0; o < obstacles.size(); ++o)
        if (obstacles[o].moves()) movers.push_back(o);
    auto moving_distance = [&](const Vec3& x) {
        Real psi = std::numeric_limits<Real>::infinity();
        for (std::size_t o : movers) psi = std::min(psi, obstacles[o].distance(x));
        return psi;
    };
    // The moving obstacle a face belongs to: the nearest (no query when there is one).
    auto mover_at = [&](const Vec3& x) -> const Obstacle& {
        if (movers.size() == 1) return obstacles[movers[0]];
        return obstacles[std::size_t(
            nearest_obstacle(obstacles, x, std::numeric_limits<Real>::infinity(), true))];
    };
    // psi over the visited box's nodes, static and moving walls together (fractional walls).
    const Vec3i box = visit_hi - visit_lo + Vec3i::Ones();
    std::vector<Real> psi;
    auto box_node = [&](const Vec3i& q) {
        const Vec3i r = q - visit_lo;
        return (std::size_t(r.z()) * box.y() + r.y()) * box.x() + r.x();
    };
    if (fractional()) {
        psi.resize(std::size_t(box.prod()));
        for_each_node(box, [&](int i, int j, int k) {
            const Vec3i q = visit_lo + Vec3i(i, j, k);
            const Real fixed = static_node_distance_[node_index(q)];
            psi[box_node(q)] =
                std::min(fixed, snapped(moving_distance(origin_ + h * q.cast<Real>())));
        });
    } else {
        for (int k = visit_lo.z(); k < visit_hi.z(); ++k)
            for (int j = visit_lo.y(); j < visit_hi.y(); ++j)
                for (int i = visit_lo.x(); i < visit_hi.x(); ++i) {
                    const std::size_t c = centres.index(i, j, k);
                    solid_[c] = static_solid_[c] || moving_distance(centres.position(i, j, k)) < 0;
                }
    }
    for (int a = 0; a < 3; ++a) {
        const ScalarGrid<Real>& f = layout.face(a);
        const Vec3i face_hi = (visit_hi + unit(a)).cwiseMin(f.dims());
        // z slabs in parallel, each listing its closed faces; the lists joined in order.
        std::vector<std::vector<std::uint32_t>> closed(std::size_t(face_hi.z() - visit_lo.z()));
        parallel_for(
            0, closed.size(),
            [&](std::size_t slab) {
                const int k = visit_lo.z() + int(slab);
                for (int j = visit_lo.y(); j < face_hi.y(); ++j)
                    for (int i = visit_lo.x(); i < face_hi.x(); ++i) {
                        const std::uint32_t n = std::uint32_t(f.index(i, j, k));
                        face_boundary_[a][n] = static_face_boundary_[a][n];
                        wall_velocity_[a][n] = 0;
                        // A face a moving obstacle closes (more of) takes that obstacle's
                        // surface; the static walls' faces keep theirs even beside it.
                        const Vec3 x = f.position(i, j, k);
                        const bool voxel_moved =
                            !fractional() && face_touches_moving_solid(a, {i, j, k});
                        Real open = voxel_moved ? Real(0) : static_open_[a][n];
                        if (fractional() && open > 0)
                            open = face_open_fraction(
                                a, {i, j, k}, [&](const Vec3i& q) { return psi[box_node(q)]; },
                                [&] {
                                    return std::min(snapped(static_distance(x)),
                                                    snapped(moving_distance(x)));
                                });
                        open_[a][n] = open;
                        const bool moved = fractional() ? open < static_open_[a][n] : voxel_moved;
                        if (!moved) continue;
                        const Obstacle& o = mover_at(x);
                        wall_velocity_[a][n] = o.velocity(x)[a];
                        if (open > 0) continue;
                        closed[slab].push_back(n);
                        face_boundary_[a][n] = std::uint8_t(1 + int(o.boundary));
                    }
            },
            1);
        moving_faces_[a].clear();
        for (const auto& list : closed)
            moving_faces_[a].insert(moving_faces_[a].end(), list.begin(), list.end());
    }
    if (fractional())
        for_each_node(visit_hi - visit_lo, [&](int di, int dj, int dk) {
            const int i = visit_lo.x() + di, j = visit_lo.y() + dj, k = visit_lo.z() + dk;
            const std::size_t c = centres.index(i, j, k);
            solid_[c] = cell_closed({i, j, k});
            // (from psi at its corners, trilinear: exact sites cost a distance
            // query each, 16 per cut cell and most of the pose, for a count a
            // moving wall changes every step anyway)
            Real corner[8];
            for (int n = 0; n < 8; ++n)
                corner[n] = psi[box_node(Vec3i(i, j, k) + Vec3i(n & 1, n >> 1 & 1, n >> 2))];
            const Vec3 cell_min = origin_ + h * Vec3(i, j, k);
            open_volume_[c] = cell_open_volume(
                {i, j, k}, [&](const Vec3i& q) { return psi[box_node(q)]; },
                [&](const Vec3& x) {
                    const Vec3 t = (x - cell_min) / h;
                    Real v = 0;
                    for (int n = 0; n < 8; ++n)
                        v += corner[n] * (n & 1 ? t.x() : 1 - t.x()) *
                             (n >> 1 & 1 ? t.y() : 1 - t.y()) * (n >> 2 ? t.z() : 1 - t.z());
                    return v;
                });
        });
}

Vec3 MacShake::at(Real t) const {
    if (!(t < duration)) return Vec3::Zero();
    return acceleration * std::sin(Real(2 * M_PI) * frequency * t);
}

MacLiquidParams MacLiquid::read_params(JsonReader& b) {
    MacLiquidParams p;
    b.read("cell_size", p.cell_size, Range::positive(),
           "MAC cell edge h [m]; the grid covers the scene domain");
    b.read("density", p.density, Range::positive(), "liquid density rho [kg/m^3]");
    b.read("viscosity", p.viscosity, Range::non_negative(),
           "kinematic viscosity nu [m^2/s]: water 1e-6, oil 1e-4, honey 1e-2; explicit where "
           "nu dt / h^2 <= 1/6, implicit above");
    b.read("markers_per_cell", p.markers_per_cell, Range::closed(1, 64),
           "markers seeded per liquid cell on a jittered n x n x n pattern; a cube number [-]");
    const int n = int(std::lround(std::cbrt(double(p.markers_per_cell))));
    if (n * n * n != p.markers_per_cell)
        b.fail("markers_per_cell",
               "value " + std::to_string(p.markers_per_cell) + " must be a cube: 1, 8, 27 or 64");
    b.read("jitter", p.jitter, Range::closed(0, 1),
           "random offset of a marker inside its sub-cell [fraction of the sub-cell]");
    b.read("seed", p.seed, Range::at_least(0), "seed of the marker jitter");
    b.read("cfl", p.cfl, Range{0, 10, true},
           "largest distance a velocity sample or marker moves per substep [cells]");
    b.read("pcg_tolerance", p.pcg_tolerance, Range{0, 1, true},
           "pressure solve stops at max|residual| <= tolerance * max|divergence| [-]");
    b.read("pcg_max_iterations", p.pcg_max_iterations, Range::closed(1, 100000),
           "iteration cap of the pressure solve [-]");
    std::string preconditioner = "multigrid";
    b.read_choice("preconditioner", preconditioner, {"multigrid", "mic0"},
                  "of the pressure (and implicit viscosity) solve: multigrid = a V-cycle per "
                  "iteration, iterations nearly independent of the grid, parallel; mic0 = "
                  "incomplete Cholesky, cheaper per iteration, more of them on big grids");
    p.preconditioner = preconditioner == "mic0" ? Preconditioner::mic0 : Preconditioner::multigrid;
    b.read("reseed", p.reseed,
           "keep the marker density even: cells inside the liquid are topped up to "
           "markers_per_cell, cells beyond twice it are thinned out");
    b.read("separating_walls", p.separating_walls,
           "walls push but never pull: liquid thrown at a wall or a lid falls away from it; "
           "false holds u.n = v_wall.n both ways (the liquid sticks where it touched)");
    std::string model = "fractional";
    b.read_choice("walls", model, {"fractional", "voxel"},
                  "how obstacles meet the pressure solve: fractional = each face open by its "
                  "area outside them, smooth sloped and curved walls (Batty et al. 2007); voxel "
                  "= cells whose centre is inside are solid, a staircase (as the paper)");
    p.walls = model == "voxel" ? WallModel::voxel : WallModel::fractional;
    std::string walls = "free_slip";
    b.read_choice("domain_boundary", walls, {"free_slip", "no_slip"},
                  "tangential condition at the walls of the grid box (obstacles set their own)");
    p.domain_boundary =
        walls == "no_slip" ? BoundaryCondition::no_slip : BoundaryCondition::free_slip;
    for (auto& s : b.objects("liquid", "where the liquid starts: boxes, spheres, closed meshes")) {
        Region src = read_region(s);
        s.finish();
        p.liquid.push_back(src);
    }
    for (auto& s : b.objects("inflow", "nozzles: regions kept full of liquid moving at velocity")) {
        MacInflow nozzle;
        nozzle.region = read_region(s);
        s.read("start", nozzle.start, Range::non_negative(), "time the nozzle opens [s]");
        Real end = -1;
        s.read("end", end, Range{}, "time the nozzle closes [s]; negative = never");
        if (end >= 0) nozzle.end = end;
        if (!(nozzle.end > nozzle.start)) s.fail("end", "must be later than start");
        s.finish();
        p.inflow.push_back(nozzle);
    }
    if (p.liquid.empty() && p.inflow.empty())
        b.fail("liquid", "at least one liquid region or inflow nozzle is needed");
    JsonReader shake = b.object("shake", "the tank shaken sideways, for sloshing");
    shake.read("acceleration", p.shake.acceleration, Range{},
               "amplitude A of the added acceleration A sin(2 pi f t) [m/s^2]");
    shake.read("frequency", p.shake.frequency, Range::positive(), "f [Hz]");
    shake.read("duration", p.shake.duration, Range::non_negative(),
               "shaking stops at this time [s]; 0 = no shaking");
    shake.finish();
    return p;
}

Real MacLiquid::marker_radius() const {
    // Markers start 2r apart, like the DEM lattice, so the surfacers see the same packing.
    return params_.cell_size / std::cbrt(Real(params_.markers_per_cell)) / 2;
}

int MacLiquid::extrapolation_layers() const { return std::max(2, int(std::ceil(params_.cfl)) + 1); }

void MacLiquid::init(State& s) const {
    const Real h = params_.cell_size;
    s = State();
    s.grid = MacGrid(cells_, origin_, h);
    s.pressure.assign(s.grid.cell_count(), Real(0));
    s.labels.assign(s.grid.cell_count(), kAir);
    const int n = int(std::lround(std::cbrt(double(params_.markers_per_cell))));
    const Real sub = h / Real(n);
    std::mt19937 rng(std::uint32_t(params_.seed));
    std::uniform_real_distribution<Real> jitter(-params_.jitter / 2, params_.jitter / 2);
    std::vector<Vec3> velocity;
    std::vector<std::size_t> seeded(params_.liquid.size(), 0);
    const auto cells = s.grid.make_cell_grid<std::uint8_t>();
    // Cell by cell, so a region seeds exactly markers_per_cell markers in each cell it fills.
    for (int k = 0; k < cells_.z(); ++k)
        for (int j = 0; j < cells_.y(); ++j)
            for (int i = 0; i < cells_.x(); ++i) {
                if (solid_[cells.index(i, j, k)]) continue;
                const Vec3 corner = origin_ + h * Vec3(i, j, k);
                for (int c = 0; c < n * n * n; ++c) {
                    const Vec3 local = site_centre(c, n);
                    const Vec3 jit(jitter(rng), jitter(rng), jitter(rng));
                    const Vec3 jittered = corner + sub * (local + jit);
                    for (std::size_t q = 0; q < params_.liquid.size(); ++q) {
                        const auto& src = params_.liquid[q];
                        if (!src.contains(jittered)) continue;
                        const std::optional<Vec3> x =
                            open_marker_site(jittered, corner + sub * local);
                        if (!x) break;
                        s.markers.position.push_back(*x);
                        velocity.push_back(src.velocity);
                        ++seeded[q];
                        break;
                    }
                }
            }
    for (std::size_t q = 0; q < seeded.size(); ++q)
        if (seeded[q] == 0)
            log::warn(
                "{}: liquid region {} seeds no marker: it lies outside the domain, inside "
                "obstacles or under earlier regions",
                kName, q);
    s.markers.add_scalar("phase").assign(s.markers.size(), Real(0));

    // Face velocities: the mean marker velocity of the two cells beside each face.
    label_cells(s);
    const auto cell = s.grid.make_cell_grid<Real>();
    std::vector<Vec3> sum(s.grid.cell_count(), Vec3::Zero());
    std::vector<int> count(s.grid.cell_count(), 0);
    for (std::size_t m = 0; m < s.markers.size(); ++m) {
        const Vec3i c = ((s.markers.position[m] - origin_) / h).array().floor().cast<int>();
        const Vec3i cc = c.cwiseMax(0).cwiseMin(cells_ - Vec3i::Ones());
        sum[cell.index(cc.x(), cc.y(), cc.z())] += velocity[m];
        ++count[cell.index(cc.x(), cc.y(), cc.z())];
    }
    for (int a = 0; a < 3; ++a) {
        ScalarGrid<Real>& f = s.grid.face(a);
        for_each_node(f.dims(), [&](int i, int j, int k) {
            Real v = 0;
            int c = 0;
            for (const Vec3i& q : {Vec3i(Vec3i(i, j, k) - unit(a)), Vec3i(i, j, k)})
                if (cell.in_bounds(q.x(), q.y(), q.z())) {
                    v += sum[cell.index(q.x(), q.y(), q.z())][a];
                    c += count[cell.index(q.x(), q.y(), q.z())];
                }
            f(i, j, k) = c > 0 ? v / Real(c) : Real(0);
        });
    }
    enforce_solid_faces(s);
    extrapolate_velocity(s);
    s.time = 0;
}

Real MacLiquid::max_stable_dt(const State& s) const {
    // dt = cfl h / (|u|max + sqrt(g h)). |u|max bounds how far a sample or a marker travels
    // in the step; the sqrt(g h) guard keeps a liquid at rest from taking a step in which
    // gravity alone (plus the external field) would move it by more than cfl cells:
    // g dt^2 = cfl^2 h at u = 0.
    Vec3 umax = Vec3::Zero();
    for (int a = 0; a < 3; ++a)
        for (Real v : s.grid.face(a).values()) umax[a] = std::max(umax[a], std::abs(v));
    const Real g = context_.gravity.norm() + s.external_max +
                   (s.time < params_.shake.duration ? params_.shake.acceleration.norm() : Real(0));
    // (a moving obstacle's surface too: still water must not be stepped past a paddle)
    const Real surface = context_.obstacles ? context_.obstacles->max_surface_speed() : Real(0);
    const Real speed = std::max(umax.norm(), surface) + std::sqrt(g * params_.cell_size);
    if (!(speed > 0)) return std::numeric_limits<Real>::infinity();
    return params_.cfl * params_.cell_size / speed;
}

void MacLiquid::step(State& s, Real dt) {
    if (context_.obstacles && context_.obstacles->moves()) {
        auto t = timers_.time("moving_obstacles");
        pose_moving_solids();
    }
    {
        auto t = timers_.time("label_cells");
        sort_markers(s);
        label_cells(s);  // §1.2: FLUID = holds >= 1 marker; nozzle cells are fixed
        emit_markers(s);
    }
    {
        auto t = timers_.time("advect_velocity");
        advect_velocity(s, dt);  // §1.3a: semi-Lagrangian RK2 (Stam 1999)
    }
    {
        auto t = timers_.time("add_forces");
        add_forces(s, dt);       // §1.3b, eq. (1): F = g + a_int, forward Euler
        enforce_solid_faces(s);  // u.n = u_solid.n on faces beside solids and nozzles
    }
    if (params_.viscosity > 0) {
        auto t = timers_.time("viscosity");
        apply_viscosity(s, dt);  // §1.3c: FTCS, or backward Euler above its bound
    }
    {
        auto t = timers_.time("project_pressure");
        share_faces_with_immersed_solids(s);  // moving solids join the incompressible body
        project_pressure(s, dt);              // §1.3d, eq. (2): MIC(0) PCG, ghost-fluid surface
    }
    {
        auto t = timers_.time("extrapolate_velocity");
        extrapolate_velocity(s);  // §1.3e: into the AIR band
    }
    {
        auto t = timers_.time("advect_markers");
        advect_markers(s, dt);  // §1.4: RK2 in the projected field, out of solids
        if (params_.reseed) reseed_markers(s);
    }
    s.time += dt;
    ++s.steps;
}

void MacLiquid::count_markers(State& s) const {
    const Real h = params_.cell_size;
    s.counts.assign(s.grid.cell_count(), 0);
    const auto cell = s.grid.make_cell_grid<std::uint8_t>();
    for (const Vec3& x : s.markers.position) {
        const Vec3i c = ((x - origin_) / h).array().floor().cast<int>();
        if (!cell.in_bounds(c.x(), c.y(), c.z())) continue;
        auto& n = s.counts[cell.index(c.x(), c.y(), c.z())];
        if (n < std::numeric_limits<std::uint16_t>::max()) ++n;
    }
}

void MacLiquid::sort_markers(State& s) const {
    // Markers in cell order (a stable counting sort): the grid samples of neighbouring
    // markers then share cache lines, where a shuffled order would miss on every sample.
    const Real h = params_.cell_size;
    const std::size_t cells = s.grid.cell_count(), n = s.markers.size();
    std::vector<std::uint32_t> key(n), start(cells + 1, 0), order(n);
    const auto cell = s.grid.make_cell_grid<std::uint8_t>();
    for (std::size_t m = 0; m < n; ++m) {
        const Vec3i c = ((s.markers.position[m] - origin_) / h)
                            .array()
                            .floor()
                            .cast<int>()
                            .max(0)
                            .min(cells_.array() - 1);
        key[m] = std::uint32_t(cell.index(c.x(), c.y(), c.z()));
        ++start[key[m] + 1];
    }
    for (std::size_t c = 0; c < cells; ++c) start[c + 1] += start[c];
    for (std::size_t m = 0; m < n; ++m) order[start[key[m]]++] = std::uint32_t(m);
    s.markers.reorder(order);
}

void MacLiquid::label_cells(State& s) const {
    count_markers(s);
    s.labels.assign(s.grid.cell_count(), kAir);
    for (std::size_t c = 0; c < solid_.size(); ++c)
        s.labels[c] = solid_[c] ? kSolid : s.counts[c] > 0 ? kFluid : kAir;
    if (fractional()) wet_cut_cells(s);
    // A cell an immersed solid reaches is part of the incompressible body too, markers or not.
    if (immersed_.cell_volume.size() == s.labels.size())
        for (std::size_t c = 0; c < solid_.size(); ++c)
            if (s.labels[c] == kAir && immersed_.cell_volume.values()[c] > 0) s.labels[c] = kFluid;
    // An open nozzle is a solid boundary whose faces move at its velocity: it pushes liquid
    // into its neighbours without being a pressure unknown itself.
    for (std::size_t e = 0; e < inflow_cells_.size(); ++e)
        if (params_.inflow[e].active(s.time))
            for (std::uint32_t c : inflow_cells_[e]) s.labels[c] = kSolid;
}

void MacLiquid::wet_cut_cells(State& s) const {
    // A cell a wall cuts holds markers only in its open part, and one cut thin may hold none
    // though liquid fills it all round: as AIR it would be a free surface (p = 0) inside the
    // liquid, against the wall, and the liquid would pour into it. Its fill is read over it
    // and its open neighbours instead (cut_cell_fill), and at 1/2 or more it is FLUID.
    std::vector<std::uint32_t> wet;
    for (std::size_t c = 0; c < solid_.size(); ++c)
        if (s.labels[c] == kAir && open_volume_[c] < 1 && cut_cell_fill(s, c) >= Real(0.5))
            wet.push_back(std::uint32_t(c));
    for (std::uint32_t c : wet) s.labels[c] = kFluid;
}

Real MacLiquid::cut_cell_fill(const State& s, std::size_t cell) const {
    const Vec3i q = cell_coords(cell);
    Real markers = s.counts[cell], volume = open_volume_[cell];
    for (int a = 0; a < 3; ++a)
        for (int side : {-1, 1}) {
            const Vec3i n = q + side * unit(a);
            if ((n.array() < 0).any() || (n.array() >= cells_.array()).any() ||
                !(open_fraction(a, side > 0 ? n : q) > 0))
                continue;
            const std::size_t m = (std::size_t(n.z()) * cells_.y() + n.y()) * cells_.x() + n.x();
            markers += s.counts[m], volume += open_volume_[m];
        }
    return markers / (Real(params_.markers_per_cell) * volume);
}

Real MacLiquid::surface_theta(const State& s, std::size_t cell) const {
    // phi = 1/2 - fill: -1/2 in a full cell, +1/2 in an AIR cell, so a full cell beside an
    // empty one puts the surface on their shared face (theta = 1/2), where a hydrostatic
    // column that fills whole cells has it.
    const Real phi = Real(0.5) - cell_fill(s, cell);
    if (!(phi < 0)) return kThetaMin;
    return std::max(kThetaMin, phi / (phi - Real(0.5)));
}

Real MacLiquid::cell_fill(const State& s, std::size_t cell) const {
    // (a cut cell is full with its open share of markers_per_cell; one too thin for any
    // reads its fill off its neighbours)
    const Real capacity = Real(params_.markers_per_cell) * open_volume_[cell];
    Real fill = capacity > Real(0.5) ? Real(s.counts[cell]) / capacity : cut_cell_fill(s, cell);
    if (immersed_.cell_volume.size() == s.counts.size()) {
        const Real h = params_.cell_size;
        fill += immersed_.cell_volume.values()[cell] / (h * h * h);
    }
    return std::min(Real(1), fill);
}

double MacLiquid::filled_share(const State& s, std::size_t cell) const {
    return std::min(double(open_volume_[cell]),
                    double(s.counts[cell]) / double(params_.markers_per_cell));
}

Real MacLiquid::liquid_volume(const State& s) const {
    double sum = 0;
    for (std::size_t c = 0; c < s.counts.size(); ++c)
        if (!solid_[c]) sum += filled_share(s, c);
    const double h = params_.cell_size;
    return Real(sum * h * h * h);
}

void MacLiquid::emit_markers(State& s) const {
    // A conveyor: the markers of an open nozzle are replaced every step by a lattice of
    // markers_per_cell per cell that has moved with the nozzle's velocity, so exactly the
    // lattice layers that have crossed the nozzle's faces since the last step stay outside:
    // the flux is density * velocity * area, with no aliasing between step and lattice.
    const Real h = params_.cell_size;
    const int n = int(std::lround(std::cbrt(double(params_.markers_per_cell))));
    const Real sub = h / Real(n);
    std::vector<std::int32_t> nozzle_of(s.grid.cell_count(), -1);
    bool any = false;
    for (std::size_t e = 0; e < inflow_cells_.size(); ++e)
        if (params_.inflow[e].active(s.time)) {
            any = true;
            for (std::uint32_t c : inflow_cells_[e]) nozzle_of[c] = std::int32_t(e);
        }
    if (!any) return;
    auto cell_of = [&](const Vec3& x) -> std::int64_t {
        const Vec3i c = ((x - origin_) / h).array().floor().cast<int>();
        if ((c.array() < 0).any() || (c.array() >= cells_.array()).any()) return -1;
        return (std::int64_t(c.z()) * cells_.y() + c.y()) * cells_.x() + c.x();
    };
    std::vector<std::uint8_t> keep(s.markers.size());
    for (std::size_t m = 0; m < keep.size(); ++m) {
        const std::int64_t c = cell_of(s.markers.position[m]);
        keep[m] = c < 0 || nozzle_of[std::size_t(c)] < 0;
    }
    s.markers.keep_if(keep);
    auto& phase = s.markers.scalar("phase");
    for (std::size_t e = 0; e < inflow_cells_.size(); ++e) {
        const MacInflow& nozzle = params_.inflow[e];
        if (!nozzle.active(s.time)) continue;
        // Travel since the nozzle opened, in sub-cells: whole ones name the lattice site
        // (its jitter moves with it), the fraction shifts the lattice.
        const Vec3 travel = nozzle.region.velocity * (s.time - nozzle.start) / sub;
        const Vec3 whole = travel.array().floor(), shift = travel - whole;
        for (std::uint32_t c : inflow_cells_[e]) {
            const Vec3i cell = cell_coords(c);
            for (int b = 0; b < n * n * n; ++b) {
                const Vec3i local(b % n, (b / n) % n, b / (n * n));
                const Vec3i site = n * cell + local - whole.cast<int>();
                Vec3 jit;
                for (int a = 0; a < 3; ++a)
                    jit[a] = params_.jitter *
                             hash_unit(std::uint64_t(std::uint32_t(site.x())) << 32 |
                                           std::uint32_t(site.y()),
                                       std::uint64_t(std::uint32_t(site.z())) << 8 | e, a);
                // Jitter within the sub-cell, then the lattice shift wraps inside the cell.
                Vec3 q = local.cast<Real>() + Vec3::Constant(Real(0.5)) + jit + shift;
                for (int a = 0; a < 3; ++a) q[a] = std::fmod(q[a] + Real(n), Real(n));
                s.markers.position.push_back(origin_ + h * cell.cast<Real>() + sub * q);
                phase.push_back(0);
            }
        }
    }
}

std::size_t MacLiquid::reseed_markers(State& s) const {
    // Markers ride an interpolated velocity that is divergence-free per cell, not pointwise,
    // so they bunch in some cells and thin out in others (PHYSICS.md §1.4): the volume they
    // stand for drifts, and emptied cells inside the bulk become spurious p = 0 bubbles. A
    // cell inside the liquid (every face neighbour solid or at least 3/4 full) is topped up
    // to markers_per_cell on its empty sub-cells; a cell beyond twice markers_per_cell is
    // thinned to markers_per_cell, which bounds the count and loses no filled volume. (Less
    // strict thresholds add volume in violent flow, thinning earlier removes liquid that
    // would have spread again: these keep a dam break and a slosh within 3 %.)
    count_markers(s);
    const int per_cell = params_.markers_per_cell;
    const int n = int(std::lround(std::cbrt(double(per_cell))));
    // What a full cell holds: a cut one only its open share (open_marker_site never seeds
    // more), at least one. Topping up or thinning cut cells to markers_per_cell grew the
    // liquid along a sloped beach by 5 % in a second: markers bunch in cut cells, whose
    // velocities are divergence-free as fluxes, not pointwise.
    auto full = [&](std::size_t c) {
        return std::max(1, int(std::lround(Real(per_cell) * open_volume_[c])));
    };
    const Real h = params_.cell_size, sub = h / Real(n);
    const auto cell = s.grid.make_cell_grid<std::uint8_t>();
    auto interior = [&](int i, int j, int k) {
        for (int a = 0; a < 3; ++a)
            for (int side : {-1, 1}) {
                const Vec3i q = Vec3i(i, j, k) + side * unit(a);
                if (!cell.in_bounds(q.x(), q.y(), q.z())) continue;
                const std::size_t m = cell.index(q.x(), q.y(), q.z());
                if (!solid_[m] && 4 * Real(s.counts[m]) < 3 * per_cell * open_volume_[m])
                    return false;
            }
        return true;
    };
    // Per cell: -1 = leave, else its slot in the list of cells to top up.
    std::vector<std::int32_t> slot(s.grid.cell_count(), -1);
    std::vector<std::uint32_t> thin, fill;
    for (int k = 0; k < cells_.z(); ++k)
        for (int j = 0; j < cells_.y(); ++j)
            for (int i = 0; i < cells_.x(); ++i) {
                const std::size_t c = cell.index(i, j, k);
                if (solid_[c] || s.labels[c] == kSolid) continue;  // solids and open nozzles
                if (int(s.counts[c]) > 2 * full(c)) {
                    thin.push_back(std::uint32_t(c));
                } else if (s.counts[c] < full(c) && interior(i, j, k) &&
                           (reseed_exclusion_.empty() || !reseed_exclusion_[c])) {
                    slot[c] = std::int32_t(fill.size());
                    fill.push_back(std::uint32_t(c));
                }
            }
    if (thin.empty() && fill.empty()) return 0;
    // One pass over the markers: thin (keep the first per_cell of a crowded cell, in marker
    // order) and record which sub-cells of the cells to fill are occupied.
    std::vector<std::uint16_t> kept(s.grid.cell_count(), 0);
    std::vector<std::uint8_t> crowded(s.grid.cell_count(), 0), keep(s.markers.size(), 1);
    for (std::uint32_t c : thin) crowded[c] = 1;
    std::vector<std::uint64_t> occupied(fill.size(), 0);
    // Next to a moving obstacle, which crowds the markers it pushes and leaves behind, a
    // crowded cell's markers beyond per_cell move to a face neighbour with room (the
    // emptiest one of the liquid below per_cell, at a sub-cell outside any obstacle), so
    // the volume they stand for spreads instead of vanishing; elsewhere, and where no
    // neighbour has room, they are dropped. (Near a paddle sweeping a tank, dropping them
    // lost 12.8 % of the liquid in 5 s, moving them 9.7 %; moving them everywhere keeps 95.6
    // %, but lets a dam break's splash grow its volume by 7 %: the crowding there spreads
    // again by itself.)
    std::vector<std::uint16_t> moved_in(s.grid.cell_count(), 0);
    auto near_moving = [&](const Vec3i& c) {  // the box the moving obstacles cover now
        return (c.array() >= moving_lo_.array()).all() && (c.array() < moving_hi_.array()).all();
    };
    auto relocate = [&](std::size_t m, const Vec3i& c) {
        int best = -1, room = 0;
        for (int a = 0; a < 3; ++a)
            for (int side : {-1, 1}) {
                const Vec3i q = c + side * unit(a);
                if (!cell.in_bounds(q.x(), q.y(), q.z())) continue;
                const std::size_t qi = cell.index(q.x(), q.y(), q.z());
                if (solid_[qi] || s.labels[qi] == kSolid || s.counts[qi] == 0 || slot[qi] >= 0)
                    continue;
                const int free = full(qi) - int(s.counts[qi]) - int(moved_in[qi]);
                if (free > room) room = free, best = int(qi);
            }
        if (best < 0) return false;
        const std::size_t qi = std::size_t(best);
        const int b = int(s.counts[qi] + moved_in[qi]) % (n * n * n);
        const Vec3 local = site_centre(b, n);
        Vec3 jit;
        for (int a = 0; a < 3; ++a) jit[a] = params_.jitter * hash_unit(s.steps, m, 3 + a);
        const Vec3 x = origin_ + h * cell_coords(qi).cast<Real>() + sub * (local + jit);
        if (context_.obstacles && context_.obstacles->distance(x) < 0) return false;
        s.markers.position[m] = x;
        ++moved_in[qi];
        return true;
    };
    for (std::size_t m = 0; m < s.markers.size(); ++m) {
        const Vec3 g = (s.markers.position[m] - origin_) / h;
        const Vec3i c = g.array().floor().cast<int>();
        if (!cell.in_bounds(c.x(), c.y(), c.z())) continue;
        const std::size_t ci = cell.index(c.x(), c.y(), c.z());
        if (crowded[ci] && kept[ci]++ >= full(ci) && !(near_moving(c) && relocate(m, c)))
            keep[m] = 0;
        if (slot[ci] >= 0) {
            const Vec3i b = ((g - c.cast<Real>()) * Real(n)).array().floor().cast<int>().min(n - 1);
            occupied[std::size_t(slot[ci])] |= std::uint64_t(1)
                                               << ((b.z() * n + b.y()) * n + b.x());
        }
    }
    const std::size_t before = s.markers.size();
    if (!thin.empty()) s.markers.keep_if(keep);
    auto& phase = s.markers.scalar("phase");
    std::size_t added = 0;
    for (std::size_t q = 0; q < fill.size(); ++q) {
        const std::uint32_t c = fill[q];
        const Vec3 corner = origin_ + h * cell_coords(c).cast<Real>();
        int missing = full(c) - s.counts[c];
        for (int b = 0; b < n * n * n && missing > 0; ++b) {
            if (occupied[q] >> b & 1) continue;
            const Vec3 local = site_centre(b, n);
            Vec3 jit;
            for (int a = 0; a < 3; ++a)
                jit[a] = params_.jitter * hash_unit(s.steps, std::uint64_t(c) * 64 + b, a);
            // (not where an obstacle is: a cell its surface crosses holds less liquid)
            const std::optional<Vec3> x =
                open_marker_site(corner + sub * (local + jit), corner + sub * local);
            if (!x) continue;
            s.markers.position.push_back(*x);
            phase.push_back(0);
            ++added;
            --missing;
        }
    }
    count_markers(s);
    return added + before - (s.markers.size() - added);
}

bool MacLiquid::face_touches_fluid(const State& s, int axis, int i, int j, int k) const {
    const Vec3i hi(i, j, k), lo = hi - unit(axis);
    auto fluid = [&](const Vec3i& c) {
        return (c.array() >= 0).all() && (c.array() < cells_.array()).all() &&
               s.labels[(std::size_t(c.z()) * cells_.y() + c.y()) * cells_.x() + c.x()] == kFluid;
    };
    return fluid(lo) || fluid(hi);
}

void MacLiquid::advect_velocity(State& s, Real dt) const {
    const MacGrid old = s.grid;
    for (int a = 0; a < 3; ++a) {
        ScalarGrid<Real>& f = s.grid.face(a);
        const ScalarGrid<Real>& f_old = old.face(a);
        for_each_node(f.dims(), [&](int i, int j, int k) {
            // Only faces beside the liquid: every other face is overwritten by
            // extrapolate_velocity before anything reads it.
            if (!face_touches_fluid(s, a, i, j, k)) return;
            const Vec3 x = f.position(i, j, k);
            const Vec3 mid = x - Real(0.5) * dt * old.velocity(x);
            const Vec3 back = x - dt * old.velocity(mid);
            f(i, j, k) = f_old.sample(back);  // sample() clamps to the face lattice
        });
    }
}

void MacLiquid::add_forces(State& s, Real dt) const {
    s.external_max = 0;
    for (int a = 0; a < 3; ++a)
        for (Real v : external_.face(a).values())
            s.external_max = std::max(s.external_max, std::abs(v));
    const Vec3 g = context_.gravity + params_.shake.at(s.time + dt / 2);
    for (int a = 0; a < 3; ++a) {
        ScalarGrid<Real>& f = s.grid.face(a);
        const ScalarGrid<Real>& ext = external_.face(a);
        for_each_node(f.dims(), [&](int i, int j, int k) {
            if (face_touches_fluid(s, a, i, j, k)) f(i, j, k) += dt * (g[a] + ext(i, j, k));
        });
    }
}

void MacLiquid::enforce_solid_faces(State& s) const {
    // Nozzle faces first, so a wall between a nozzle and an obstacle stays a wall.
    for (std::size_t e = 0; e < inflow_cells_.size(); ++e) {
        if (!params_.inflow[e].active(s.time)) continue;
        const Vec3& u = params_.inflow[e].region.velocity;
        for (std::uint32_t c : inflow_cells_[e]) {
            const Vec3i q = cell_coords(c);
            for (int a = 0; a < 3; ++a) {
                ScalarGrid<Real>& f = s.grid.face(a);
                const Vec3i hi = q + unit(a);
                f(q.x(), q.y(), q.z()) = u[a];
                f(hi.x(), hi.y(), hi.z()) = u[a];
            }
        }
    }
    // The walls at rest, then the moving obstacles' (which override the rest where both are).
    for (int a = 0; a < 3; ++a) {
        std::vector<Real>& v = s.grid.face(a).values();
        for (std::uint32_t n : solid_faces_[a]) v[n] = wall_velocity_[a][n];
        for (std::uint32_t n : moving_faces_[a]) v[n] = wall_velocity_[a][n];
    }
}

void MacLiquid::build_pressure_system(const State& s, Real dt, PoissonSystem& A,
                                      std::vector<Real>& rhs,
                                      const std::vector<std::uint8_t>* released) const {
    const Real h = params_.cell_size;
    const Real scale = dt / (params_.density * h * h);
    const auto cell = s.grid.make_cell_grid<std::uint8_t>();
    std::vector<std::uint8_t> fluid(s.labels.size());
    for (std::size_t c = 0; c < fluid.size(); ++c)
        fluid[c] = s.labels[c] == kFluid && !(released && (*released)[c]);
    A.reset(cells_, fluid);
    rhs.assign(s.labels.size(), Real(0));
    auto label = [&](int i, int j, int k) {
        return cell.in_bounds(i, j, k) ? s.labels[cell.index(i, j, k)] : std::uint8_t(kSolid);
    };
    auto unknown = [&](int i, int j, int k) {
        return cell.in_bounds(i, j, k) && fluid[cell.index(i, j, k)];
    };
    for_each_node(cells_, [&](int i, int j, int k) {
        const std::size_t c = cell.index(i, j, k);
        if (!fluid[c]) return;
        // Bridson 2015 §5.3: a FLUID neighbour adds scale to the diagonal and couples with
        // -scale. An AIR neighbour is the ghost-fluid surface (Gibou et al. 2002): p = 0 at
        // the fraction theta of the way, so it adds scale / theta. SOLID neighbours add
        // nothing: their faces already carry the wall velocity, which -div includes. Each
        // face's term is weighted by its mobility (1 but where a solid is immersed). A
        // released FLUID neighbour holds p = 0 at its centre: scale on the diagonal alone.
        Real diag = 0;
        const Real air = scale / surface_theta(s, c);
        for (int a = 0; a < 3; ++a)
            for (int side : {-1, 1}) {
                const Vec3i q = Vec3i(i, j, k) + side * unit(a);
                const std::uint8_t l = label(q.x(), q.y(), q.z());
                const Vec3i face = side > 0 ? q : Vec3i(i, j, k);
                const Real w = face_weight(s, a, face) * open_fraction(a, face);
                if (l == kFluid) diag += scale * w;
                if (l == kAir) diag += air * w;
            }
        A.diag[c] = diag;
        for (int a = 0; a < 3; ++a) {
            const Vec3i q = Vec3i(i, j, k) + unit(a);
            if (unknown(q.x(), q.y(), q.z()))
                (a == 0   ? A.plus_x
                 : a == 1 ? A.plus_y
                          : A.plus_z)[c] = -scale * face_weight(s, a, q) * open_fraction(a, q);
        }
        rhs[c] = -divergence(s, i, j, k);
    });
}

Real MacLiquid::divergence(const State& s, int i, int j, int k) const {
    // Batty et al. 2007: a face's flux is its open share's velocity plus the wall's share's.
    Real net = 0;
    for (int a = 0; a < 3; ++a) {
        const ScalarGrid<Real>& f = s.grid.face(a);
        for (int side : {0, 1}) {
            const std::size_t n =
                f.index(i + side * (a == 0), j + side * (a == 1), k + side * (a == 2));
            const Real w = open_[a][n];
            const Real flux = w * f.values()[n] + (1 - w) * wall_velocity_[a][n];
            net += side ? flux : -flux;
        }
    }
    return net / params_.cell_size;
}

bool MacLiquid::viscosity_is_implicit(Real dt) const {
    const Real h = params_.cell_size;
    return params_.viscosity * dt / (h * h) > Real(1) / 6;
}

void MacLiquid::build_viscosity_system(const State& s, int a, Real dt, PoissonSystem& A,
                                       std::vector<Real>& rhs) const {
    // PHYSICS.md §1.3c on the faces of axis a: h^2 L(u)_f = sum of the six neighbours' values
    // g_n minus 6 u_f. A neighbour that is itself unknown couples; an AIR face gives its
    // extrapolated value; across a wall (a tangential neighbour on a solid face or off the
    // grid) the ghost is u_f for free slip and 2 u_wall - u_f for no slip; a fixed normal
    // face (wall, nozzle) gives its value. Backward Euler: (I - alpha h^2 L) u = u*.
    const Real alpha = params_.viscosity * dt / (params_.cell_size * params_.cell_size);
    const ScalarGrid<Real>& f = s.grid.face(a);
    const Vec3i d = f.dims();
    auto fixed = [&](int i, int j, int k) {  // a face with a solid (or nozzle) cell beside it
        const Vec3i hi(i, j, k), lo = hi - unit(a);
        auto solid = [&](const Vec3i& c) {
            return (c.array() < 0).any() || (c.array() >= cells_.array()).any() ||
                   s.labels[(std::size_t(c.z()) * cells_.y() + c.y()) * cells_.x() + c.x()] ==
                       kSolid;
        };
        return solid(lo) || solid(hi) || open_[a][f.index(i, j, k)] == 0;
    };
    std::vector<std::uint8_t> unknown(f.size(), 0);
    for_each_node(d, [&](int i, int j, int k) {
        unknown[f.index(i, j, k)] = face_touches_fluid(s, a, i, j, k) && !fixed(i, j, k);
    });
    A.reset(d, unknown);
    rhs.assign(f.size(), Real(0));
    const BoundaryCondition walls = params_.domain_boundary;
    for_each_node(d, [&](int i, int j, int k) {
        const std::size_t n = f.index(i, j, k);
        if (!unknown[n]) return;
        const Real u = f.values()[n];
        Real terms = 0, constant = 0;
        for (int b = 0; b < 3; ++b)
            for (int side : {-1, 1}) {
                const Vec3i q = Vec3i(i, j, k) + side * unit(b);
                const bool inside = f.in_bounds(q.x(), q.y(), q.z());
                const std::size_t m = inside ? f.index(q.x(), q.y(), q.z()) : 0;
                if (inside && unknown[m]) {
                    terms += 1;
                    if (side > 0) (b == 0 ? A.plus_x : b == 1 ? A.plus_y : A.plus_z)[n] = -alpha;
                    continue;
                }
                const int wall = !inside ? 1 + int(walls) : face_boundary_[a][m];
                if (b != a && wall != 0) {
                    if (BoundaryCondition(wall - 1) == BoundaryCondition::no_slip) {
                        terms += 2;  // g = 2 u_wall - u_f
                        constant += 2 * (inside ? f.values()[m] : Real(0));
                    }
                    continue;  // free slip: g = u_f, no term
                }
                terms += 1;
                constant += f.values()[m];
            }
        A.diag[n] = 1 + alpha * terms;
        rhs[n] = u + alpha * constant;
    });
}

void MacLiquid::apply_viscosity(State& s, Real dt) {
    const bool implicit = viscosity_is_implicit(dt);
    viscosity_pcg_ = PcgStats();
    PoissonSystem& A = system_;
    std::vector<Real>& rhs = rhs_;
    std::vector<Real> u, Au;
    for (int a = 0; a < 3; ++a) {
        build_viscosity_system(s, a, dt, A, rhs);
        std::vector<Real>& face = s.grid.face(a).values();
        if (implicit) {
            const PcgStats st =
                solve_pcg(A, rhs, u, params_.pcg_tolerance, params_.pcg_max_iterations, work_,
                          params_.preconditioner);
            viscosity_pcg_.iterations += st.iterations;
            viscosity_pcg_.residual = std::max(viscosity_pcg_.residual, st.residual);
            viscosity_pcg_.rhs = std::max(viscosity_pcg_.rhs, st.rhs);
            viscosity_pcg_.converged = viscosity_pcg_.converged && st.converged;
            for (std::uint32_t n : A.rows) face[n] = u[n];
        } else {
            // FTCS: u + dt nu L(u) = u + (b - A u) with the same stencil.
            A.apply(face, Au);
            for (std::uint32_t n : A.rows) face[n] += rhs[n] - Au[n];
        }
    }
    if (implicit && !viscosity_pcg_.converged)
        log::warn(
            "{}: viscosity solve stopped after {} iterations at t = {:.4f} s; raise "
            "pcg_max_iterations",
            kName, viscosity_pcg_.iterations, double(s.time));
    check_finite(s, "apply_viscosity");
}

Real MacLiquid::face_weight(const State& s, int axis, const Vec3i& face) const {
    if (face_weight_[axis].empty()) return 1;
    return face_weight_[axis][s.grid.face(axis).index(face.x(), face.y(), face.z())];
}

void MacLiquid::share_faces_with_immersed_solids(State& s) {
    for (auto& w : face_weight_) w.clear();
    if (immersed_.empty()) return;
    if (immersed_.cell_volume.size() != s.grid.cell_count())
        throw Error(std::string(kName) + ": immersed solids on another grid than the liquid's");
    const Real h3 = params_.cell_size * params_.cell_size * params_.cell_size;
    const auto cell = s.grid.make_cell_grid<std::uint8_t>();
    for (int a = 0; a < 3; ++a) {
        ScalarGrid<Real>& f = s.grid.face(a);
        const std::vector<Real>& mass = immersed_.mass.face(a).values();
        const std::vector<Real>& volume = immersed_.volume.face(a).values();
        const std::vector<Real>& momentum = immersed_.momentum.face(a).values();
        face_weight_[a].assign(f.size(), Real(1));
        liquid_velocity_[a].resize(f.size());
        for_each_node(f.dims(), [&](int i, int j, int k) {
            const std::size_t n = f.index(i, j, k);
            if (!(mass[n] > 0)) return;
            // The faces the projection acts on: a FLUID side, no SOLID side.
            const Vec3i hi(i, j, k), lo = hi - unit(a);
            if (!cell.in_bounds(lo.x(), lo.y(), lo.z()) || !cell.in_bounds(i, j, k)) return;
            const std::uint8_t ll = s.labels[cell.index(lo.x(), lo.y(), lo.z())];
            const std::uint8_t lh = s.labels[cell.index(i, j, k)];
            if (ll == kSolid || lh == kSolid || (ll != kFluid && lh != kFluid)) return;
            // A fraction phi of the face is the solid's: the face carries the volume flux
            // (1 - phi) u_liquid + phi u_solid, and the pressure accelerates each share by
            // its own density, so the face's term is (1 - phi) + phi rho_liquid / rho_solid.
            const Real phi = std::min(Real(1), volume[n] / h3);
            const Real ratio = params_.density * volume[n] / mass[n];
            liquid_velocity_[a][n] = f.values()[n];
            f.values()[n] = (1 - phi) * f.values()[n] + phi * momentum[n] / mass[n];
            face_weight_[a][n] = (1 - phi) + phi * ratio;
        });
    }
}

void MacLiquid::release_from_walls(State& s, Real dt, Real tol) {
    // u.n >= v_wall.n as a complementarity in the solve: a wall cell's pressure p >= 0, and
    // where p would be negative the wall is pulling, so the cell is freed (p = 0, the liquid
    // may leave it) and the system solved again, until no wall cell is in tension (an active
    // set; liquid hanging from a lid frees its top row in one pass, and then nothing pulls).
    const auto cell = s.grid.make_cell_grid<std::uint8_t>();
    auto at_wall = [&](std::size_t c) {
        const Vec3i q = cell_coords(c);
        for (int a = 0; a < 3; ++a)
            for (int side : {-1, 1}) {
                const Vec3i n = q + side * unit(a);
                if (!cell.in_bounds(n.x(), n.y(), n.z()) ||
                    s.labels[cell.index(n.x(), n.y(), n.z())] == kSolid ||
                    open_fraction(a, side > 0 ? n : q) < 1)
                    return true;
            }
        return false;
    };
    released_.assign(s.labels.size(), 0);
    constexpr int kPasses = 8;
    int iterations = pcg_.iterations;
    for (int pass = 0; pass < kPasses; ++pass) {
        bool any = false;
        for (std::uint32_t c : system_.rows)
            if (s.pressure[c] < 0 && at_wall(c)) released_[c] = 1, any = true;
        if (!any) break;
        build_pressure_system(s, dt, system_, rhs_, &released_);
        pcg_ = solve_pcg(system_, rhs_, s.pressure, tol, params_.pcg_max_iterations, work_,
                         params_.preconditioner);
        iterations += pcg_.iterations;
        for (std::size_t c = 0; c < released_.size(); ++c)
            if (released_[c]) s.pressure[c] = 0;
    }
    pcg_.iterations = iterations;
}

void MacLiquid::project_pressure(State& s, Real dt) {
    PoissonSystem& A = system_;
    std::vector<Real>& rhs = rhs_;
    build_pressure_system(s, dt, A, rhs);
    // Below ~20 ulps the residual recurrence of CG in float stagnates: never ask for less.
    const Real tol =
        std::max(params_.pcg_tolerance, Real(20) * std::numeric_limits<Real>::epsilon());
    pcg_ = solve_pcg(A, rhs, s.pressure, tol, params_.pcg_max_iterations, work_,
                     params_.preconditioner);
    if (params_.separating_walls) release_from_walls(s, dt, tol);
    if (!pcg_.converged)
        log::warn(
            "{}: pressure solve stopped after {} iterations at residual {:.3g} (target "
            "{:.3g}) at t = {:.4f} s; raise pcg_max_iterations",
            kName, pcg_.iterations, pcg_.residual, double(tol) * pcg_.rhs, double(s.time));
    for (std::uint32_t c : A.rows)
        if (!std::isfinite(s.pressure[c])) {
            const Vec3i q = cell_coords(c);
            throw NumericalError(std::string(kName) + ": non-finite pressure in cell (" +
                                 std::to_string(q.x()) + ", " + std::to_string(q.y()) + ", " +
                                 std::to_string(q.z()) + ") at t = " + std::to_string(s.time) +
                                 " s; lower the time step or cfl");
        }
    // u -= dt / (rho h) grad p on every face with a FLUID side and no SOLID side.
    const Real k_grad = dt / (params_.density * params_.cell_size);
    const Real h3 = params_.cell_size * params_.cell_size * params_.cell_size;
    const auto cell = s.grid.make_cell_grid<std::uint8_t>();
    const bool immersed = !immersed_.empty();
    if (immersed) {
        if (solid_change_.cell_count() != s.grid.cell_count())
            solid_change_ = MacGrid(cells_, origin_, params_.cell_size);
        for (int a = 0; a < 3; ++a)
            std::fill(solid_change_.face(a).values().begin(), solid_change_.face(a).values().end(),
                      Real(0));
    }
    for (int a = 0; a < 3; ++a) {
        ScalarGrid<Real>& f = s.grid.face(a);
        ScalarGrid<Real>& change = solid_change_.face(a);
        for_each_node(f.dims(), [&](int i, int j, int k) {
            const Vec3i hi(i, j, k), lo = hi - unit(a);
            if (!cell.in_bounds(lo.x(), lo.y(), lo.z()) || !cell.in_bounds(i, j, k)) return;
            const std::size_t cl = cell.index(lo.x(), lo.y(), lo.z()), ch = cell.index(i, j, k);
            const std::uint8_t ll = s.labels[cl], lh = s.labels[ch];
            if (ll == kSolid || lh == kSolid || (ll != kFluid && lh != kFluid)) return;
            const std::size_t n = f.index(i, j, k);
            if (open_[a][n] == 0) return;
            // The AIR side's ghost pressure extends the linear profile that is 0 at the
            // surface: p_ghost = p (1 - 1/theta).
            const Real pl =
                ll == kFluid ? s.pressure[cl] : s.pressure[ch] * (1 - 1 / surface_theta(s, ch));
            const Real ph =
                lh == kFluid ? s.pressure[ch] : s.pressure[cl] * (1 - 1 / surface_theta(s, cl));
            const Real du = -k_grad * (ph - pl);  // of liquid; a solid's share: rho_l / rho_s du
            if (!immersed || !(immersed_.mass.face(a).values()[n] > 0)) {
                f.values()[n] += face_weight(s, a, hi) * du;
                return;
            }
            // A face shared with a solid: the liquid keeps its own velocity, changed by the
            // pressure alone (no exchange but the pressure's, so the pair conserves momentum
            // and the solid slips past the liquid); where the solid fills the face, the face
            // takes the solid's velocity.
            const Real mass = immersed_.mass.face(a).values()[n];
            const Real volume = immersed_.volume.face(a).values()[n];
            const Real ratio = params_.density * volume / mass;
            change(i, j, k) = ratio * du;
            const Real solid = immersed_.momentum.face(a).values()[n] / mass + ratio * du;
            f.values()[n] = volume < h3 ? liquid_velocity_[a][n] + du : solid;
        });
    }
    check_finite(s, "project_pressure");
}

void MacLiquid::extrapolate_velocity(State& s) const {
    // Foster & Fedkiw 2001: layer by layer, each unknown face takes the mean of its known
    // neighbours on its own lattice; known = beside a FLUID cell (and open, with fractional
    // walls: the closed faces are extrapolated into too). Faces still unknown after the band
    // are zeroed, then walls re-imposed. Each layer reads only the previous layer's knowns,
    // so the result does not depend on the order (or thread) of the updates.
    const int layers = extrapolation_layers();
    std::vector<std::uint8_t> reached[3];
    for (int a = 0; a < 3; ++a) {
        ScalarGrid<Real>& f = s.grid.face(a);
        const Vec3i d = f.dims();
        std::vector<std::uint8_t>& known = reached[a];
        known.assign(f.size(), 0);
        for_each_node(d, [&](int i, int j, int k) {
            const std::size_t n = f.index(i, j, k);
            known[n] = face_touches_fluid(s, a, i, j, k) && (!fractional() || open_[a][n] > 0);
        });
        // An open nozzle's faces are known too: liquid leaving it keeps the nozzle velocity
        // instead of meeting still air faces.
        for (std::size_t e = 0; e < inflow_cells_.size(); ++e)
            if (params_.inflow[e].active(s.time))
                for (std::uint32_t c : inflow_cells_[e]) {
                    const Vec3i lo = cell_coords(c), hi = lo + unit(a);
                    known[f.index(lo.x(), lo.y(), lo.z())] = 1;
                    known[f.index(hi.x(), hi.y(), hi.z())] = 1;
                }
        // The band grows from a frontier (the faces that became known in the last layer), so
        // a layer costs the band's size, not the grid's.
        std::vector<std::uint32_t> frontier, candidates;
        for (std::size_t n = 0; n < f.size(); ++n)
            if (known[n]) frontier.push_back(std::uint32_t(n));
        std::vector<Real> value;
        const Vec3i stride(1, d.x(), d.x() * d.y());
        for (int layer = 0; layer < layers && !frontier.empty(); ++layer) {
            candidates.clear();
            for (std::uint32_t n : frontier) {
                const Vec3i p(int(n % d.x()), int(n / d.x() % d.y()), int(n / stride.z()));
                for (int b = 0; b < 3; ++b)
                    for (int side : {-1, 1}) {
                        const int q = p[b] + side;
                        if (q < 0 || q >= d[b]) continue;
                        const std::uint32_t m = std::uint32_t(n + side * stride[b]);
                        if (known[m]) continue;
                        known[m] = 2;  // a candidate of this layer, not yet readable
                        candidates.push_back(m);
                    }
            }
            value.resize(candidates.size());
            parallel_for(
                0, candidates.size(),
                [&](std::size_t c) {
                    const std::uint32_t n = candidates[c];
                    const Vec3i p(int(n % d.x()), int(n / d.x() % d.y()), int(n / stride.z()));
                    Real sum = 0;
                    int count = 0;
                    for (int b = 0; b < 3; ++b)
                        for (int side : {-1, 1}) {
                            const int q = p[b] + side;
                            if (q < 0 || q >= d[b]) continue;
                            const std::uint32_t m = std::uint32_t(n + side * stride[b]);
                            if (known[m] != 1) continue;
                            sum += f.values()[m];
                            ++count;
                        }
                    value[c] = sum / Real(count);  // a candidate has a known neighbour
                },
                256);
            for (std::size_t c = 0; c < candidates.size(); ++c) {
                f.values()[candidates[c]] = value[c];
                known[candidates[c]] = 1;
            }
            frontier.swap(candidates);
        }
        for (std::size_t n = 0; n < f.size(); ++n)
            if (!known[n]) f.values()[n] = 0;
    }
    if (fractional())
        constrain_closed_faces(s, reached);
    else
        enforce_solid_faces(s);
}

void MacLiquid::constrain_closed_faces(State& s,
                                       const std::vector<std::uint8_t> (&reached)[3]) const {
    // Bridson 2015 §5.1 (constrain_velocity): u - ((u - v_wall).n) n at each closed face the
    // extrapolation reached, n the nearest wall's normal (the domain box's or an obstacle's);
    // all read before any is written, so the result does not depend on the order.
    const Aabb& d = context_.domain;
    const ObstacleSet* obstacles = context_.obstacles;
    std::vector<std::pair<std::uint32_t, Real>> constrained[3];
    for (int a = 0; a < 3; ++a) {
        const ScalarGrid<Real>& f = s.grid.face(a);
        for (const auto* list : {&solid_faces_[a], &moving_faces_[a]})
            for (std::uint32_t n : *list) {
                if (!reached[a][n]) continue;
                const Vec3i q(int(n % f.dims().x()), int(n / f.dims().x() % f.dims().y()),
                              int(n / (std::size_t(f.dims().x()) * f.dims().y())));
                if (q[a] == 0 || q[a] == cells_[a]) continue;
                const Vec3 x = f.position(q.x(), q.y(), q.z());
                // The domain box's nearest side, unless an obstacle is nearer.
                const Vec3 below = x - d.min, above = d.max - x;
                int side_axis = 0;
                Real nearest = std::numeric_limits<Real>::infinity();
                Vec3 normal = Vec3::Zero(), wall = Vec3::Zero();
                for (int b = 0; b < 3; ++b)
                    for (Real gap : {below[b], above[b]})
                        if (gap < nearest) nearest = gap, side_axis = b;
                normal[side_axis] = below[side_axis] <= above[side_axis] ? 1 : -1;
                BoundaryCondition bc = params_.domain_boundary;
                if (obstacles && !obstacles->empty()) {
                    const ObstacleHit hit = obstacles->closest(x);
                    if (hit.index >= 0 && hit.distance < nearest) {
                        const Obstacle& o = (*obstacles)[std::size_t(hit.index)];
                        normal = hit.normal, wall = o.velocity(x), bc = o.boundary;
                    }
                }
                const Vec3 u = s.grid.velocity(x);
                const Real value = bc == BoundaryCondition::no_slip
                                       ? wall[a]
                                       : u[a] - (u - wall).dot(normal) * normal[a];
                constrained[a].emplace_back(n, value);
            }
    }
    enforce_solid_faces(s);
    for (int a = 0; a < 3; ++a)
        for (const auto& [n, value] : constrained[a]) s.grid.face(a).values()[n] = value;
}

void MacLiquid::advect_markers(State& s, Real dt) const {
    const Real h = params_.cell_size;
    auto& x = s.markers.position;
    const ObstacleSet* obstacles = context_.obstacles;
    const auto cell = s.grid.make_cell_grid<std::uint8_t>();
    // Markers stay a hair inside the grid box so they always label a cell.
    const Vec3 lo = origin_.array() + Real(1e-3) * h;
    // (fractional walls: inside the domain box too, whose walls may cut the last cells)
    const Vec3 top = origin_ + h * cells_.cast<Real>();
    const Vec3 hi =
        (fractional() ? top.cwiseMin(context_.domain.max) : top).array() - Real(1e-3) * h;
    parallel_for(
        0, x.size(),
        [&](std::size_t m) {
            const Vec3 mid = x[m] + Real(0.5) * dt * s.grid.velocity(x[m]);
            Vec3 p = x[m] + dt * s.grid.velocity(mid);
            // Out of the obstacles to their nearest surface point (closest()), then out of
            // any cell labelled SOLID into the nearest non-solid neighbour cell.
            // A moving surface is met where it will be at the step's end: it advances
            // dt v.n along its normal (the markers it pushes go ahead of it).
            if (obstacles && !obstacles->empty()) {
                const ObstacleHit hit = obstacles->closest(p);
                if (hit.index >= 0) {
                    const Obstacle& o = (*obstacles)[std::size_t(hit.index)];
                    const Real ahead =
                        o.moves() ? std::max(Real(0), dt * o.velocity(p).dot(hit.normal)) : 0;
                    if (hit.distance < ahead)
                        p += (Real(1e-3) * h + ahead - hit.distance) * hit.normal;
                }
            }
            p = p.cwiseMax(lo).cwiseMin(hi);
            const Vec3i c = ((p - origin_) / h).array().floor().cast<int>();
            // (static walls only: a moving obstacle's cells lag its surface by up to half a
            // cell, and markers it left behind in them are liquid, which the snap would
            // crowd into the next cell at every step: 8 % of a tank's volume in 0.6 s
            // behind a piston)
            if (cell.in_bounds(c.x(), c.y(), c.z()) &&
                static_solid_[cell.index(c.x(), c.y(), c.z())]) {
                Real best = std::numeric_limits<Real>::infinity();
                Vec3 target = p;
                for (int dk = -1; dk <= 1; ++dk)
                    for (int dj = -1; dj <= 1; ++dj)
                        for (int di = -1; di <= 1; ++di) {
                            const Vec3i q = c + Vec3i(di, dj, dk);
                            if (!cell.in_bounds(q.x(), q.y(), q.z()) ||
                                static_solid_[cell.index(q.x(), q.y(), q.z())])
                                continue;
                            const Vec3 qmin = origin_ + h * q.cast<Real>();
                            const Vec3 inset = Vec3::Constant(Real(1e-3) * h);
                            const Vec3 y =
                                p.cwiseMax(qmin + inset).cwiseMin(qmin + Vec3::Constant(h) - inset);
                            const Real d2 = (y - p).squaredNorm();
                            if (d2 < best) {
                                best = d2;
                                target = y;
                            }
                        }
                p = target;
            }
            x[m] = p;
        },
        1024);
    for (std::size_t m = 0; m < x.size(); ++m)
        if (!x[m].allFinite())
            throw NumericalError(std::string(kName) + ": marker " + std::to_string(m) +
                                 " has a non-finite position at t = " + std::to_string(s.time) +
                                 " s; lower the time step or cfl");
}

void MacLiquid::check_finite(const State& s, const char* stage) const {
    const Real limit = context_.max_speed;
    for (int a = 0; a < 3; ++a) {
        const ScalarGrid<Real>& f = s.grid.face(a);
        for (std::size_t n = 0; n < f.size(); ++n)
            if (!(std::abs(f.values()[n]) <= limit)) {  // also catches NaN
                const int i = int(n % f.dims().x()), j = int(n / f.dims().x() % f.dims().y()),
                          k = int(n / (std::size_t(f.dims().x()) * f.dims().y()));
                const Real u = f.values()[n];
                throw NumericalError(std::string(kName) + ": " + stage + ": " +
                                     (std::isfinite(u) ? std::to_string(double(u)) +
                                                             " m/s, beyond limits.max_speed, as "
                                                       : std::string("non-finite ")) +
                                     "xyz"[a] + "-velocity on face (" + std::to_string(i) + ", " +
                                     std::to_string(j) + ", " + std::to_string(k) + ") at " +
                                     where(f.position(i, j, k)) + ", t = " +
                                     std::to_string(s.time) + " s; lower the time step or cfl");
            }
    }
}

ParticleSet MacLiquid::frame(const State& s) const {
    // Markers carry only their position (PHYSICS.md §1.4); the frame gives each the grid
    // velocity where it is.
    ParticleSet out = s.markers;
    auto& v = out.add_vector("v");
    parallel_for(
        0, out.size(), [&](std::size_t m) { v[m] = s.grid.velocity(out.position[m]); }, 4096);
    out.add_scalar("radius").assign(out.size(), marker_radius());
    return out;
}

Json MacLiquid::stats(const State& s) const {
    const Real h = s.grid.cell_size(), cell_volume = h * h * h;
    double volume = 0, energy = 0;
    const Vec3i& n = s.grid.cells();
    for (int k = 0; k < n.z(); ++k)
        for (int j = 0; j < n.y(); ++j)
            for (int i = 0; i < n.x(); ++i) {
                const std::size_t c = (std::size_t(k) * n.y() + j) * n.x() + i;
                if (s.labels.empty() || s.labels[c] != kFluid) continue;
                const double fill = filled_share(s, c);
                const Vec3 centre = s.grid.origin() + h * Vec3(i + 0.5, j + 0.5, k + 0.5);
                volume += fill * cell_volume;
                energy += 0.5 * params_.density * fill * cell_volume *
                          double(s.grid.velocity(centre).squaredNorm());
            }
    return {{"liquid_volume_m3", volume},
            {"kinetic_energy_j", energy},
            {"pressure_iterations", pcg_.iterations}};
}

void MacLiquid::save(const State& s, std::ostream& out) const {
    CheckpointWriter w(out);
    w.string(kName);
    w.pod(s.time);
    w.pod(s.steps);
    w.pod(s.external_max);
    for (int a = 0; a < 3; ++a) w.pod(std::int32_t(cells_[a]));
    for (int a = 0; a < 3; ++a) w.array(s.grid.face(a).values());
    w.array(s.labels);
    w.array(s.pressure);
    w.particles(s.markers);
}

MacLiquid::State MacLiquid::load(std::istream& in) const {
    CheckpointReader r(in);
    if (r.string() != kName) throw IoError(std::string("checkpoint is not a ") + kName + " state");
    State s;
    s.time = r.pod<Real>();
    s.steps = r.pod<std::uint64_t>();
    s.external_max = r.pod<Real>();
    Vec3i cells;
    for (int a = 0; a < 3; ++a) cells[a] = r.pod<std::int32_t>();
    if (cells != cells_)
        throw IoError(std::string(kName) + " checkpoint has another grid than the scene");
    s.grid = MacGrid(cells_, origin_, params_.cell_size);
    for (int a = 0; a < 3; ++a) {
        auto values = r.array<Real>();
        if (values.size() != s.grid.face(a).size())
            throw IoError(std::string(kName) + " checkpoint face array has the wrong size");
        s.grid.face(a).values() = std::move(values);
    }
    s.labels = r.array<std::uint8_t>();
    s.pressure = r.array<Real>();
    if (s.labels.size() != s.grid.cell_count() || s.pressure.size() != s.grid.cell_count())
        throw IoError(std::string(kName) + " checkpoint cell array has the wrong size");
    s.markers = r.particles();
    if (!s.markers.has_scalar("phase"))
        throw IoError(std::string(kName) + " checkpoint lacks the marker phase");
    count_markers(s);
    return s;
}

}  // namespace tide::solvers
