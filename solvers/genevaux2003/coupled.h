#pragma once
/// Two-way coupling of the MAC liquid and the spring-mass solids, Genevaux, Habibi & Dischler
/// 2003 §3 (PHYSICS.md §1.6, §1.8, §1.10): a visco-elastic force between interface markers
/// and solid nodes closer than R, summed per cell, averaged onto the faces (eq. 3) and turned
/// into the fluid's acceleration field, while the opposite forces act on the nodes; the
/// solids are sub-cycled with the markers frozen and the fluid receives the time-averaged
/// force, so action equals reaction over every step. Buoyancy is not coded: it comes from the
/// pressure around the region the force keeps free of markers.
#include "solvers/mac_liquid/mac_liquid.h"
#include "solvers/spring_mass/spring_mass.h"

namespace tide::solvers {

struct CouplingParams {
    Real radius = 0;       ///< R = d_int [m]; 0 = max(0.9 s, 0.75 h)
    Real stiffness = 150;  ///< k_int [N/m]
    Real damping = 0.15;   ///< lambda_int [N s/m]
    /// Markers per cell taking part (the first ones of each cell); 0 = all. k_int and
    /// lambda_int scale by markers_per_cell / this, so the force per cell stays the same.
    int interface_markers_per_cell = 0;
};

struct Genevaux2003Params {
    MacLiquidParams liquid;
    SpringMassParams solids;
    CouplingParams coupling;
};

class Genevaux2003 {
  public:
    struct State {
        MacLiquid::State fluid;
        SpringMass::State solid;
        Real time = 0;
    };
    /// What the last step exchanged, for tests and reports.
    struct Exchange {
        Vec3 force_on_markers = Vec3::Zero();  ///< sum over markers, averaged over substeps [N]
        Vec3 force_on_nodes = Vec3::Zero();    ///< sum over nodes, averaged [N]
        Vec3 face_force = Vec3::Zero();        ///< sum over the faces given to the fluid [N]
        std::size_t pairs = 0;                 ///< marker-node pairs closer than R (first substep)
        int substeps = 0;                      ///< solid substeps of the step
    };

    Genevaux2003(Genevaux2003Params params, const SceneContext& context);
    static Genevaux2003Params read_params(JsonReader& block);

    void init(State& s) const;
    Real max_stable_dt(const State& s) const;
    void step(State& s, Real dt);
    ParticleSet frame(const State& s) const;
    /// The liquid's figures, with the solids' mass and kinetic energy under "solids".
    Json stats(const State& s) const;
    std::vector<std::string> phase_names() const { return fluid_.phase_names(); }
    std::vector<std::string> solid_names() const { return solid_.solid_names(); }
    std::vector<TriangleMesh> solid_meshes(const State& s) const {
        return solid_.solid_meshes(s.solid);
    }
    void save(const State& s, std::ostream& out) const;
    State load(std::istream& in) const;
    /// The coupling's and the solids' stages, and the fluid's.
    const StageTimers& timers() const;

    const Exchange& last_exchange() const { return exchange_; }
    const MacLiquid& fluid() const { return fluid_; }
    const SpringMass& solid() const { return solid_; }
    Real coupling_radius() const { return radius_; }

  private:
    /// Forces of every marker-node pair within R: on the nodes (added to node_force) and on
    /// the markers (added to marker_force, indexed like `markers`).
    void pair_forces(const SpringMass::State& solid, const std::vector<Vec3>& x,
                     const std::vector<Vec3>& v, std::vector<Vec3>& node_force,
                     std::vector<Vec3>& marker_force, std::size_t* pairs,
                     std::vector<std::uint32_t>* per_node) const;
    void exclude_solid_cells(const State& s);
    /// The nodes at x moving at v, splatted as the liquid's immersed solids.
    void immerse_solids(const std::vector<Vec3>& x, const std::vector<Vec3>& v);
    /// Adds the last projection's impulse to the velocities v of the nodes at x (where they
    /// were splatted), each solid's affine part of it.
    void apply_pressure_impulse(const std::vector<Vec3>& x, std::vector<Vec3>& v) const;

    Genevaux2003Params params_;
    MacLiquid fluid_;
    SpringMass solid_;
    Real radius_ = 0, k_ = 0, damping_ = 0;  ///< R and the interface-scaled k_int, lambda_int
    Exchange exchange_;
    StageTimers timers_;
    mutable StageTimers all_timers_;
};

}  // namespace tide::solvers
