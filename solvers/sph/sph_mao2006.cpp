#include "solvers/sph/sph_mao2006.h"

#include <tbb/parallel_reduce.h>
#include <tbb/task_arena.h>

#include <Eigen/Eigenvalues>
#include <cmath>
#include <functional>
#include <limits>
#include <numbers>
#include <set>

#include "core/checkpoint.h"
#include "core/parallel.h"
#include "solvers/sph/hull.h"
#include "solvers/sph/kernel.h"

namespace tide::solvers {
namespace {

constexpr const char* kName = "sph_mao2006";
/// dfsph with several fluids: of the compression found at a step's start next to another
/// fluid (where the collision model's projection moved particles), the density solve
/// removes at most this much (relative to rho_0) in one step, the rest in the next steps.
/// Removed at once, a projection that left two particles close threw them out at about
/// spacing / dt (87 m/s in the two-fluid db64k); at 0.01 compressions piled up to 100 %.
constexpr Real kInterfaceRelief = Real(0.05);
/// dfsph with several fluids: the projection out of the other fluid's hull (§2.6) moves a
/// particle at most this many spacings a step; the rest waits for the next steps. A dfsph
/// step is about ten times an eos step, so a particle can reach deep into the other fluid,
/// and the whole exit distance (up to 2 h) put it onto its own fluid's particles.
constexpr Real kProjectionStep = Real(0.25);
/// dfsph: the density solve checks its prediction at most this many times a step.
constexpr int kPredictionChecks = 10;
/// dfsph: a step whose density solve did not converge is halved at most this many times.
constexpr int kHalvings = 2;
/// dfsph: the step bound from the whole acceleration counts this quantile of the particles.
constexpr double kAccelerationQuantile = 0.999;

/// dfsph with several fluids: a particle's sums over the other fluids' neighbours for its
/// density and alpha (per unit mass; see densities).
struct CrossSums {
    Real density = 0, squares = 0;
    Vec3 gradient = Vec3::Zero();
    CrossSums& operator+=(const CrossSums& o) {
        density += o.density, squares += o.squares, gradient += o.gradient;
        return *this;
    }
};

}  // namespace

SphMao2006::SphMao2006(SphParams params, const SceneContext& context)
    : params_(std::move(params)), context_(context) {
    h_ = params_.support * params_.spacing;
    // Room for 1.5 times a lattice's neighbour count (4/3 pi support^3) plus 8: more than a
    // splash compresses to; a fuller neighbourhood is queried from the grid again.
    const Real lattice_neighbors =
        Real(4.0 / 3.0 * std::numbers::pi) * std::pow(params_.support, 3);
    listed_capacity_ = 8 * int(std::ceil((Real(1.5) * lattice_neighbors + 8) / 8));
    bulk_neighbors_ = int(Real(0.6) * lattice_neighbors);
    for (const SphFluid& f : params_.fluids) {
        elastic_ |= f.shear_modulus > 0;
        cohesive_ |= f.surface_tension > 0;
    }
    mixed_ = params_.pressure == PressureSolver::dfsph && params_.fluids.size() > 1;
    // Particles on a lattice of `spacing` inside each fluid's regions, fluid by fluid; a
    // site inside two regions belongs to the first listed (a yolk listed before the white it
    // sits in).
    const Real dp = params_.spacing;
    const CubicKernel W(h_);
    auto claimed = [&](const Vec3& x, const Region* before) {
        for (const SphFluid& fluid : params_.fluids)
            for (const Region& r : fluid.regions) {
                if (&r == before) return false;
                if (r.contains(x)) return true;
            }
        return false;
    };
    for (std::size_t f = 0; f < params_.fluids.size(); ++f) {
        const SphFluid& fluid = params_.fluids[f];
        for (const Region& r : fluid.regions) {
            const Aabb b = r.bounds();
            check_lattice_budget(
                context_, kName, b.max - b.min, dp,
                80.0 * sizeof(Real) + 64 + listed_capacity_ * (4.0 + sizeof(float)));
            // One lattice for every region and fluid, half a spacing off the domain's faces
            // (where the walls' tables expect the particles next to them): regions that meet
            // meet without a gap or an overlap, which the mixed density would see.
            const Vec3 origin = context_.domain.min;
            const Vec3i lo = ((b.min - origin) / dp).array().floor().cast<int>();
            const Vec3i hi = ((b.max - origin) / dp).array().ceil().cast<int>();
            for (int k = lo.z(); k < hi.z(); ++k)
                for (int j = lo.y(); j < hi.y(); ++j)
                    for (int i = lo.x(); i < hi.x(); ++i) {
                        const Vec3 x = origin + dp * (Vec3(i, j, k) + Vec3::Constant(Real(0.5)));
                        if (!r.contains(x) || !context_.domain.contains(x) || claimed(x, &r))
                            continue;
                        if (context_.obstacles && context_.obstacles->distance(x) < 0) continue;
                        initial_x_.push_back(x);
                        initial_v_.push_back(r.velocity);
                        fluid_.push_back(std::uint32_t(f));
                        mass_.push_back(fluid.density * dp * dp * dp);
                    }
        }
        // Rest density: the kernel sum of a full lattice, so the initial state is at rest.
        Real sum = 0;
        const int reach = int(std::ceil(h_ / dp));
        for (int k = -reach; k <= reach; ++k)
            for (int j = -reach; j <= reach; ++j)
                for (int i = -reach; i <= reach; ++i) sum += W.value(dp * Vec3(i, j, k).norm());
        rest_.push_back(fluid.density * dp * dp * dp * sum);
    }
    // The walls' share of density and pressure (a lattice continued beyond a plane: the
    // layer a particle resting at half a spacing from it would see, like boundary particles).
    wall_density_.resize(kWallSamples);
    wall_gradient_.resize(kWallSamples);
    const int m = int(std::ceil(h_ / dp));
    for (int q = 0; q < kWallSamples; ++q) {
        const Real d = h_ * Real(q) / Real(kWallSamples - 1);
        Real rho = 0, grad = 0;
        for (int k = 0; k <= m; ++k)
            for (int j = -m; j <= m; ++j)
                for (int i = -m; i <= m; ++i) {
                    const Vec3 rel(dp * Real(i), d + dp / 2 + dp * Real(k), dp * Real(j));
                    const Real r = rel.norm();
                    rho += W.value(r);
                    grad += -W.gradient(rel, r).y();  // towards the wall, as a magnitude
                }
        wall_density_[std::size_t(q)] = rho;
        wall_gradient_[std::size_t(q)] = grad;
    }
    if (initial_x_.empty())
        throw ConfigError(std::string(kName) + ": no particle: the fluids' regions are empty");
    if (context_.obstacles && !context_.obstacles->empty())
        obstacle_lattice_ =
            std::make_shared<ObstacleLattice>(*context_.obstacles, context_.domain, dp, h_);
    // State, forces, stress and its rate, and the per-step neighbour lists.
    const double bytes = double(initial_x_.size()) *
                         (80.0 * sizeof(Real) + 64 + listed_capacity_ * (4.0 + sizeof(float)));
    check_memory_budget(context_, kName, bytes, std::to_string(initial_x_.size()) + " particles");
}

SphParams SphMao2006::read_params(JsonReader& b) {
    SphParams p;
    b.read("spacing", p.spacing, Range::positive(), "initial particle spacing [m]");
    b.read("support", p.support, Range::closed(1.5, 4), "kernel radius h in spacings [-]");
    b.read("sound_speed", p.sound_speed, Range::positive(),
           "numerical sound speed c_0 [m/s]: p = c_0^2 (rho - rho_0); >= 10 x the fastest flow");
    b.read("cfl", p.cfl, Range{0, 1, true}, "fraction of the acoustic and elastic time bound");
    std::string pressure = "eos";
    b.read_choice("pressure", pressure, {"eos", "dfsph"},
                  "eos: weakly compressible, p = c_0^2 (rho - rho_0), steps bound by the sound "
                  "speed; dfsph: a density solve (Bender & Koschier 2015), about ten times "
                  "longer steps");
    p.pressure = pressure == "dfsph" ? PressureSolver::dfsph : PressureSolver::eos;
    b.read("flow_cfl", p.flow_cfl, Range{0, 1, true},
           "dfsph: the step is at most flow_cfl x spacing / fastest speed [-]");
    b.read("density_tolerance", p.density_tolerance, Range{0, 0.1, true},
           "dfsph: mean compression left after the density solve, relative to rho_0 [-]");
    b.read("peak_density_tolerance", p.peak_density_tolerance, Range{0, 0.1, true},
           "dfsph: the largest compression the density solve leaves one particle, relative "
           "to rho_0 [-]");
    b.read("max_iterations", p.max_iterations, Range::closed(1, 10000),
           "dfsph: iterations per step of each solve (density, divergence) at most");
    b.read("divergence_solve", p.divergence_solve,
           "dfsph: make the velocities divergence-free before the forces (Bender & Koschier "
           "2017); false runs the density solve alone, with more iterations");
    b.read("divergence_tolerance", p.divergence_tolerance, Range{0, 0.1, true},
           "dfsph: mean compression rate left after the divergence solve, times the step, "
           "relative to rho_0 [-]");
    b.read("tensile_correction", p.tensile_correction, Range::closed(0, 1),
           "epsilon of the artificial stress against clumping and fracture of elastic fluids "
           "(Gray et al. 2001); 0 = off");
    b.read("collision", p.collision,
           "the Mao & Yang collision model between fluids; false lets them pass through");
    b.read("alternate_order", p.alternate_order,
           "alternate which fluid is projected out of the other first (Mao & Yang §2.6); "
           "false always moves the first fluid first, which biases the deformation");
    std::string hull = "small";
    b.read_choice("hull", hull, {"small", "cgal"},
                  "convex hull of the collision test: small (allocation-free, fast) or cgal "
                  "(the reference)");
    p.hull = hull == "cgal" ? HullMethod::cgal : HullMethod::small;
    std::set<std::string> names;
    for (auto& r : b.objects("fluids", "the fluids: each its regions and material")) {
        SphFluid f;
        f.name = "fluid" + std::to_string(p.fluids.size() + 1);
        r.read("name", f.name, "file stem and material name");
        if (!names.insert(f.name).second) r.fail("name", "'" + f.name + "' is used twice");
        for (auto& g : r.objects("regions", "boxes, spheres and meshes the fluid starts in")) {
            f.regions.push_back(read_region(g));
            g.finish();
        }
        if (f.regions.empty()) r.fail("regions", "a fluid needs at least one region");
        r.read("density", f.density, Range::positive(),
               "rest density rho_0 [kg/m^3]; a particle's mass is rho_0 spacing^3");
        r.read("viscosity", f.viscosity, Range::non_negative(), "dynamic viscosity mu [Pa s]");
        r.read("shear_modulus", f.shear_modulus, Range::non_negative(),
               "Ms [Pa] of the Maxwell stress: higher is more elastic; 0 = Newtonian");
        r.read("relaxation_time", f.relaxation_time, Range::positive(),
               "lambda_r [s]: the elastic stress relaxes in this time");
        r.read("surface_tension", f.surface_tension, Range::non_negative(),
               "cohesion and surface tension gamma of Akinci et al. 2013 [N m^3/kg^2]: holds "
               "a blob together; 0 = none");
        r.finish();
        p.fluids.push_back(f);
    }
    if (p.fluids.empty()) b.fail("fluids", "at least one fluid is needed");
    return p;
}

std::vector<std::string> SphMao2006::phase_names() const {
    std::vector<std::string> n;
    for (const SphFluid& f : params_.fluids) n.push_back(f.name);
    return n;
}

void SphMao2006::init(State& s) const {
    s = State();
    s.x = initial_x_;
    s.v = initial_v_;
    s.stress.assign(s.x.size(), Mat3::Zero());
    s.stiffness.assign(s.x.size(), 0);
    s.stiffness_v.assign(s.x.size(), 0);
}

Real SphMao2006::max_stable_dt(const State& s) const {
    // PHYSICS.md §2.9 with s = h/2: acoustic + elastic CFL, force, viscosity, relaxation.
    const Real sl = h_ / 2;
    Real vmax = 0;
    for (const Vec3& v : s.v) vmax = std::max(vmax, v.norm());
    // (a moving obstacle's surface too: still water must not be stepped past a paddle)
    if (context_.obstacles) vmax = std::max(vmax, context_.obstacles->max_surface_speed());
    Real dt = std::numeric_limits<Real>::infinity();
    const bool dfsph = params_.pressure == PressureSolver::dfsph;
    // DFSPH: the flow speed bounds the step (Bender & Koschier 2015, §4), not the sound.
    if (dfsph && vmax > 0) dt = std::min(dt, params_.flow_cfl * params_.spacing / vmax);
    for (std::size_t f = 0; f < params_.fluids.size(); ++f) {
        const SphFluid& fl = params_.fluids[f];
        const Real c0 = dfsph ? Real(0) : params_.sound_speed;
        const Real cl = std::sqrt(c0 * c0 + Real(4.0 / 3.0) * fl.shear_modulus / rest_[f]);
        if (cl > 0) dt = std::min(dt, params_.cfl * sl / (cl + vmax));
        if (fl.viscosity > 0) dt = std::min(dt, Real(0.125) * sl * sl * rest_[f] / fl.viscosity);
        if (fl.shear_modulus > 0) dt = std::min(dt, Real(0.1) * fl.relaxation_time);
    }
    if (s.max_acceleration > 0) dt = std::min(dt, Real(0.25) * std::sqrt(sl / s.max_acceleration));
    // dfsph: the whole acceleration of the last step (of nearly every particle, see
    // total_acceleration_quantile), the solve's pressure with the rest, may shorten the step
    // to a quarter of what the flow and the forces allow. Counting
    // only the explicit forces let the dam break start with 5 ms steps (g alone), in which
    // the toe's pressure moved particles too far for the solve's linear prediction (5 %
    // compression left where it predicted none); without the floor the bound collapsed
    // the step of two colliding fluids, as the push that removes a compression found at a
    // step's start grows as 1 / dt^2.
    if (dfsph && s.bulk_acceleration > 0)
        dt = std::min(dt,
                      std::max(Real(0.25) * std::sqrt(sl / s.bulk_acceleration), Real(0.25) * dt));
    return dt;
}

void SphMao2006::build_neighbors(const State& s) const {
    // Cells of h/2: a query visits 125 of them, 42 % less volume than 27 cells of h.
    grid_->build(s.x, h_ / 2);
}

Real SphMao2006::wall_table(const std::vector<Real>& table, Real d) const {
    const Real u = std::clamp(d / h_, Real(0), Real(1)) * Real(kWallSamples - 1);
    const int i = std::min(int(u), kWallSamples - 2);
    const Real f = u - Real(i);
    return table[std::size_t(i)] * (1 - f) + table[std::size_t(i) + 1] * f;
}

SphMao2006::WallSums SphMao2006::box_edge_sums(const Vec3& x) const {
    // The lattice continued beyond the box's faces within h of x: along an axis with such a
    // face its sites lie half a spacing and whole spacings beyond the face (as the half-space
    // table's rows), along the others they are aligned with x. Every site beyond any of the
    // faces counts once. The tables of two faces summed count the sites beyond their edge
    // twice (three times beyond a corner): a particle resting in a corner of the start
    // lattice read 5.6 % compressed and was thrown out at 1.4 m/s in the first millisecond.
    const CubicKernel W(h_);
    const Real dp = params_.spacing;
    const Aabb& box = context_.domain;
    const int reach = int(std::ceil(h_ / dp)) + 1;
    Real start[3];
    bool near_min[3], near_max[3];
    for (int a = 0; a < 3; ++a) {
        near_min[a] = x[a] - box.min[a] < h_;
        near_max[a] = box.max[a] - x[a] < h_;
        // (Both faces of an axis are near only in a box thinner than 2h; the lattice then
        // follows the min face.)
        const Real first = near_min[a]   ? box.min[a] + dp / 2
                           : near_max[a] ? box.max[a] - dp / 2
                                         : x[a];
        // The site of the axis's lattice nearest x, then reach sites each way.
        start[a] = first + dp * std::round((x[a] - first) / dp) - dp * Real(reach);
    }
    WallSums sums;
    for (int k = 0; k <= 2 * reach; ++k)
        for (int j = 0; j <= 2 * reach; ++j)
            for (int i = 0; i <= 2 * reach; ++i) {
                const Vec3 site(start[0] + dp * Real(i), start[1] + dp * Real(j),
                                start[2] + dp * Real(k));
                bool beyond = false;
                for (int a = 0; a < 3; ++a)
                    beyond |= (near_min[a] && site[a] < box.min[a]) ||
                              (near_max[a] && site[a] > box.max[a]);
                if (!beyond) continue;
                const Vec3 rel = site - x;
                const Real r = rel.norm();
                if (!(r < h_)) continue;
                sums.density += W.value(r);
                const Vec3 g = W.gradient(rel, r);  // into the fluid, as the tables' push
                sums.push += g;
            }
    return sums;
}

SphMao2006::WallSums SphMao2006::box_walls(const Vec3& x) const {
    // Near an edge or a corner of the domain box its faces are summed as one continued
    // lattice; a single face by its half-space tables.
    const Aabb& box = context_.domain;
    int faces = 0;
    Real distance = 0;
    Vec3 normal = Vec3::Zero();
    for (int a = 0; a < 3; ++a) {
        if (x[a] - box.min[a] < h_) ++faces, distance = x[a] - box.min[a], normal = Vec3::Unit(a);
        if (box.max[a] - x[a] < h_) ++faces, distance = box.max[a] - x[a], normal = -Vec3::Unit(a);
    }
    if (faces >= 2) return box_edge_sums(x);
    WallSums sums;
    if (faces == 1) {
        sums.density = wall_table(wall_density_, distance);
        sums.push = wall_table(wall_gradient_, distance) * normal;
    }
    return sums;
}

bool SphMao2006::on_box_face(const Vec3& x, const ObstacleHit& hit) const {
    // How far x is from the box's faces going into the obstacle (along -normal).
    const Aabb& box = context_.domain;
    Real reach = std::numeric_limits<Real>::infinity();
    for (int a = 0; a < 3; ++a) {
        const Real n = hit.normal[a];
        if (n > Real(1e-6)) reach = std::min(reach, (x[a] - box.min[a]) / n);
        if (n < Real(-1e-6)) reach = std::min(reach, (box.max[a] - x[a]) / -n);
    }
    return reach <= hit.distance + params_.spacing / 4;
}

void SphMao2006::gather(const State& s) {
    const std::size_t n = s.x.size();
    const auto& order = grid_->sorted();
    Work& w = w_;
    w.particle.assign(order.begin(), order.end());
    w.fluid.resize(n), w.mass.resize(n), w.rho.resize(n), w.p.resize(n);
    w.inv_rho.resize(n), w.p_over_rho2.resize(n);
    w.x.resize(n), w.v.resize(n), w.a.resize(n), w.push.resize(n), w.normal.resize(n),
        w.wall.resize(n), w.offset.resize(n), w.predicted.resize(n);
    const bool holds_obstacles = params_.pressure == PressureSolver::dfsph && context_.obstacles &&
                                 !context_.obstacles->empty();
    w.obstacle.resize(holds_obstacles ? n : 0), w.friction.resize(holds_obstacles ? n : 0);
    w.obstacle_share.resize(holds_obstacles ? n : 0);
    const bool moving = holds_obstacles && context_.obstacles->moves();
    w.obstacle_velocity.resize(moving ? n : 0), w.wall_rate.resize(moving ? n : 0);
    if (elastic_) w.stress.resize(n), w.artificial.resize(n), w.rate.resize(n);
    const bool dfsph = params_.pressure == PressureSolver::dfsph;
    if (dfsph) {
        w.alpha.resize(n), w.kappa.resize(n), w.scaled.resize(n);
        w.stiffness.resize(n), w.stiffness_v.resize(n);
        w.gradient.resize(n), w.rate_terms.resize(n), w.push_terms.resize(n);
    }
    w.list.resize(n * listed_capacity_), w.slope.resize(n * listed_capacity_);
    w.listed.resize(n), w.first.resize(n), w.other.resize(n);
    w.crossed.resize(mixed_ ? n : 0);
    parallel_for(
        0, n,
        [&](std::size_t k) {
            const std::uint32_t i = order[k];
            w.fluid[k] = fluid_[i];
            w.mass[k] = mass_[i];
            w.x[k] << grid_->points_sorted()[k] - grid_->origin(), 0;
            w.v[k] << s.v[i], 0;
            if (elastic_) w.stress[k] = s.stress[i];
            if (dfsph) w.stiffness[k] = s.stiffness[i], w.stiffness_v[k] = s.stiffness_v[i];
        },
        4096);
}

void SphMao2006::densities() {
    // §2.1: density from the particle's own fluid only; §2.2: p = c0^2 (rho - rho0), clamped
    // at 0: a free surface's density deficit would otherwise pull it in at tens of m/s and
    // the negative pressure clump particles (tensile instability). The own-fluid neighbours
    // found here are kept for the later passes.
    Work& w = w_;
    const auto& x = grid_->points_sorted();
    const CubicKernel W(h_);
    const Real c2 = params_.sound_speed * params_.sound_speed;
    const bool dfsph = params_.pressure == PressureSolver::dfsph;
    // Gray et al. 2001: the artificial stress is -epsilon sigma / rho^2 along each principal
    // direction in tension (sigma = -p I + T, positive in tension), scaled per pair by
    // (W(r) / W(spacing))^4 in the force pass.
    const Real eps = params_.tensile_correction;
    // The lists of a run of consecutive slots one thread visits follow one another from the
    // run's first slot's share on (slot i's share: from i listed_capacity_ on), so they stay
    // in the run's shares and the later passes stream no unused room (2-5 % of a step). The
    // lists do not depend on where they are kept.
    struct alignas(64) Run {
        std::size_t next = std::numeric_limits<std::size_t>::max(), at = 0;
    };
    std::vector<Run> runs(static_cast<std::size_t>(tbb::this_task_arena::max_concurrency()));
    grid_->for_each_point_neighbors(h_, [&](std::size_t i, const std::uint32_t* neighbor,
                                            const Real* neighbor_d2, std::uint32_t neighbors) {
        Real sum = 0, squares = 0;  // dfsph: alpha's sums, with gradient4
        Vec4 gradient4 = Vec4::Zero();
        int count = 0;
        Run& run = runs[std::size_t(tbb::this_task_arena::current_thread_index())];
        if (i != run.next) run.at = i * std::size_t(listed_capacity_);
        w.first[i] = run.at;
        std::uint32_t* list = w.list.data() + run.at;
        float* slope = w.slope.data() + run.at;
        const std::uint32_t mine = w.fluid[i];
        std::int32_t other = -1;
        const std::size_t fluids = params_.fluids.size();
        // (mixed: the other fluids' neighbours, kept for after the own ones)
        constexpr int kCrossed = 256;
        std::uint32_t crossed[kCrossed];
        int crossing = 0;
        // (a lambda a batch: within a loop, the kernel loop below does not vectorise)
        auto batch = [&](const std::uint32_t* hit, const Real* d2, std::uint32_t hits) {
            // The own fluid's neighbours (another fluid's only marks i for the collision
            // test; own-fluid neighbours have i's mass: the sums leave it out). With one
            // fluid, all of them.
            std::uint32_t own_buffer[NeighborGrid::kBatch];
            Real own_d2_buffer[NeighborGrid::kBatch], slopes[NeighborGrid::kBatch];
            const std::uint32_t* own = hit;
            const Real* own_d2 = d2;
            std::uint32_t n = hits;
            if (fluids > 1) {
                n = 0;
                for (std::uint32_t k = 0; k < hits; ++k) {
                    const std::uint32_t j = hit[k];
                    const bool same = w.fluid[j] == mine;
                    if (!same && other < 0) other = std::int32_t(w.fluid[j]);
                    if (!same && mixed_ && crossing < kCrossed) crossed[crossing] = j;
                    crossing += !same;
                    own_buffer[n] = j, own_d2_buffer[n] = d2[k];
                    n += same;
                }
                own = own_buffer, own_d2 = own_d2_buffer;
            }
            // (no branch and no dependence between neighbours: this loop vectorises)
#pragma omp simd reduction(+ : sum, squares)
            for (std::uint32_t k = 0; k < n; ++k) {
                const Real r = std::sqrt(own_d2[k]), s = W.slope(r);
                sum += W.value(r);
                squares += s * s * own_d2[k];
                slopes[k] = s;
            }
            if (dfsph) {
                // The padded positions, one vector a neighbour, into four sums: one alone
                // waits for its previous addition at each neighbour.
                Vec4 g[4] = {Vec4::Zero(), Vec4::Zero(), Vec4::Zero(), Vec4::Zero()};
                for (std::uint32_t k = 0; k < n; ++k)
                    g[k % 4] += slopes[k] * (w.x[i] - w.x[own[k]]);
                gradient4 += (g[0] + g[1]) + (g[2] + g[3]);
            }
            const int kept = std::clamp(listed_capacity_ - count, 0, int(n));
            for (int k = 0; k < kept; ++k)
                list[count + k] = own[k], slope[count + k] = float(slopes[k]);
            count += int(n);
        };
        for (std::uint32_t first = 0; first < neighbors; first += NeighborGrid::kBatch)
            batch(neighbor + first, neighbor_d2 + first,
                  std::min(NeighborGrid::kBatch, neighbors - first));
        if (dfsph) w.gradient[i] = gradient4;
        Vec3 gradient = gradient4.head<3>();
        w.listed[i] = count;
        std::size_t kept = std::size_t(std::min(count, listed_capacity_));
        w.other[i] = other;
        // Mixed: the other fluids' neighbours count in the density as particles of i's own
        // fluid (the number density of Solenthaler & Pajarola 2008: rho_i = m_i sum_j W_ij,
        // the same rest density on both sides of an interface of equal spacings), so the
        // density solve holds the fluids off each other as a wall holds them, instead of
        // leaving each fluid's interface a free surface whose overlap the collision model
        // alone removes after the step: with dfsph's long steps that overlap grew into 100 %
        // compressions.
        CrossSums cross;
        if (mixed_ && crossing > 0) {
            const bool fits = crossing <= kCrossed && count + crossing <= listed_capacity_;
            w.crossed[i] = fits ? crossing : -1;
            if (fits)
                for (int k = 0; k < crossing; ++k) {
                    const Vec4 d = w.x[i] - w.x[crossed[k]];
                    const Real s = W.slope(d.norm());
                    list[count + k] = crossed[k], slope[count + k] = float(s);
                }
            kept += std::size_t(std::max(0, w.crossed[i]));
            cross = sum_crossed(i, CrossSums{}, [&](std::uint32_t j, Real s) {
                const Vec4 d = w.x[i] - w.x[j];
                const Real r2 = d.squaredNorm();
                // (alpha's squares: j moves m_i / m_j times as far for i's correction as a
                // neighbour of i's own fluid would, and Jacobi's diagonal counts it so; without
                // it a yolk ten times as heavy as its white over-corrected through the white's
                // particles and blew up in free fall)
                return CrossSums{W.value(std::sqrt(r2)), w.mass[i] / w.mass[j] * s * s * r2,
                                 s * d.head<3>()};
            });
        } else if (mixed_) {
            w.crossed[i] = 0;
        }
        run.at += kept, run.next = i + 1;
        const Real mi = w.mass[i];
        sum = mi * (sum + cross.density), gradient *= mi, squares *= mi * mi;
        // The walls: the domain box's faces, and the obstacles' continued lattice.
        const WallSums box = box_walls(x[i]);
        sum += mi * box.density;
        Vec3 wall = mi * box.push;
        if (obstacle_lattice_) {
            const ObstacleLattice::Sums b = obstacle_lattice_->sums(x[i], W);
            sum += mi * b.density;
            wall += mi * b.push;
            if (!w.obstacle_share.empty()) w.obstacle_share[i] << mi * b.push, mi * b.density;
            if (!w.wall_rate.empty()) w.wall_rate[i] = mi * b.rate;
        }
        if (!w.obstacle.empty()) {
            // dfsph: the nearest obstacle holds the particle off (hold_off_walls).
            w.obstacle[i] << Vec3::UnitY(), h_;
            w.friction[i] = 0;
            if (!w.obstacle_velocity.empty()) w.obstacle_velocity[i].setZero();
            const ObstacleHit hit = context_.obstacles->closest(x[i]);
            if (hit.index >= 0 && hit.distance < h_ && !on_box_face(x[i], hit)) {
                const Obstacle& o = (*context_.obstacles)[std::size_t(hit.index)];
                w.obstacle[i] << hit.normal, hit.distance;
                w.friction[i] = o.contact.friction;
                if (!w.obstacle_velocity.empty()) w.obstacle_velocity[i] = o.velocity(x[i]);
            }
        }
        w.wall[i] = wall;
        if (dfsph) {
            // The walls' lattice rows join the neighbours' gradient sum; they take no share
            // of the squared gradients, which stand for the neighbours moved the other way
            // by i's correction: the walls do not move.
            const Real denominator = (gradient + mi * cross.gradient - wall).squaredNorm() +
                                     squares + mi * mi * cross.squares;
            w.alpha[i] = denominator > 0 ? sum * sum / denominator : Real(0);
        }
        w.rho[i] = sum;
        w.inv_rho[i] = 1 / sum;
        // (dfsph: the density solve replaces the state equation's pressure)
        w.p[i] = dfsph ? Real(0) : std::max(Real(0), c2 * (sum - rest_[mine]));
        w.p_over_rho2[i] = w.p[i] / (sum * sum);
        if (!elastic_) return;
        w.artificial[i].setZero();
        if (eps > 0 && params_.fluids[mine].shear_modulus > 0) {
            const Mat3 sigma = w.stress[i] - w.p[i] * Mat3::Identity();
            Eigen::SelfAdjointEigenSolver<Mat3> eig;
            eig.computeDirect(sigma);
            const Vec3 tension = eig.eigenvalues().cwiseMax(0);
            if (tension.maxCoeff() > 0)
                w.artificial[i] = eig.eigenvectors() * (-eps / (sum * sum) * tension).asDiagonal() *
                                  eig.eigenvectors().transpose();
        }
    });
}

/// The sum over the own-fluid neighbour slots j of slot i of term(j, d, grad W_ij), d = x_i
/// - x_j (both padded Vec4; i itself included: d = 0 and grad W = 0, so its terms vanish),
/// from the density pass's list and slopes when they fit, else from the grid. The sum is a
/// local the compiler keeps in a register: an accumulator captured by reference went
/// through memory at every neighbour, and that chain bounded the passes.
template <class T, class F>
T SphMao2006::sum_listed(std::size_t i, T zero, F&& term) const {
    const Work& w = w_;
    const Vec4* x = w.x.data();
    const Vec4 xi = x[i];
    const int listed = w.listed[i];
    if (listed <= listed_capacity_) {
        const std::uint32_t* list = w.list.data() + w.first[i];
        const float* slope = w.slope.data() + w.first[i];
        auto at = [&](int k) {
            const Vec4 d = xi - x[list[k]];
            return term(list[k], d, Vec4(Real(slope[k]) * d));
        };
        // Two sums, even and odd neighbours: each addition waits for the one before it in
        // its sum, and one sum alone made that wait the pass's bound.
        T even = zero, odd = zero;
        int k = 0;
        for (; k + 1 < listed; k += 2) even += at(k), odd += at(k + 1);
        if (k < listed) even += at(k);
        return even += odd;
    }
    const CubicKernel W(h_);
    T queried = zero;
    grid_->for_each_neighbor_slot(xi.head<3>() + grid_->origin(), h_,
                                  [&](std::uint32_t j, Real d2) {
                                      if (w.fluid[j] != w.fluid[i]) return;
                                      const Vec4 d = xi - x[j];
                                      queried += term(j, d, Vec4(W.slope(std::sqrt(d2)) * d));
                                  });
    return queried;
}

void SphMao2006::surface_normals() {
    // Akinci et al. 2013, eq. 8: n_i = h sum_j (m_j / rho_j) grad W_ij, large at the surface
    // and about zero inside.
    Work& w = w_;
    parallel_for(
        0, w.v.size(),
        [&](std::size_t i) {
            const Real m = w.mass[i];  // every own-fluid neighbour's mass
            const Vec4 n = sum_listed(i, Vec4(Vec4::Zero()),
                                      [&](std::uint32_t j, const Vec4&, const Vec4& g) -> Vec4 {
                                          return (m / w.rho[j]) * g;
                                      });
            w.normal[i] = h_ * n.head<3>();
        },
        512);
}

namespace {
/// The pressure and Morris viscosity sums of one particle's force.
struct PressureViscosity {
    Vec4 pressure = Vec4::Zero(), viscous = Vec4::Zero();
    PressureViscosity& operator+=(const PressureViscosity& o) {
        pressure += o.pressure, viscous += o.viscous;
        return *this;
    }
};
}  // namespace

void SphMao2006::accelerations() {
    // §2.2: symmetric pressure and stress terms, Morris viscosity, gravity; the artificial
    // stress; Akinci cohesion and curvature; the walls.
    Work& w = w_;
    const CubicKernel W(h_);
    const Real inv_w_dp = 1 / W.value(params_.spacing), eta2 = Real(0.01) * h_ * h_;
    // Akinci et al. 2013, eq. 2: C(r) = 32/(pi h^9) {(h-r)^3 r^3 for r > h/2; 2 (h-r)^3 r^3 -
    // h^6/64 for 0 < r <= h/2}.
    const Real c0 = Real(32 / std::numbers::pi) / std::pow(h_, 9), h6 = std::pow(h_, 6) / 64;
    auto cohesion = [&](Real r) {
        const Real t = (h_ - r) * (h_ - r) * (h_ - r) * r * r * r;
        return c0 * (2 * r > h_ ? t : 2 * t - h6);
    };
    parallel_for(
        0, w.v.size(),
        [&](std::size_t i) {
            const SphFluid& fl = params_.fluids[w.fluid[i]];
            const Real rho0 = rest_[w.fluid[i]];
            const Real pi = w.p_over_rho2[i], visc = 2 * fl.viscosity * w.inv_rho[i];
            const Real m = w.mass[i];  // every own-fluid neighbour's mass
            const Vec4 vi = w.v[i];
            const PressureViscosity pv = sum_listed(
                i, PressureViscosity{},
                [&](std::uint32_t j, const Vec4& d, const Vec4& g) -> PressureViscosity {
                    // Morris 1997 with mu_i = mu_j = mu.
                    return {(pi + w.p_over_rho2[j]) * g,
                            (w.inv_rho[j] * d.dot(g) / (d.squaredNorm() + eta2)) * (vi - w.v[j])};
                });
            Vec3 other = Vec3::Zero();
            if (fl.shear_modulus > 0) {  // else T stays 0
                const Mat3 ti = w.stress[i] / (w.rho[i] * w.rho[i]);
                other += sum_listed(i, Vec3(Vec3::Zero()),
                                    [&](std::uint32_t j, const Vec4& d, const Vec4& g) -> Vec3 {
                                        const Real f = W.value(d.norm()) * inv_w_dp,
                                                   f4 = (f * f) * (f * f);
                                        return m *
                                               (ti + w.stress[j] / (w.rho[j] * w.rho[j]) +
                                                f4 * (w.artificial[i] + w.artificial[j])) *
                                               g.head<3>();
                                    });
            }
            if (fl.surface_tension > 0) {
                // Akinci 2013 eqs. 1, 7, 9 per unit mass; K_ij = 2 rho0 / (rho_i + rho_j).
                other -= fl.surface_tension *
                         sum_listed(i, Vec3(Vec3::Zero()),
                                    [&](std::uint32_t j, const Vec4& d, const Vec4&) -> Vec3 {
                                        const Real r = d.norm();
                                        if (!(r > 0)) return Vec3::Zero();
                                        const Real k = 2 * rho0 / (w.rho[i] + w.rho[j]);
                                        return k * (m * cohesion(r) / r * d.head<3>() +
                                                    (w.normal[i] - w.normal[j]));
                                    });
            }
            w.a[i] = context_.gravity + m * visc * pv.viscous.head<3>() + other;
            // The walls push back with the particle's own pressure, counted once: the force of
            // the walls' share of its density, -p_i / rho_i^2 grad rho_wall (Akinci et al.
            // 2012, eq. 10). Counted twice, as a mirror particle's p_i + p_w, the walls pushed
            // harder than their share of the density rose: they did work on the particles
            // they held, and a pool at rest in a box stirred itself up (30 kg: 0.35 J of
            // kinetic energy to 19 J in a second under eos; dfsph blew apart in two).
            w.push[i] = pi * w.wall[i] - m * pv.pressure.head<3>();
        },
        256);
}

void SphMao2006::advance_stress(Real dt) {
    // §2.3 from the velocity gradient of the new velocities: with the old ones, velocity and
    // stress would both step explicitly, an elastic oscillator under forward Euler, which
    // grows at every Ms (at 10^5 Pa a resting blob blew up within 0.1 s).
    Work& w = w_;
    const std::size_t n = w.v.size();
    parallel_for(
        0, n,
        [&](std::size_t i) {
            const SphFluid& fl = params_.fluids[w.fluid[i]];
            if (!(fl.shear_modulus > 0)) return;
            const Real m = w.mass[i];  // every own-fluid neighbour's mass
            const Vec4 vi = w.v[i];
            // L_ab = d v_a / d x_b
            const Mat3 L = sum_listed(
                i, Mat3(Mat3::Zero()), [&](std::uint32_t j, const Vec4&, const Vec4& g) -> Mat3 {
                    return (m * w.inv_rho[j]) * (w.v[j] - vi).head<3>() * g.head<3>().transpose();
                });
            const Mat3 D = (L + L.transpose()) / 2, Wr = (L - L.transpose()) / 2;
            const Mat3 Dd = D - D.trace() / 3 * Mat3::Identity();
            const Mat3& T = w.stress[i];
            w.rate[i] = 2 * fl.shear_modulus * Dd - T / fl.relaxation_time + Wr * T - T * Wr;
        },
        256);
    for (std::size_t i = 0; i < n; ++i)
        if (params_.fluids[w.fluid[i]].shear_modulus > 0) w.stress[i] += dt * w.rate[i];
}

Vec4 SphMao2006::sum_slopes(std::size_t i, const std::vector<Vec4>& terms) const {
    const Work& w = w_;
    const int listed = w.listed[i];
    if (listed <= listed_capacity_) {
        const std::uint32_t* list = w.list.data() + w.first[i];
        const float* slope = w.slope.data() + w.first[i];
        // (two sums, as in sum_listed)
        Vec4 even = Vec4::Zero(), odd = Vec4::Zero();
        int k = 0;
        for (; k + 1 < listed; k += 2)
            even += Real(slope[k]) * terms[list[k]], odd += Real(slope[k + 1]) * terms[list[k + 1]];
        if (k < listed) even += Real(slope[k]) * terms[list[k]];
        return even + odd;
    }
    const CubicKernel W(h_);
    Vec4 queried = Vec4::Zero();
    grid_->for_each_neighbor_slot(w.x[i].head<3>() + grid_->origin(), h_,
                                  [&](std::uint32_t j, Real d2) {
                                      if (w.fluid[j] == w.fluid[i])
                                          queried += W.slope(std::sqrt(d2)) * terms[j];
                                  });
    return queried;
}

template <class T, class F>
T SphMao2006::sum_crossed(std::size_t i, T zero, F&& term) const {
    const Work& w = w_;
    T sum = zero;
    if (w.crossed[i] >= 0) {
        const std::size_t at = w.first[i] + std::size_t(w.listed[i]);
        for (std::size_t k = at; k < at + std::size_t(w.crossed[i]); ++k)
            sum += term(w.list[k], Real(w.slope[k]));
        return sum;
    }
    const CubicKernel W(h_);
    grid_->for_each_neighbor_slot(w.x[i].head<3>() + grid_->origin(), h_,
                                  [&](std::uint32_t j, Real d2) {
                                      if (w.fluid[j] != w.fluid[i])
                                          sum += term(j, W.slope(std::sqrt(d2)));
                                  });
    return sum;
}

// The solve's two sums over the neighbours are expanded so that each neighbour adds one
// vector of its own terms: with G_i = sum_j s_ij (x_i - x_j) from the density pass (the
// positions and slopes do not change within the step),
//   sum_j s_ij (v_i - v_j).(x_i - x_j) = v_i.G_i - x_i.sum_j s_ij v_j + sum_j s_ij v_j.x_j,
//   sum_j s_ij (k_i + k_j) (x_i - x_j) = k_i G_i + x_i sum_j s_ij k_j - sum_j s_ij k_j x_j:
// one multiply-add a neighbour and no load of its position (the passes are bound by the
// bytes they stream). The positions are relative to the grid's origin, so the products
// cancel no more digits than the fluid's extent over h (about 80 on the dam break: 1e-14
// in double, 5e-6 in float).
inline void SphMao2006::set_rate_terms(std::size_t i) {
    Work& w = w_;
    w.rate_terms[i] << w.v[i].head<3>(), w.v[i].head<3>().dot(w.x[i].head<3>());
}

inline void SphMao2006::set_push_terms(std::size_t i, Real scaled) {
    Work& w = w_;
    w.push_terms[i] << scaled * w.x[i].head<3>(), scaled;
}

inline Real SphMao2006::density_rate(std::size_t i) const {
    // D rho_i / Dt = sum_j m_j (v_i - v_j).grad W_ij; a wall, as a mirror particle at rest,
    // adds -m G(d) (v_i.n).
    const Work& w = w_;
    const Vec3 vi = w.v[i].head<3>();
    const Vec4 sum = sum_slopes(i, w.rate_terms);
    Real own = vi.dot(w.gradient[i].head<3>()) - w.x[i].head<3>().dot(sum.head<3>()) + sum.w();
    // Mixed: the other fluids' neighbours, with i's mass (see densities).
    if (mixed_ && w.other[i] >= 0)
        own += sum_crossed(i, Real(0), [&](std::uint32_t j, Real s) {
            return s * (w.v[i] - w.v[j]).dot(w.x[i] - w.x[j]);
        });
    const Real moving = w.wall_rate.empty() ? Real(0) : w.wall_rate[i];
    return w.mass[i] * own - vi.dot(w.wall[i]) + moving;
}

void SphMao2006::apply_stiffness(Real dt, std::vector<Real>* stiffness) {
    // v_i -= dt sum_j m_j (kappa_i / rho_i^2 + kappa_j / rho_j^2) grad W_ij, with the
    // wall's push kappa_i / rho_i^2 m G(d) n, its pressure counted once as in the force pass
    // (w.scaled = kappa / rho^2, and the push terms from it).
    Work& w = w_;
    parallel_for(
        0, w.v.size(),
        [&](std::size_t i) {
            const Real ki = w.scaled[i];
            const Vec4 sum = sum_slopes(i, w.push_terms);
            const Vec3 dv =
                ki * w.gradient[i].head<3>() + sum.w() * w.x[i].head<3>() - sum.head<3>();
            // Mixed: a pair of two fluids exchanges the impulse dt (m_i^2 k_i + m_j^2 k_j)
            // grad W_ij (number-density pressures; the own-fluid pairs above are its case
            // m_j = m_i), equal and opposite. A light particle next to a heavy one moves the
            // more for it, which alpha counts (see densities).
            Vec4 crossed = Vec4::Zero();
            if (mixed_ && w.other[i] >= 0) {
                const Real mi = w.mass[i];
                crossed = sum_crossed(i, Vec4(Vec4::Zero()), [&](std::uint32_t j, Real s) -> Vec4 {
                    const Real mj = w.mass[j];
                    return ((mi * ki + mj * mj / mi * w.scaled[j]) * s) * (w.x[i] - w.x[j]);
                });
            }
            w.v[i].head<3>() += dt * (ki * w.wall[i] - w.mass[i] * dv - crossed.head<3>());
            hold_off_walls(i, dt);
            set_rate_terms(i);
            if (stiffness) (*stiffness)[i] += w.kappa[i] * dt * dt;
        },
        512);
}

void SphMao2006::hold_off_walls(std::size_t i, Real dt) {
    // The walls as a constraint on the velocity, not only a correction of the position
    // after the step (boundaries()): the solve's predicted densities assume that a
    // particle pushed towards a wall moves there. A particle whose own density is below
    // rest (next to a free surface: no pressure of its own holds it off) was pushed into
    // the floor by a compressed neighbour, the step's clamp put it back, and the neighbour
    // stayed 5-7 % compressed in the dam break's toe while the solve predicted 0.1 %.
    Work& w = w_;
    Vec4& v = w.v[i];
    const Vec3 x = w.x[i].head<3>() + grid_->origin();
    const Aabb& box = context_.domain;
    const Real r = params_.spacing / 2, inv_dt = 1 / dt;
    // (A particle already closer, which a collision's projection can leave, is only kept
    // from moving closer: the step's clamp moves it out; a push out within the step would
    // grow as 1 / dt, and with it the speed that bounds the next step.)
    for (int a = 0; a < 3; ++a)
        v[a] = std::clamp(v[a], std::min(Real(0), (box.min[a] + r - x[a]) * inv_dt),
                          std::max(Real(0), (box.max[a] - r - x[a]) * inv_dt));
    if (w.obstacle.empty()) return;
    // (relative to the obstacle's surface, which may move)
    const Vec3 n = w.obstacle[i].head<3>();
    const Vec3 surface = w.obstacle_velocity.empty() ? Vec3(Vec3::Zero()) : w.obstacle_velocity[i];
    const Real slowest = std::min(Real(0), (r - w.obstacle[i].w()) * inv_dt);
    const Real vn = (v.head<3>() - surface).dot(n);
    if (!(vn < slowest)) return;
    // Coulomb friction with the normal velocity change held back: the tangential speed
    // loses friction x that change (an egg white without it slid on the floor until it tore
    // into a ring).
    const Real held = slowest - vn;
    v.head<3>() += held * n;
    const Vec3 relative = v.head<3>() - surface;
    const Vec3 tangential = relative - relative.dot(n) * n;
    const Real speed = tangential.norm();
    if (speed > 0) v.head<3>() -= std::min(Real(1), w.friction[i] * held / speed) * tangential;
}

void SphMao2006::warm_start(std::vector<Real>& stiffness, Real dt, Real rescale,
                            std::vector<Real>& scaled) {
    // Half the stiffness applied in the last step, where the particle is compressed now: a
    // particle leaving the bulk would otherwise be thrown out by a push nothing answers, and
    // the full stiffness blows a dam break up in the tank's corners, where the wall model
    // overstates the density. The stiffness kappa dt^2 gives a velocity change of
    // stiffness / dt: `rescale` carries it to this step's length (see advance).
    Work& w = w_;
    const Real inv_dt2 = rescale / (dt * dt);
    parallel_for(
        0, w.v.size(),
        [&](std::size_t i) {
            const bool compressed = w.rho[i] > rest_[w.fluid[i]];
            stiffness[i] = compressed ? Real(0.5) * stiffness[i] : Real(0);
            scaled[i] = stiffness[i] * inv_dt2 / (w.rho[i] * w.rho[i]);
            set_push_terms(i, scaled[i]);
        },
        4096);
}

int SphMao2006::solve_pressure(Real dt, bool divergence) {
    // Bender & Koschier 2017, Algorithms 2 (divergence) and 3 (density), per fluid (each its
    // own density): kappa_i = e_i alpha_i / dt^2, with e_i the compression predicted after dt
    // (density: rho_i + dt D rho_i/Dt - rho_0; divergence: dt D rho_i/Dt) and alpha_i =
    // rho_i^2 / (|sum m_j grad W_ij|^2 + sum |m_j grad W_ij|^2); then v_i -= dt sum m_j
    // (kappa_i / rho_i^2 + kappa_j / rho_j^2) grad W_ij, until the mean e_i / rho_0 is below
    // the tolerance. Only compression is corrected (kappa >= 0), as the state equation
    // clamps tension at a free surface; the divergence solve leaves out particles with a
    // deficient neighbourhood (under 60 % of a lattice's), whose rate is not a compression.
    // Each starts warm (warm_start): the divergence solve here, the density solve through
    // the force pass.
    Work& w = w_;
    const std::size_t n = w.v.size();
    std::vector<Real>& stiffness = divergence ? w.stiffness_v : w.stiffness;
    const Real inv_dt2 = 1 / (dt * dt);
    const Real tolerance = divergence ? params_.divergence_tolerance : params_.density_tolerance;
    // Own-fluid neighbours, and mixed the other fluids' too (-1 when they did not fit: more
    // than the lists' room).
    auto neighbors = [&](std::size_t i) {
        if (!mixed_) return w.listed[i];
        return w.crossed[i] < 0 ? listed_capacity_ + 1 : w.listed[i] + w.crossed[i];
    };
    // e_i [kg/m^3] from the current velocities.
    auto compression = [&](std::size_t i) {
        const Real rate = density_rate(i);
        if (divergence)
            return neighbors(i) >= bulk_neighbors_ ? dt * std::max(Real(0), rate) : Real(0);
        const Real rest = rest_[w.fluid[i]];
        Real found = w.rho[i] - rest;
        if (mixed_ && w.other[i] >= 0) found = std::min(found, kInterfaceRelief * rest);
        return std::max(Real(0), found + dt * rate + w.offset[i]);
    };
    if (divergence) {
        warm_start(stiffness, dt, dt_ratio_, w.scaled);
        apply_stiffness(dt);
    }
    int iteration = 0, checks = 0;
    Real moved = std::numeric_limits<Real>::infinity();  // by the last check, relative to rho_0
    bool checked = false;                                // and no correction since
    if (!divergence) std::fill(w.offset.begin(), w.offset.end(), Real(0));
    while (true) {
        // The summed compression relative to rho_0, over blocks of particles fixed by n
        // alone and then over the blocks' sums: the same on any number of threads.
        struct Error {
            double sum = 0, worst = 0;
        };
        const Error error = tbb::parallel_deterministic_reduce(
            tbb::blocked_range<std::size_t>(0, n, 1024), Error{},
            [&](const tbb::blocked_range<std::size_t>& r, Error e) {
                for (std::size_t i = r.begin(); i != r.end(); ++i) {
                    const Real c = compression(i);
                    w.kappa[i] = c * w.alpha[i] * inv_dt2;
                    w.scaled[i] = w.kappa[i] * (w.inv_rho[i] * w.inv_rho[i]);
                    set_push_terms(i, w.scaled[i]);
                    const double relative = double(c / rest_[w.fluid[i]]);
                    e.sum += relative;
                    // (a particle another fluid touches is left to the collision model:
                    // its projections compress, and removing that at once within one step
                    // flung particles at 1 / dt)
                    if (w.other[i] < 0) e.worst = std::max(e.worst, relative);
                }
                return e;
            },
            [](Error a, const Error& b) {
                a.sum += b.sum, a.worst = std::max(a.worst, b.worst);
                return a;
            });
        // At least one correction, and the worst particle bounded as well as the mean:
        // the mean hides a few strongly compressed particles (an impact, the dam break's
        // toe: 5-7 % at a mean of 0.1 %) when most are at rest.
        const bool converged = error.sum / double(n) < double(tolerance) &&
                               error.worst < double(params_.peak_density_tolerance);
        // The density solve's linear prediction, converged, is checked against the densities
        // at the predicted positions; where they differ the solve goes on from the measured
        // difference, until a check moves no particle's prediction by more than half the
        // peak tolerance.
        const bool settled = divergence || moved <= Real(0.5) * params_.peak_density_tolerance;
        if (iteration > 0 && converged && !settled && !checked && checks < kPredictionChecks) {
            moved = check_prediction(dt);
            ++checks, checked = true;
            continue;
        }
        if ((iteration > 0 && converged) || iteration >= params_.max_iterations) {
            if (!divergence) solved_ = converged && (settled || checked);
            break;
        }
        ++iteration, checked = false;
        apply_stiffness(dt, &stiffness);
    }
    return iteration;
}

Real SphMao2006::check_prediction(Real dt) {
    // The linear prediction rho_i + dt D rho_i / Dt misses the kernel's curvature: at the
    // step a flow CFL allows, two particles closing at the fastest speed move 0.8 spacing
    // towards each other (db64k: 0.4 % predicted, 9 % found at the next step). The densities
    // at x + dt v from the step's neighbour lists (near the peak from the grid, with the
    // particles arriving from beyond h) and the domain box's continued lattice at its exact
    // distance; an obstacle is kept linear (its nearest face can switch within the step,
    // and that jump destabilised a column resting in a tank).
    Work& w = w_;
    const CubicKernel W(h_);
    const std::size_t n = w.v.size();
    parallel_for(
        0, n, [&](std::size_t i) { w.predicted[i] = w.x[i] + dt * w.v[i]; }, 4096);
    // (how far a particle within h of a predicted position may have been at the step's start)
    Real fastest = 0;
    for (std::size_t i = 0; i < n; ++i) fastest = std::max(fastest, w.v[i].squaredNorm());
    const Real reach = dt * std::sqrt(fastest);
    return tbb::parallel_deterministic_reduce(
        tbb::blocked_range<std::size_t>(0, n, 1024), Real(0),
        [&](const tbb::blocked_range<std::size_t>& r, Real moved) {
            const CubicKernel kernel = W;  // (a local: the kernel loop below vectorises)
            for (std::size_t i = r.begin(); i != r.end(); ++i) {
                if (mixed_ && w.other[i] >= 0) continue;  // left to the collision model
                const Vec4 pi = w.predicted[i];
                Real sum = 0;
                if (w.listed[i] <= listed_capacity_) {
                    const std::uint32_t* list = w.list.data() + w.first[i];
                    const int listed = w.listed[i];
                    Real d2[NeighborGrid::kBatch];
                    for (int first = 0; first < listed; first += int(NeighborGrid::kBatch)) {
                        const int count = std::min(int(NeighborGrid::kBatch), listed - first);
                        for (int k = 0; k < count; ++k)
                            d2[k] = (pi - w.predicted[list[first + k]]).squaredNorm();
#pragma omp simd reduction(+ : sum)
                        for (int k = 0; k < count; ++k) sum += kernel.value(std::sqrt(d2[k]));
                    }
                } else {
                    sum = sum_listed(i, Real(0), [&](std::uint32_t j, const Vec4&, const Vec4&) {
                        return kernel.value((pi - w.predicted[j]).norm());
                    });
                }
                // The box at the predicted position; an obstacle linear, as in the solve.
                const Real mi = w.mass[i];
                const Vec3 vi = w.v[i].head<3>(), x = pi.head<3>() + grid_->origin();
                Real exact = mi * (sum + box_walls(x).density);
                if (!w.obstacle_share.empty()) {
                    // (m sum grad W and m sum W over the obstacles' sites; m sum v.grad W)
                    const Vec4& b = w.obstacle_share[i];
                    const Real moving = w.wall_rate.empty() ? Real(0) : w.wall_rate[i];
                    exact += b.w() - dt * (vi.dot(b.head<3>()) - moving);
                }
                const Real rest = rest_[w.fluid[i]];
                if (exact > (1 + Real(0.5) * params_.peak_density_tolerance) * rest) {
                    // Near the peak, the particles arriving from beyond h within the step too
                    // (at the box's edges they added up to 0.7 % where 0.4 % was allowed).
                    Real all = 0;
                    grid_->for_each_neighbor_slot(x, h_ + reach, [&](std::uint32_t j, Real) {
                        if (w.fluid[j] == w.fluid[i])
                            all += kernel.value((pi - w.predicted[j]).norm());
                    });
                    exact += mi * (all - sum);
                }
                const Real linear = w.rho[i] + dt * density_rate(i);
                const Real offset = exact - linear;
                moved = std::max(moved, std::abs(offset - w.offset[i]) / rest);
                w.offset[i] = offset;
            }
            return moved;
        },
        [](Real a, Real b) { return std::max(a, b); });
}

void SphMao2006::step(State& s, Real dt) { advance(s, dt, 0); }

void SphMao2006::advance(State& s, Real dt, int halvings) {
    const std::size_t n = s.x.size();
    // The warm starts' stiffness, kappa dt^2 of the last step, to this step's length: the
    // divergence solve's velocity change does not depend on dt (stiffness ~ dt), the density
    // solve's holding a column against gravity grows as g dt (stiffness ~ dt^2). Taken as
    // it was, a step cut short at a frame's end (9.6 ms, then 2.2) pushed 10 times too hard:
    // a wading pool's kinetic energy rose tenfold at frame ends.
    dt_ratio_ = s.last_dt > 0 ? dt / s.last_dt : Real(1);
    {
        auto t = timers_.time("neighbors");
        build_neighbors(s);
        if (obstacle_lattice_) obstacle_lattice_->pose(*context_.obstacles);
        gather(s);
    }
    {
        auto t = timers_.time("forces");
        densities();
    }
    measure_compression();
    const bool dfsph = params_.pressure == PressureSolver::dfsph;
    // dfsph: the density solve's warm start acts as a pressure in the force pass (the same
    // push as a correction, without its own pass over the neighbours).
    if (dfsph) warm_start(w_.stiffness, dt, dt_ratio_ * dt_ratio_, w_.p_over_rho2);
    if (dfsph && params_.divergence_solve) {
        // DFSPH: the velocities made divergence-free at the current positions first, so the
        // density solve after the forces has only the new compression to remove.
        auto t = timers_.time("pressure");
        last_divergence_iterations_ = solve_pressure(dt, true);
        divergence_iterations_ += last_divergence_iterations_;
    }
    {
        auto t = timers_.time("forces");
        if (cohesive_) surface_normals();
        accelerations();
    }
    // Symplectic Euler: velocity, then stress and position from the new velocity; back into
    // the particles' order.
    Work& w = w_;
    parallel_for(
        0, n,
        [&](std::size_t k) {
            w.v[k].head<3>() += dt * (w.a[k] + w.push[k]);
            if (dfsph) hold_off_walls(k, dt), set_rate_terms(k);
        },
        4096);
    if (dfsph) {
        auto t = timers_.time("pressure");
        last_iterations_ = solve_pressure(dt, false);
        iterations_ += last_iterations_;
        // A solve that did not converge within the checks (a particle thrown into a corner
        // of the box at 12 m/s in db64k, whose prediction swung from check to check): the
        // step again as two halves, which move it a quarter as far from its linear path.
        if (!solved_ && halvings < kHalvings) {
            ++halved_;
            advance(s, dt / 2, halvings + 1);
            advance(s, dt / 2, halvings + 1);
            return;
        }
    }
    if (elastic_) {
        auto t = timers_.time("forces");
        advance_stress(dt);
    }
    const auto& x = grid_->points_sorted();
    parallel_for(
        0, n,
        [&](std::size_t k) {
            const std::uint32_t i = w.particle[k];
            // (dfsph: the whole acceleration, into w.push, which the force bound reads no more)
            if (dfsph) w.push[k] = (w.v[k].head<3>() - s.v[i]) / dt;
            s.v[i] = w.v[k].head<3>();
            if (elastic_) s.stress[i] = w.stress[k];
            if (dfsph) s.stiffness[i] = w.stiffness[k], s.stiffness_v[i] = w.stiffness_v[k];
            s.x[i] = x[k] + dt * w.v[k].head<3>();
        },
        4096);
    // The force bound counts the explicit forces: all of them with the state equation, all
    // but the solve's pressure (its warm start included) with dfsph.
    Real amax = 0;
    for (std::size_t k = 0; k < n; ++k)
        amax = std::max(amax, (dfsph ? w.a[k] : Vec3(w.a[k] + w.push[k])).squaredNorm());
    s.max_acceleration = std::sqrt(amax);
    if (dfsph) s.bulk_acceleration = total_acceleration_quantile();
    boundaries(s);
    check(s);  // before the collision's neighbour search sees a runaway particle
    if (params_.collision && params_.fluids.size() > 1) {
        auto t = timers_.time("collision");
        handle_collisions(s);
    }
    s.time += dt;
    s.last_dt = dt;
    ++s.steps;
}

Real SphMao2006::total_acceleration_quantile() {
    // The bulk's, not the largest: a splash particle stopped at a wall or thrown from a
    // corner changes its velocity by its whole speed in one step, and bounding every step
    // by it took db64k 978 steps instead of 644 (the density solve's prediction check and
    // the halving of unconverged steps keep those particles within the tolerance).
    Work& w = w_;
    const std::size_t n = w.push.size();
    w.scratch.resize(n);
    for (std::size_t k = 0; k < n; ++k) w.scratch[k] = w.push[k].squaredNorm();
    const std::size_t at = std::min(n - 1, std::size_t(kAccelerationQuantile * double(n)));
    std::nth_element(w.scratch.begin(), w.scratch.begin() + std::ptrdiff_t(at), w.scratch.end());
    return std::sqrt(w.scratch[at]);
}

void SphMao2006::measure_compression() {
    // Compression at the step's start (rho above rho_0; a free surface's deficit is not an
    // error), the figure DFSPH's tolerance bounds, kept for the statistics.
    double sum = 0, worst = 0;
    for (std::size_t k = 0; k < w_.rho.size(); ++k) {
        const double e = std::max(0.0, double(w_.rho[k] / rest_[w_.fluid[k]]) - 1);
        sum += e;
        worst = std::max(worst, e);
    }
    mean_compression_ = sum / double(w_.rho.size());
    max_compression_ = worst;
}

void SphMao2006::check(const State& s) const {
    for (std::size_t i = 0; i < s.x.size(); ++i)
        if (!s.x[i].allFinite() || !(s.v[i].norm() <= context_.max_speed))
            throw NumericalError(
                std::string(kName) + ": particle " + std::to_string(i) + " of " +
                params_.fluids[fluid_[i]].name + " is " +
                (s.v[i].allFinite() ? "faster than limits.max_speed" : "non-finite") +
                " at t = " + std::to_string(double(s.time)) + " s; lower cfl or raise sound_speed");
}

void SphMao2006::boundaries(State& s) const {
    // Obstacles and the domain walls: a particle closer than half a spacing goes back to
    // that distance; its velocity into the wall is removed (no bounce), the tangential one
    // loses the obstacle's friction share.
    const Real r = params_.spacing / 2;
    const ObstacleSet* obstacles = context_.obstacles;
    const Aabb& d = context_.domain;
    parallel_for(
        0, s.x.size(),
        [&](std::size_t i) {
            // (velocities relative to the surface, which may move)
            auto push = [&](Real depth, const Vec3& normal, Real friction, const Vec3& surface) {
                s.x[i] += depth * normal;
                const Vec3 relative = s.v[i] - surface;
                const Real vn = relative.dot(normal);
                if (vn >= 0) return;
                Vec3 vt = relative - vn * normal;
                const Real t = vt.norm();
                vt *= t > 0 ? std::max(Real(0), t + friction * vn) / t : Real(0);
                s.v[i] = surface + vt;
            };
            if (obstacles && !obstacles->empty()) {
                const ObstacleHit hit = obstacles->closest(s.x[i]);
                if (hit.index >= 0 && hit.distance < r) {
                    const Obstacle& o = (*obstacles)[std::size_t(hit.index)];
                    push(r - hit.distance, hit.normal, o.contact.friction, o.velocity(s.x[i]));
                }
            }
            const Vec3 still = Vec3::Zero();
            for (int a = 0; a < 3; ++a) {
                if (s.x[i][a] < d.min[a] + r)
                    push(d.min[a] + r - s.x[i][a], Vec3::Unit(a), 0, still);
                if (s.x[i][a] > d.max[a] - r)
                    push(s.x[i][a] - (d.max[a] - r), -Vec3::Unit(a), 0, still);
            }
        },
        1024);
}

bool SphMao2006::immersed(const State& s, const Vec3& x, std::uint32_t other, Immersion& out,
                          Real lag) const {
    // §2.4: x is inside `other` when it lies strictly inside the convex hull of its
    // neighbours of that fluid (at least 4, not flat). A crowded neighbourhood keeps its 64
    // nearest (ties by index), not the first ones in grid order, which would all lie on one
    // side.
    struct Found {  // (trivial: the buffer is not zeroed at each call)
        Real d2;
        std::uint32_t j;
    };
    constexpr std::size_t kFound = 512;
    Found found[kFound];
    std::size_t n = 0;
    grid_->for_each_neighbor(x, h_ + lag, [&](std::uint32_t j, Real) {
        const Real d2 = (s.x[j] - x).squaredNorm();  // current positions, not the grid's
        if (fluid_[j] == other && d2 < h_ * h_ && n < kFound) found[n++] = {d2, j};
    });
    const std::size_t keep = std::min<std::size_t>(n, SmallHull::kMaxPoints);
    if (n > keep)
        std::nth_element(found, found + keep, found + n, [](const Found& a, const Found& b) {
            return a.d2 < b.d2 || (a.d2 == b.d2 && a.j < b.j);
        });
    out.count = int(keep);
    for (std::size_t k = 0; k < keep; ++k) out.neighbors[k] = found[k].j;
    if (out.count < 4) return false;
    Vec3 points[SmallHull::kMaxPoints], centroid = Vec3::Zero();
    for (int k = 0; k < out.count; ++k) {
        points[k] = s.x[out.neighbors[std::size_t(k)]];
        centroid += points[k];
    }
    // Every point strictly beyond the plane through x normal to their centroid's direction:
    // x is outside their hull, with no hull to build. This is the common case, a particle at
    // the interface with the other fluid all on one side.
    const Vec3 towards = centroid / Real(out.count) - x;
    bool separated = true;
    for (int k = 0; k < out.count && separated; ++k) separated = (points[k] - x).dot(towards) > 0;
    if (separated) return false;
    return build_hull(points, out.count, out.hull) && out.hull.contains(x, Real(1e-9) * h_);
}

bool SphMao2006::build_hull(const Vec3* points, int count, SmallHull& hull) const {
    if (params_.hull == HullMethod::cgal) return cgal_hull(points, count, hull);
    return hull.build(points, count);
}

bool SphMao2006::collide(State& s, std::size_t i, std::uint32_t other) const {
    // §2.4 detection, §2.5 response with Shepard weights (so the redistribution returns
    // exactly the virtual particle's momentum change).
    Immersion im;
    if (!immersed(s, s.x[i], other, im)) return false;
    const int count = im.count;
    const auto& nb = im.neighbors;
    const CubicKernel W(h_);
    Real w[SmallHull::kMaxPoints], total = 0;
    for (int k = 0; k < count; ++k) {
        // The other fluid's density at its particle is not kept; its rest density stands in.
        w[k] = mass_[nb[k]] / rest_[other] * W.value((s.x[i] - s.x[nb[k]]).norm());
        total += w[k];
    }
    if (!(total > 0)) return false;
    Real mj = 0;
    Vec3 momentum = Vec3::Zero();
    for (int k = 0; k < count; ++k) {
        w[k] /= total;
        mj += w[k] * mass_[nb[k]];
        momentum += w[k] * mass_[nb[k]] * s.v[nb[k]];
    }
    const Vec3 vj = momentum / mj;
    const Real mi = mass_[i];
    const Vec3 vi = s.v[i];
    // Elastic collision: dM_j = 2 m_i m_j (v_i - v_j) / (m_i + m_j) = -dM_i.
    const Vec3 dM = 2 * mi * mj / (mi + mj) * (vi - vj);
    s.v[i] = vi - dM / mi;
    for (int k = 0; k < count; ++k) s.v[nb[k]] += w[k] * dM / mass_[nb[k]];
    return true;
}

Vec3 SphMao2006::projection(const State& s, std::size_t i, std::uint32_t other, Real lag) const {
    Immersion im;
    if (!immersed(s, s.x[i], other, im, lag)) return Vec3::Zero();
    const SmallHull& hull = im.hull;
    // Interface normal from B towards A: the colour-field gradients, grad c_A - grad c_B.
    const CubicKernel W(h_);
    const std::uint32_t mine = fluid_[i];
    Vec3 n = Vec3::Zero();
    grid_->for_each_neighbor(s.x[i], h_ + lag, [&](std::uint32_t j, Real) {
        if (j == i) return;
        const Vec3 d = s.x[i] - s.x[j];  // current positions, not the grid's (0 beyond h)
        const Vec3 g = W.gradient(d, d.norm()) * (mass_[j] / rest_[fluid_[j]]);
        // grad_i W_ij points from i towards j (the kernel falls with distance): grad c_A
        // points towards A's particles, -grad c_B away from B's.
        if (fluid_[j] == mine) n += g;
        if (fluid_[j] == other) n -= g;
    });
    if (n.norm() < Real(1e-6) / h_) {
        Vec3 c = Vec3::Zero();
        for (int k = 0; k < im.count; ++k) c += s.x[im.neighbors[std::size_t(k)]];
        n = s.x[i] - c / Real(im.count);
        if (n.norm() < Real(1e-6) * h_) n = hull.nearest_face_normal(s.x[i]);
    }
    n.normalize();
    const Real t = hull.exit_distance(s.x[i], n);
    if (!std::isfinite(t)) return Vec3::Zero();
    const Real move = t + Real(1e-3) * h_;
    return (mixed_ ? std::min(move, kProjectionStep * params_.spacing) : move) * n;
}

void SphMao2006::handle_collisions(State& s) {
    // §2.7: detect every particle of each fluid against every other fluid and respond in
    // index order; then move the immersed particles out, one fluid after the other, the
    // order alternating with the step parity (re-detecting the second after the first
    // moved). The queries use the step's grid, of the positions at its start: they reach
    // past h by the largest move since (`lag`) and measure at the current positions.
    const std::size_t n = s.x.size();
    Real lag = 0;
    for (std::size_t k = 0; k < n; ++k)
        lag = std::max(lag, (s.x[w_.particle[k]] - grid_->points_sorted()[k]).squaredNorm());
    lag = std::sqrt(lag);
    const std::uint32_t fluids = std::uint32_t(params_.fluids.size());
    // Candidates: particles that had a neighbour of another fluid in the density pass (and
    // which one, the first found): a step moves a particle a fraction of h, too little to
    // be inside the hull of a fluid that had no particle within h.
    std::vector<std::int32_t> other(n, -1);
    for (std::size_t k = 0; k < n; ++k) other[w_.particle[k]] = w_.other[k];
    // Detection does not depend on velocities, so it runs in parallel; the responses, which
    // change the neighbours' velocities, run in index order.
    std::vector<std::uint8_t> inside(n, 0);
    parallel_for(
        0, n,
        [&](std::size_t i) {
            if (other[i] < 0) return;
            Immersion im;  // (about 7 kB, set up only where needed)
            inside[i] = immersed(s, s.x[i], std::uint32_t(other[i]), im, lag);
        },
        64);
    for (std::size_t i = 0; i < n; ++i)
        if (inside[i]) collide(s, i, std::uint32_t(other[i]));
    // A fluid's projections move only its own particles out of the other's hulls, so they
    // are computed together from the same positions and then applied (deterministic on
    // any thread schedule). A particle can need one only if it was inside at detection or
    // a particle an earlier fluid's projections moved came within h of it (its hull
    // changed); the rest are skipped.
    const bool odd = params_.alternate_order && s.steps % 2 == 1;
    std::vector<Vec3> move(n, Vec3::Zero());
    std::vector<std::uint8_t> candidate = inside;
    for (std::uint32_t k = 0; k < fluids; ++k) {
        const std::uint32_t f = odd ? fluids - 1 - k : k;
        parallel_for(
            0, n,
            [&](std::size_t i) {
                move[i] = fluid_[i] == f && candidate[i]
                              ? projection(s, i, std::uint32_t(other[i]), lag)
                              : Vec3::Zero();
            },
            64);
        std::vector<std::size_t> moved;
        Real step_lag = 0;
        for (std::size_t i = 0; i < n; ++i)
            if (move[i] != Vec3::Zero()) {
                moved.push_back(i);
                step_lag = std::max(step_lag, move[i].norm());
            }
        for (std::size_t i : moved)  // from where it was: within h of its old or new place
            grid_->for_each_neighbor(s.x[i], h_ + lag + step_lag,
                                     [&](std::uint32_t j, Real) { candidate[j] = other[j] >= 0; });
        for (std::size_t i : moved) s.x[i] += move[i];
        lag += step_lag;
    }
}

std::size_t SphMao2006::count_inside(const State& s) const {
    build_neighbors(s);
    std::vector<std::uint8_t> inside(s.x.size(), 0);
    parallel_for(
        0, s.x.size(),
        [&](std::size_t i) {
            for (std::uint32_t f = 0; f < params_.fluids.size(); ++f) {
                Immersion im;
                if (f != fluid_[i] && immersed(s, s.x[i], f, im)) inside[i] = 1;
            }
        },
        256);
    std::size_t total = 0;
    for (auto b : inside) total += b;
    return total;
}

ParticleSet SphMao2006::frame(const State& s) const {
    ParticleSet out;
    out.position = s.x;
    out.add_vector("v") = s.v;
    auto& phase = out.add_scalar("phase");
    for (std::size_t i = 0; i < s.x.size(); ++i) phase[i] = Real(fluid_[i]);
    out.add_scalar("radius").assign(s.x.size(), params_.spacing / 2);
    return out;
}

Json SphMao2006::stats(const State& s) const {
    const auto names = phase_names();
    std::vector<double> mass(names.size(), 0), energy(names.size(), 0);
    for (std::size_t i = 0; i < s.x.size(); ++i) {
        mass[fluid_[i]] += mass_[i];
        energy[fluid_[i]] += 0.5 * mass_[i] * double(s.v[i].squaredNorm());
    }
    Json out = {{"mass_kg", 0.0}, {"kinetic_energy_j", 0.0}};
    for (std::size_t f = 0; f < names.size(); ++f) {
        out["mass_kg"] = out["mass_kg"].get<double>() + mass[f];
        out["kinetic_energy_j"] = out["kinetic_energy_j"].get<double>() + energy[f];
        out["fluids"][names[f]] = {{"mass_kg", mass[f]}, {"kinetic_energy_j", energy[f]}};
    }
    out["mean_compression"] = mean_compression_;
    out["max_compression"] = max_compression_;
    if (params_.pressure == PressureSolver::dfsph) {
        out["pressure_iterations"] = last_iterations_;
        out["divergence_iterations"] = last_divergence_iterations_;
    }
    return out;
}

void SphMao2006::save(const State& s, std::ostream& out) const {
    CheckpointWriter w(out);
    w.string(kName);
    w.pod(s.time);
    w.pod(s.steps);
    w.pod(s.max_acceleration);
    w.pod(s.bulk_acceleration);
    w.pod(s.last_dt);
    w.array(s.x);
    w.array(s.v);
    w.array(s.stress);
    w.array(s.stiffness);
    w.array(s.stiffness_v);
}

SphMao2006::State SphMao2006::load(std::istream& in) const {
    CheckpointReader r(in);
    if (r.string() != kName) throw IoError(std::string("checkpoint is not a ") + kName + " state");
    State s;
    s.time = r.pod<Real>();
    s.steps = r.pod<std::uint64_t>();
    s.max_acceleration = r.pod<Real>();
    s.bulk_acceleration = r.pod<Real>();
    s.last_dt = r.pod<Real>();
    s.x = r.array<Vec3>();
    s.v = r.array<Vec3>();
    s.stress = r.array<Mat3>();
    s.stiffness = r.array<Real>();
    s.stiffness_v = r.array<Real>();
    const std::size_t n = fluid_.size();
    if (s.x.size() != n || s.v.size() != n || s.stress.size() != n || s.stiffness.size() != n ||
        s.stiffness_v.size() != n)
        throw IoError(std::string(kName) + " checkpoint has another particle count than the scene");
    return s;
}

}  // namespace tide::solvers
