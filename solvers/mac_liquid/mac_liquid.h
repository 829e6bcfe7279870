#pragma once
/// Eulerian liquid on a staggered MAC grid with marker particles: the liquid half of
/// Genevaux, Habibi & Dischler 2003 (PHYSICS.md §1.1-1.4, §1.8). Cells holding a marker are
/// liquid; velocities are advected semi-Lagrangian, projected with a MIC(0)-preconditioned CG
/// (free surface p = 0, solid faces at the obstacle velocity) and extrapolated into the air;
/// the markers ride the projected field.
///
/// Not in this slice: viscosity (§1.3c), the solid coupling force (§1.6; the
/// external_acceleration() face field is its entry point), ghost-fluid surface pressure (the
/// free surface is first-order Dirichlet: p = 0 at the centre of the first AIR cell), and
/// marker reseeding (§1.4).
///
/// @see Genevaux, Habibi, Dischler, Simulating fluid-solid interaction, GI 2003
/// @see J. Stam, Stable fluids, SIGGRAPH 1999 (semi-Lagrangian advection)
/// @see R. Bridson, Fluid Simulation for Computer Graphics, 2nd ed. 2015 (projection, MIC(0))
#include <cstdint>
#include <string>
#include <vector>

#include "core/grid.h"
#include "core/json_reader.h"
#include "core/region.h"
#include "solvers/mac_liquid/pressure_solver.h"
#include "solvers/simulation.h"

namespace tide::solvers {

struct MacLiquidParams {
    Real cell_size = 0.02;      ///< h [m], edge of the cubic MAC cells
    Real density = 1000;        ///< rho [kg/m^3]
    int markers_per_cell = 8;   ///< markers seeded per liquid cell; a cube: 1, 8, 27, 64
    Real jitter = 0.5;          ///< random offset of a marker in its sub-cell [fraction]
    int seed = 1;               ///< of the jitter
    Real cfl = 1;               ///< max cells a sample moves per substep [-]
    Real pcg_tolerance = 1e-6;  ///< stop at max|r| <= tol max|b| [-]
    int pcg_max_iterations = 500;
    std::vector<Region> liquid;
};

class MacLiquid {
  public:
    enum Label : std::uint8_t { kAir = 0, kFluid = 1, kSolid = 2 };

    struct State {
        ParticleSet markers;               ///< attributes: v [m/s] (grid velocity), phase
        MacGrid grid;                      ///< face velocities [m/s]
        std::vector<std::uint8_t> labels;  ///< per cell, from the markers at the step start
        std::vector<Real> pressure;        ///< per cell [Pa], of the last projection
        Real time = 0;
    };

    MacLiquid(MacLiquidParams params, const SceneContext& context);
    static MacLiquidParams read_params(JsonReader& block);

    void init(State& s) const;
    Real max_stable_dt(const State& s) const;
    void step(State& s, Real dt);
    ParticleSet frame(const State& s) const;
    std::vector<std::string> phase_names() const { return {"liquid"}; }
    void save(const State& s, std::ostream& out) const;
    State load(std::istream& in) const;
    const StageTimers& timers() const { return timers_; }

    // The stages of step(), in order, public for tests and for a coupled driver.
    void label_cells(State& s) const;
    void advect_velocity(State& s, Real dt) const;
    void add_forces(State& s, Real dt) const;
    void enforce_solid_faces(State& s) const;
    void project_pressure(State& s, Real dt);
    void extrapolate_velocity(State& s) const;
    void advect_markers(State& s, Real dt) const;

    /// Extra acceleration [m/s^2] on the faces (the coupling field a_int of §1.6), added to
    /// gravity on every face touching a liquid cell; zero unless a caller sets it.
    MacGrid& external_acceleration() { return external_; }
    const MacGrid& external_acceleration() const { return external_; }

    /// Assembles Bridson's Poisson matrix scaled by dt / (rho h^2) for the FLUID cells of
    /// `labels`, and the right-hand side -div u.
    void build_pressure_system(const State& s, Real dt, PoissonSystem& A,
                               std::vector<Real>& rhs) const;

    const PcgStats& last_pcg() const { return pcg_; }
    const MacLiquidParams& params() const { return params_; }
    Real marker_radius() const;
    /// Layers of faces filled by extrapolate_velocity: max(2, ceil(cfl) + 1).
    int extrapolation_layers() const;

  private:
    bool face_touches_fluid(const State& s, int axis, int i, int j, int k) const;
    void check_finite(const State& s, const char* stage) const;

    MacLiquidParams params_;
    SceneContext context_;
    Vec3i cells_ = Vec3i::Zero();
    Vec3 origin_ = Vec3::Zero();
    std::vector<std::uint8_t> solid_;  ///< per cell: centre inside an obstacle or the domain
    /// Faces with a solid cell (or the grid boundary) on a side: index and wall velocity.
    std::vector<std::uint32_t> solid_faces_[3];
    std::vector<Real> solid_face_velocity_[3];
    MacGrid external_;
    PcgStats pcg_;
    StageTimers timers_;
};

}  // namespace tide::solvers
