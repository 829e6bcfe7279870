#pragma once
/// Eulerian liquid on a staggered MAC grid with marker particles: the liquid half of
/// Genevaux, Habibi & Dischler 2003 (PHYSICS.md §1.1-1.4, §1.8). Cells holding a marker are
/// liquid; velocities are advected semi-Lagrangian, made viscous (explicit FTCS where stable,
/// backward Euler otherwise), projected with a multigrid- or MIC(0)-preconditioned CG
/// (ghost-fluid free surface; walls as the open fraction of each face, from the obstacles'
/// signed distance, at the obstacle velocity) and extrapolated into the air and the walls;
/// the markers ride the projected field, holes inside the bulk are reseeded, nozzles inject
/// liquid.
///
/// The coupling force of the solids (§1.6) enters through external_acceleration().
///
/// @see Genevaux, Habibi, Dischler, Simulating fluid-solid interaction, GI 2003
/// @see J. Stam, Stable fluids, SIGGRAPH 1999 (semi-Lagrangian advection)
/// @see R. Bridson, Fluid Simulation for Computer Graphics, 2nd ed. 2015 (projection, MIC(0))
/// @see F. Gibou et al., A second-order-accurate symmetric discretization of the Poisson
///      equation on irregular domains, JCP 2002 (ghost-fluid free surface)
/// @see C. Batty, F. Bertails, R. Bridson, A fast variational framework for accurate
///      solid-fluid coupling, SIGGRAPH 2007 (fractional walls)
#include <cstdint>
#include <limits>
#include <optional>
#include <string>
#include <vector>

#include "core/grid.h"
#include "core/json_reader.h"
#include "core/obstacles.h"
#include "core/region.h"
#include "solvers/mac_liquid/pressure_solver.h"
#include "solvers/simulation.h"

namespace tide::solvers {

/// A nozzle: while active, the cells whose centre is inside `region` are kept full of
/// markers and their faces move at region.velocity, so liquid streams out of it.
struct MacInflow {
    Region region;
    Real start = 0;                                    ///< [s]
    Real end = std::numeric_limits<Real>::infinity();  ///< [s]
    bool active(Real t) const { return t >= start && t < end; }
};

/// The tank shaken: a uniform acceleration A sin(2 pi f t), t < duration, added to gravity
/// (the fictitious force of the tank's frame), for sloshing.
struct MacShake {
    Vec3 acceleration = Vec3::Zero();  ///< amplitude A [m/s^2]
    Real frequency = 1;                ///< f [Hz]
    Real duration = 0;                 ///< [s]; 0 = no shaking
    Vec3 at(Real t) const;
};

/// Solids moving in the liquid as the pressure projection sees them: their mass [kg], volume
/// [m^3] and momentum [kg m/s] splatted onto the faces (ScalarGrid::splat), and their volume
/// per cell [m^3]. A cell a solid reaches is a pressure unknown like a liquid one; a face a
/// solid fills a fraction phi of carries the volume flux (1 - phi) u_liquid + phi u_solid,
/// and the pressure gradient accelerates each share by its own density. Liquid and solid are
/// made incompressible together, so the liquid flows round a moving solid instead of into it,
/// and the impulse the pressure gives the solid (buoyancy, added mass, pressure drag) comes
/// from the same solve (the variational coupling of Batty, Bertails & Bridson 2007 on the
/// faces' solid fractions, for a lattice of nodes instead of a rigid body).
struct ImmersedSolids {
    MacGrid mass, volume, momentum;
    ScalarGrid<Real> cell_volume;  ///< at the cell centres
    bool empty() const { return cell_volume.size() == 0; }
};

/// How walls meet the pressure solve. `fractional`: each face is open by the fraction of its
/// area outside the obstacles and the domain box (from their signed distance at the face's
/// corners), which weighs its flux and its pressure term (Batty, Bertails & Bridson 2007), so
/// sloped and curved walls are smooth. `voxel`: a cell whose centre is inside an obstacle is
/// solid and its faces are walls, a staircase (Genevaux et al. 2003, as the paper's figures).
enum class WallModel { fractional, voxel };

struct MacLiquidParams {
    Real cell_size = 0.02;      ///< h [m], edge of the cubic MAC cells
    Real density = 1000;        ///< rho [kg/m^3]
    Real viscosity = 0;         ///< kinematic nu [m^2/s]; water 1e-6, honey ~1e-2
    int markers_per_cell = 8;   ///< markers seeded per liquid cell; a cube: 1, 8, 27, 64
    Real jitter = 0.5;          ///< random offset of a marker in its sub-cell [fraction]
    int seed = 1;               ///< of the jitter
    Real cfl = 1;               ///< max cells a sample moves per substep [-]
    Real pcg_tolerance = 1e-6;  ///< stop at max|r| <= tol max|b| [-]
    int pcg_max_iterations = 500;
    /// Of the pressure and implicit viscosity solves (pressure_solver.h).
    Preconditioner preconditioner = Preconditioner::multigrid;
    bool reseed = true;  ///< refill cells inside the liquid that lost their markers
    /// Walls push but never pull: a liquid cell beside a wall whose pressure would come out
    /// negative (the wall holding the liquid to it) is freed to p = 0 and the solve repeated.
    bool separating_walls = true;
    WallModel walls = WallModel::fractional;
    BoundaryCondition domain_boundary = BoundaryCondition::free_slip;  ///< grid-box walls
    std::vector<Region> liquid;
    std::vector<MacInflow> inflow;
    MacShake shake;
};

class MacLiquid {
  public:
    enum Label : std::uint8_t { kAir = 0, kFluid = 1, kSolid = 2 };

    struct State {
        ParticleSet markers;               ///< positions and phase (markers carry no velocity)
        MacGrid grid;                      ///< face velocities [m/s]
        std::vector<std::uint8_t> labels;  ///< per cell, from the markers at the step start
        std::vector<Real> pressure;        ///< per cell [Pa], of the last projection
        /// Markers per cell at the step start (saturating); min(1, count / markers_per_cell)
        /// is the fill that places the free surface.
        std::vector<std::uint16_t> counts;
        Real time = 0;
        std::uint64_t steps = 0;  ///< substeps taken; seeds the emitted markers' jitter
        /// max |external_acceleration()| of the last step [m/s^2]: the step bound's share of
        /// the coupling field, kept here so a resumed run takes the same steps.
        Real external_max = 0;
    };

    MacLiquid(MacLiquidParams params, const SceneContext& context);
    static MacLiquidParams read_params(JsonReader& block);

    void init(State& s) const;
    Real max_stable_dt(const State& s) const;
    void step(State& s, Real dt);
    ParticleSet frame(const State& s) const;
    /// Liquid volume (the filled cells' fill, min(open volume, markers / markers_per_cell),
    /// times h^3), its kinetic energy from the cell-centre velocities, and the last pressure
    /// solve.
    Json stats(const State& s) const;
    std::vector<std::string> phase_names() const { return {"liquid"}; }
    void save(const State& s, std::ostream& out) const;
    State load(std::istream& in) const;
    const StageTimers& timers() const { return timers_; }

    // The stages of step(), in order, public for tests and for a coupled driver.
    void label_cells(State& s) const;
    void advect_velocity(State& s, Real dt) const;
    void add_forces(State& s, Real dt) const;
    void enforce_solid_faces(State& s) const;
    void apply_viscosity(State& s, Real dt);
    void project_pressure(State& s, Real dt);
    void extrapolate_velocity(State& s) const;
    void advect_markers(State& s, Real dt) const;
    /// Tops up every active nozzle cell to markers_per_cell markers (after label_cells).
    void emit_markers(State& s) const;
    /// Evens the marker density after advection: cells inside the liquid that lost markers
    /// are topped up, crowded cells thinned (PHYSICS.md §1.4). Returns markers added plus
    /// markers removed.
    std::size_t reseed_markers(State& s) const;

    /// Viscosity is explicit (FTCS) when nu dt / h^2 <= 1/6, its stability bound, and
    /// implicit (backward Euler, solved by PCG) above it.
    bool viscosity_is_implicit(Real dt) const;
    /// The liquid volume the markers fill: sum over cells of min(open volume,
    /// count/markers_per_cell) h^3 [m^3], from the counts of the last label_cells.
    Real liquid_volume(const State& s) const;

    /// Extra acceleration [m/s^2] on the faces (the coupling field a_int of §1.6), added to
    /// gravity on every face touching a liquid cell; zero unless a caller sets it.
    MacGrid& external_acceleration() { return external_; }
    /// Per cell, non-zero where reseeding must not add markers: the cells a coupled solid
    /// occupies, which the coupling force keeps free of liquid. Empty = none.
    std::vector<std::uint8_t>& reseed_exclusion() { return reseed_exclusion_; }
    const MacGrid& external_acceleration() const { return external_; }
    /// The solids of the next step (coupled driver); empty = none. Read by step().
    ImmersedSolids& immersed_solids() { return immersed_; }
    /// Per face, how the last projection changed the velocity of the immersed solids' share
    /// of the face [m/s] (rho_l / rho_s times the liquid's change: the pressure's impulse),
    /// zero on the faces it did not act on. What a coupled driver gathers back onto the nodes
    /// (with sample(), the adjoint of the splat). Kept only while immersed_solids() is set.
    const MacGrid& solid_velocity_change() const { return solid_change_; }

    /// The divergence of cell (i, j, k) [1/s] that the projection removes: the net volume flux
    /// out of it over h^3, each face's flux its open fraction's velocity plus the rest's wall
    /// velocity (the plain grid divergence where no wall cuts the cell).
    Real divergence(const State& s, int i, int j, int k) const;
    /// The open fraction of face `face` of axis `axis` as posed now: 1 = free, 0 = wall.
    Real open_fraction(int axis, const Vec3i& face) const;

    /// Assembles Bridson's Poisson matrix scaled by dt / (rho h^2) for the FLUID cells of
    /// `labels`, and the right-hand side -div u. FLUID cells flagged in `released` (if given)
    /// are no unknowns: they hold p = 0, as a surface at their centre.
    void build_pressure_system(const State& s, Real dt, PoissonSystem& A, std::vector<Real>& rhs,
                               const std::vector<std::uint8_t>* released = nullptr) const;

    const PcgStats& last_pcg() const { return pcg_; }
    /// Per cell, 1 where the last projection freed a liquid cell from the wall pulling it
    /// (separating_walls): p = 0 there, and its divergence is left to the liquid leaving it.
    const std::vector<std::uint8_t>& released_cells() const { return released_; }
    /// Of the last implicit viscosity solve, summed over the three axes.
    const PcgStats& last_viscosity_pcg() const { return viscosity_pcg_; }
    const MacLiquidParams& params() const { return params_; }
    Real marker_radius() const;
    /// Layers of faces filled by extrapolate_velocity: max(2, ceil(cfl) + 1).
    int extrapolation_layers() const;

  private:
    Vec3i cell_coords(std::size_t c) const {
        return {int(c % cells_.x()), int(c / cells_.x() % cells_.y()),
                int(c / (std::size_t(cells_.x()) * cells_.y()))};
    }
    bool face_touches_fluid(const State& s, int axis, int i, int j, int k) const;
    /// Fractional distance from a FLUID cell's centre to the surface towards an AIR
    /// neighbour, from its fill: phi = 1/2 - fill at both centres, AIR having fill 0.
    Real surface_theta(const State& s, std::size_t cell) const;
    /// Fractional walls: the empty cut cells whose cut_cell_fill is 1/2 or more are FLUID.
    void wet_cut_cells(State& s) const;
    /// A cut cell's fill read over it and its open face neighbours: their markers over
    /// markers_per_cell times their open volume.
    Real cut_cell_fill(const State& s, std::size_t cell) const;
    /// min(1, markers / (markers_per_cell x open volume) + immersed solid volume / h^3) of a
    /// cell; cut_cell_fill where the open volume holds no marker site.
    Real cell_fill(const State& s, std::size_t cell) const;
    /// The share of a cell its markers fill, for the volume: min(open volume, markers /
    /// markers_per_cell).
    double filled_share(const State& s, std::size_t cell) const;
    /// On each face an immersed solid reaches: the face's velocity becomes the volume flux of
    /// its liquid and solid shares, face_weight_ their mobility (1 - phi) + phi rho_l / rho_s,
    /// and liquid_velocity_ keeps the liquid's own velocity for after the projection.
    void share_faces_with_immersed_solids(State& s);
    /// face_weight_ of a face (1 with no immersed solid).
    Real face_weight(const State& s, int axis, const Vec3i& face) const;
    void count_markers(State& s) const;
    void sort_markers(State& s) const;
    /// The viscous system (I - dt nu L) u = b of the faces of one axis that touch the liquid
    /// and are not fixed by a solid or a nozzle.
    void build_viscosity_system(const State& s, int axis, Real dt, PoissonSystem& A,
                                std::vector<Real>& rhs) const;
    void check_finite(const State& s, const char* stage) const;

    MacLiquidParams params_;
    SceneContext context_;
    Vec3i cells_ = Vec3i::Zero();
    Vec3 origin_ = Vec3::Zero();
    bool fractional() const { return params_.walls == WallModel::fractional; }
    /// Labels the cells and faces of the domain's box and the static obstacles.
    void label_static_solids(const MacGrid& layout);
    /// Adds the moving obstacles' cells and faces where they are posed now.
    void pose_moving_solids();
    bool face_touches_solid(int axis, const Vec3i& face) const;
    /// A side is a cell a moving obstacle makes solid now.
    bool face_touches_moving_solid(int axis, const Vec3i& face) const;
    /// Open fraction of a face from the signed distance psi at the grid nodes (`psi(node)`)
    /// and, where its corners do not settle it, at the face's centre (`centre()`).
    template <class Psi, class Centre>
    Real face_open_fraction(int axis, const Vec3i& face, Psi&& psi, Centre&& centre) const;
    /// The share of a cell's marker sites (its markers_per_cell sub-cell centres) where the
    /// walls' `distance` is >= 0, 1 or 0 where psi at its corners (`psi(node)`) has one
    /// sign: its open volume, as markers fill it.
    template <class Psi, class Distance>
    Real cell_open_volume(const Vec3i& c, Psi&& psi, Distance&& distance) const;
    /// Where a seeded or reseeded marker goes: its jittered site if outside the obstacles
    /// (fractional walls: if its sub-cell's centre is, and else that centre), else nowhere.
    std::optional<Vec3> open_marker_site(const Vec3& jittered, const Vec3& centre) const;
    /// Of a grid node (cells_ + 1 per axis) in static_node_distance_.
    std::size_t node_index(const Vec3i& q) const {
        return (std::size_t(q.z()) * (cells_.y() + 1) + q.y()) * (cells_.x() + 1) + q.x();
    }
    /// psi with round-off about 0 made 0.
    Real snapped(Real psi) const;
    /// Solid (fractional walls): all six faces closed.
    bool cell_closed(const Vec3i& c) const;
    /// Fractional walls: the closed faces near the liquid take the extrapolated velocity
    /// with its normal component relative to the wall removed (free slip) or the wall's
    /// velocity (no slip), so liquid slides along a sloped wall instead of stopping at it.
    void constrain_closed_faces(State& s, const std::vector<std::uint8_t> (&reached)[3]) const;
    /// Signed distance [m] of the domain box's inside and the static obstacles (< 0 in solid).
    Real static_distance(const Vec3& x) const;

    /// per cell: solid now (voxel: centre inside an obstacle or outside the domain;
    /// fractional: every face closed)
    std::vector<std::uint8_t> solid_;
    std::vector<std::uint8_t> static_solid_;  ///< the same for the static obstacles alone
    /// Per cell its open volume fraction, 1 with voxel walls: a full cell a wall cuts holds
    /// that fraction of markers_per_cell.
    std::vector<Real> open_volume_;
    /// Per face its open fraction (now, and of the walls at rest alone) and the velocity of
    /// the wall covering the rest [m/s] (0 but at moving obstacles).
    std::vector<Real> open_[3], static_open_[3], wall_velocity_[3];
    /// psi at the grid nodes of the walls at rest (fractional walls).
    std::vector<Real> static_node_distance_;
    /// The closed faces (open fraction 0), which carry the wall velocity: of the walls at
    /// rest, and of the moving obstacles as posed now.
    std::vector<std::uint32_t> solid_faces_[3], moving_faces_[3];
    /// Per face: 0 = free, else 1 + BoundaryCondition of the solid it borders (now, and of
    /// the walls at rest alone).
    std::vector<std::uint8_t> face_boundary_[3], static_face_boundary_[3];
    /// The cell box [lo, hi) about the moving obstacles at their last pose, two cells past
    /// their bounds, where crowded markers are moved rather than dropped (empty: lo >= hi);
    /// and the box one cell past them whose cells and faces the pose set.
    Vec3i moving_lo_ = Vec3i::Zero(), moving_hi_ = Vec3i::Zero();
    Vec3i posed_lo_ = Vec3i::Zero(), posed_hi_ = Vec3i::Zero();
    std::vector<std::vector<std::uint32_t>> inflow_cells_;  ///< per nozzle
    MacGrid external_;
    ImmersedSolids immersed_;
    MacGrid solid_change_;
    /// Per face its mobility over the liquid's, (1 - phi) + phi rho_l / rho_s, the factor of
    /// the face's term in the pressure solve and its gradient; empty = 1 everywhere.
    std::vector<Real> face_weight_[3];
    std::vector<Real> liquid_velocity_[3];
    std::vector<std::uint8_t> reseed_exclusion_;
    PcgStats pcg_, viscosity_pcg_;
    // Reused by every solve (pressure and viscosity): no per-step allocation of grid arrays.
    PoissonSystem system_;
    std::vector<std::uint8_t> released_;  ///< cells freed from a wall by the last projection
    /// The separating walls' active set (MacLiquidParams::separating_walls).
    void release_from_walls(State& s, Real dt, Real tol);
    std::vector<Real> rhs_;
    PcgWorkspace work_;
    StageTimers timers_;
};

}  // namespace tide::solvers
