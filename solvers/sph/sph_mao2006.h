#pragma once
/// SPH non-Newtonian fluids that collide without mixing, Mao & Yang 2006 (PHYSICS.md §2):
/// each fluid has its own density sum (the fluids never see each other's pressure), a linear
/// equation of state, Morris viscosity and a Maxwell viscoelastic stress of shear modulus Ms
/// with the Jaumann rate (§2.3). Fluids meet only through the collision model: a particle
/// strictly inside the convex hull of the other fluid's neighbours is detected (§2.4), hit
/// by a virtual particle of that fluid in an elastic collision whose momentum change goes back
/// to the neighbours with normalised weights (§2.5), and moved out of the hull along the
/// interface normal, the two fluids' order alternating every step (§2.6).
///
/// @see X. Mao, Z. Yang, Simulation of immiscible fluids collision, ... 2006
/// @see J. P. Morris et al., Modeling low Reynolds number incompressible flows using SPH, JCP 1997
#include <memory>
#include <string>
#include <vector>

#include "core/neighbors.h"
#include "core/region.h"
#include "solvers/simulation.h"
#include "solvers/sph/hull.h"
#include "solvers/sph/obstacle_lattice.h"

namespace tide::solvers {

/// A position or velocity padded to four components (the last 0): one neighbour's is one
/// vector register, so the neighbour passes take half the instructions of three scalars.
using Vec4 = Eigen::Matrix<Real, 4, 1>;

struct SphFluid {
    std::string name = "fluid";
    std::vector<Region> regions;  ///< where its particles start, with their velocity
    Real density = 1000;          ///< rho_0 [kg/m^3]; particle mass = rho_0 spacing^3
    Real viscosity = 0.5;         ///< mu [Pa s]
    Real shear_modulus = 0;       ///< Ms [Pa]; 0 = Newtonian
    Real relaxation_time = 0.5;   ///< lambda_r [s] of the Maxwell stress
    Real surface_tension = 0;     ///< gamma of Akinci et al. 2013 [N m^3 / kg^2]; 0 = none
};

/// How pressure keeps each fluid at its rest density: the linear equation of state of weakly
/// compressible SPH (steps bound by the sound speed), or the density solve of divergence-free
/// SPH (Bender & Koschier 2015; steps bound by the flow speed, about ten times longer).
enum class PressureSolver { eos, dfsph };

/// Which convex hull the collision test builds: the allocation-free SmallHull, or CGAL's
/// (the reference, about 15 times slower).
enum class HullMethod { small, cgal };

struct SphParams {
    Real spacing = 0.01;    ///< initial particle spacing [m]
    Real support = 2.5;     ///< h = support x spacing (kernel radius)
    Real sound_speed = 20;  ///< c_0 [m/s]: p = max(0, c_0^2 (rho - rho_0))
    Real cfl = 0.3;         ///< of the acoustic/elastic bound (PHYSICS §2.9)
    PressureSolver pressure = PressureSolver::eos;
    Real flow_cfl = 0.4;                 ///< dfsph: dt <= flow_cfl spacing / |v|max
    Real density_tolerance = 1e-3;       ///< dfsph: mean compression left, relative to rho_0
    Real peak_density_tolerance = 4e-3;  ///< dfsph: largest compression left, relative to rho_0
    int max_iterations = 100;            ///< dfsph: iterations of each solve per step
    bool divergence_solve = false;       ///< dfsph: the divergence-free solve before the forces
    Real divergence_tolerance = 1e-3;    ///< dfsph: mean dt D rho/Dt left, relative to rho_0
    /// epsilon of the Monaghan 2000 / Gray et al. 2001 artificial stress against the tensile
    /// instability of the elastic stress; 0 = off
    Real tensile_correction = 0.3;
    bool collision = true;        ///< the Mao & Yang model; off: fluids pass through each other
    bool alternate_order = true;  ///< §2.6: alternate which fluid is projected first
    HullMethod hull = HullMethod::small;
    std::vector<SphFluid> fluids;
};

class SphMao2006 {
  public:
    struct State {
        std::vector<Vec3> x, v;
        std::vector<Eigen::Matrix<Real, 3, 3>> stress;  ///< T, symmetric traceless [Pa]
        Real time = 0;
        std::uint64_t steps = 0;    ///< alternates the collision order
        Real max_acceleration = 0;  ///< of the last step, for the force bound
        /// dfsph: the whole acceleration, the solve's pressure included, of nearly every
        /// particle (a quantile), for its bound
        Real bulk_acceleration = 0;
        /// dfsph: the stiffness kappa dt^2 each solve (density, divergence) applied last
        /// step, its warm start, and that step's length [s]
        std::vector<Real> stiffness, stiffness_v;
        Real last_dt = 0;
    };

    SphMao2006(SphParams params, const SceneContext& context);
    static SphParams read_params(JsonReader& block);

    void init(State& s) const;
    Real max_stable_dt(const State& s) const;
    void step(State& s, Real dt);
    ParticleSet frame(const State& s) const;
    /// Mass and kinetic energy per fluid and in all, and the last step's density-solve
    /// iterations (dfsph).
    Json stats(const State& s) const;
    std::vector<std::string> phase_names() const;
    void save(const State& s, std::ostream& out) const;
    State load(std::istream& in) const;
    const StageTimers& timers() const { return timers_; }
    /// dfsph: density-solve iterations summed over the steps so far (for benchmarks).
    long pressure_iterations() const { return iterations_; }
    /// dfsph: divergence-solve iterations summed over the steps so far.
    long divergence_iterations() const { return divergence_iterations_; }
    /// dfsph: steps taken again as two halves, their solve not converged.
    long halved_steps() const { return halved_; }
    /// Mean and largest compression rho / rho_0 - 1 (0 where below rest) at the last step's
    /// start.
    double mean_compression() const { return mean_compression_; }
    double max_compression() const { return max_compression_; }

    const std::vector<std::uint32_t>& fluid_of() const { return fluid_; }
    const std::vector<Real>& masses() const { return mass_; }
    Real support() const { return h_; }
    /// Rest density of fluid f as the kernel sum of its initial lattice (so a lattice at
    /// rest is at zero pressure).
    Real rest_density(std::size_t f) const { return rest_[f]; }
    /// Particles of each fluid strictly inside the hull of another fluid's neighbours.
    std::size_t count_inside(const State& s) const;

    /// The response of §2.5 for particle i inside fluid `other`: returns false when i has
    /// fewer than 4 neighbours of `other` or is not inside their hull.
    bool collide(State& s, std::size_t i, std::uint32_t other) const;
    /// The projection of §2.6: the move that takes i out of the hull of its `other`
    /// neighbours, or zero when i is not inside.
    /// `lag`: how far the particles may have moved since the neighbour grid was built.
    Vec3 projection(const State& s, std::size_t i, std::uint32_t other, Real lag = 0) const;

    /// Indexes the positions of s for the neighbour queries of collide(), project() and
    /// count_inside() (step() does it itself).
    void build_neighbors(const State& s) const;

  private:
    void handle_collisions(State& s);
    void boundaries(State& s) const;
    /// The watchdog: non-finite or faster than limits.max_speed stops the run.
    void check(const State& s) const;
    /// The neighbours of x in fluid `other` (within h, at most SmallHull::kMaxPoints) and
    /// their hull.
    struct Immersion {
        std::array<std::uint32_t, SmallHull::kMaxPoints> neighbors;
        int count = 0;
        SmallHull hull;
    };
    bool immersed(const State& s, const Vec3& x, std::uint32_t other, Immersion& out,
                  Real lag = 0) const;

    SphParams params_;
    SceneContext context_;
    Real h_ = 0;
    std::vector<std::uint32_t> fluid_;  ///< per particle
    std::vector<Real> mass_;            ///< per particle
    std::vector<Real> rest_;            ///< per fluid
    std::vector<Vec3> initial_x_, initial_v_;
    /// Walls as a continuation of the lattice: per unit particle mass, the density and the
    /// (inward) kernel-gradient sum of the lattice rows beyond a plane at distance d, sampled
    /// at kWallSamples distances over [0, h].
    static constexpr int kWallSamples = 64;
    std::vector<Real> wall_density_, wall_gradient_;
    /// Per unit mass, a particle's density and push (the gradient sum, into the fluid) from
    /// walls.
    struct WallSums {
        Real density = 0;
        Vec3 push = Vec3::Zero();
    };
    /// The domain box's faces within h of x (zero sums where none is).
    WallSums box_walls(const Vec3& x) const;
    /// The lattice continued beyond the domain box's faces within h of x, each site
    /// counted once: for edges and corners, where the faces' tables overlap.
    WallSums box_edge_sums(const Vec3& x) const;
    Real wall_table(const std::vector<Real>& table, Real d) const;
    /// True when an obstacle's wall nearest x lies on a face of the domain box (within a
    /// quarter spacing) or beyond it: a tank as large as the domain is the box's faces,
    /// counted once by box_walls (counted twice, a dfsph start lattice in a corner read
    /// twice its density and blew apart in the first step).
    bool on_box_face(const Vec3& x, const ObstacleHit& hit) const;
    /// The obstacles' walls (none without obstacles), shared as the grid is.
    std::shared_ptr<ObstacleLattice> obstacle_lattice_;
    /// Neighbour grid of the current positions (rebuilt by build_neighbors; shared so that
    /// const queries can use it and copies of the solver stay cheap).
    std::shared_ptr<NeighborGrid> grid_ = std::make_shared<NeighborGrid>();
    StageTimers timers_;
    bool build_hull(const Vec3* points, int count, SmallHull& hull) const;

    /// The step's working set, in the neighbour grid's sorted order (slots) for locality:
    /// gathered from the state, updated, scattered back.
    struct Work {
        std::vector<std::uint32_t> particle;  ///< slot -> particle index
        std::vector<std::uint32_t> fluid;
        std::vector<Real> mass, rho, p, inv_rho, p_over_rho2;
        /// dfsph: alpha, kappa, kappa / rho^2, the warm starts
        std::vector<Real> alpha, kappa, scaled, stiffness, stiffness_v;
        /// the grid's sorted positions (relative to its origin: the solve's sums below take
        /// differences of products of them), the velocities
        std::vector<Vec4> x, v;
        /// dfsph: G_i = sum_j s_ij (x_i - x_j) over the own fluid (grad W_ij = s_ij (x_i -
        /// x_j)), and each particle's terms of the solve's two sums over its neighbours:
        /// (v, v.x) for the density rate, (k x, k) for the correction (k = kappa / rho^2);
        /// see density_rate and apply_stiffness
        std::vector<Vec4> gradient, rate_terms, push_terms;
        std::vector<Vec3> a, normal;
        std::vector<Vec3> push;  ///< the pressure's acceleration (a: the other forces')
        std::vector<Vec3> wall;  ///< sum over the walls near of m G(d) n (see solve_pressure)
        /// dfsph: the density at the predicted positions less the solve's linear prediction,
        /// at its last check (see check_prediction), and those positions
        std::vector<Real> offset;
        std::vector<Vec4> predicted;
        std::vector<Real> scratch;
        /// dfsph with obstacles: the nearest one's inward normal and distance (h when farther)
        std::vector<Vec4> obstacle;
        std::vector<Real> friction;  ///< and its friction coefficient
        /// dfsph with obstacles: their sites' m sum grad W (the push) and m sum W (see
        /// ObstacleLattice), for the check of the prediction
        std::vector<Vec4> obstacle_share;
        /// dfsph with a moving obstacle: its surface velocity at the particle (nearest), and
        /// the density rate the sites' motion adds, m sum v_site.grad W (see density_rate)
        std::vector<Vec3> obstacle_velocity;
        std::vector<Real> wall_rate;
        std::vector<Eigen::Matrix<Real, 3, 3>> stress, artificial, rate;
        /// per slot, its own-fluid neighbour slots (from first[slot] on; at most
        /// listed_capacity_)
        std::vector<std::uint32_t> list;
        /// of each listed pair: grad W_ij = slope (x_i - x_j), in single precision (half the
        /// memory traffic of the pressure passes; 1e-7 relative)
        std::vector<float> slope;
        std::vector<int> listed;         ///< their count (> listed_capacity_: query the grid again)
        std::vector<std::size_t> first;  ///< where a slot's list starts in list and slope
        std::vector<std::int32_t> other;  ///< a fluid with a particle within h, or -1
        /// dfsph with several fluids: the other fluids' neighbours kept after the own ones
        /// (from first[slot] + listed[slot] on), or -1 when they did not fit (query the grid)
        std::vector<std::int32_t> crossed;
    };
    template <class T, class F>
    T sum_listed(std::size_t i, T zero, F&& term) const;
    void gather(const State& s);
    void densities();
    void surface_normals();
    void accelerations();
    void advance_stress(Real dt);
    /// dfsph: corrects the velocities so that the predicted densities reach the rest
    /// density (divergence = false) or the density stops growing (true), Bender & Koschier
    /// 2017, Algorithms 3 and 2; returns the iterations taken.
    int solve_pressure(Real dt, bool divergence);
    /// dfsph: halves the stiffness where the particle is not compressed now, zeroes it
    /// elsewhere, and gives its kappa / rho^2 in `scaled` (and the push terms).
    void warm_start(std::vector<Real>& stiffness, Real dt, Real rescale, std::vector<Real>& scaled);
    /// dfsph: this step's length over the last one's, for the warm starts (see advance)
    Real dt_ratio_ = 1;
    /// sum_j s_ij terms[j] over the own-fluid neighbours j of slot i (grad W_ij = s_ij (x_i -
    /// x_j)), from the density pass's list when it fits, else from the grid.
    Vec4 sum_slopes(std::size_t i, const std::vector<Vec4>& terms) const;
    /// dfsph with several fluids: term(j, slope) summed over the other fluids' neighbours j
    /// of slot i (grad W_ij = slope (x_i - x_j)).
    template <class T, class F>
    T sum_crossed(std::size_t i, T zero, F&& term) const;
    Real density_rate(std::size_t slot) const;
    /// dfsph: slot i's terms of the solve's sums, from its velocity or its kappa / rho^2.
    void set_rate_terms(std::size_t i);
    void set_push_terms(std::size_t i, Real scaled);
    /// The velocity change of the kappas in w_.scaled; adds kappa dt^2 to `stiffness` when
    /// given (the next step's warm start).
    void apply_stiffness(Real dt, std::vector<Real>* stiffness = nullptr);
    /// dfsph: limits slot i's velocity so that the step leaves it at least half a spacing
    /// from the walls (see hold_off_walls in the source).
    void hold_off_walls(std::size_t i, Real dt);
    void measure_compression();
    /// dfsph: |dv / dt| of the last step at kAccelerationQuantile of the particles.
    Real total_acceleration_quantile();
    /// dfsph: the density solve's offsets from the densities at the predicted positions;
    /// returns the largest change of an offset, relative to rho_0.
    Real check_prediction(Real dt);
    /// step(), halving dt where the density solve does not converge.
    void advance(State& s, Real dt, int halvings);
    bool solved_ = true;  ///< the last density solve converged
    long halved_ = 0;
    Work w_;
    int listed_capacity_ = 0;  ///< own-fluid neighbours kept per slot
    int bulk_neighbors_ = 0;   ///< fewer own-fluid neighbours: a surface particle
    long iterations_ = 0, last_iterations_ = 0;
    long divergence_iterations_ = 0, last_divergence_iterations_ = 0;
    double mean_compression_ = 0, max_compression_ = 0;
    bool elastic_ = false, cohesive_ = false;  ///< any fluid with Ms > 0, gamma > 0
    /// dfsph with several fluids: the density solve sees every fluid's neighbours (see
    /// densities), so the fluids' pressures hold each other off
    bool mixed_ = false;
};

}  // namespace tide::solvers
