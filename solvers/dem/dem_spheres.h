#pragma once
/// Soft-sphere discrete elements: balls and blocks of particles that fall, collide and pile
/// up. It is the pipeline's first solver, real but simple, until the papers' solvers land.
///
/// @see P. A. Cundall, O. D. L. Strack, A discrete numerical model for granular assemblies,
///      Geotechnique 1979 (linear spring-dashpot normal force, Coulomb-capped friction).
#include <random>
#include <string>
#include <vector>

#include "core/json_reader.h"
#include "core/neighbors.h"
#include "core/region.h"
#include "solvers/simulation.h"

namespace tide::solvers {

struct DemSource {
    Region region;
    std::string fluid = "liquid";  ///< one mesh and material per fluid
};

struct DemParams {
    Real particle_radius = 0.01;  ///< r [m]; particles start on a lattice of spacing 2r
    Real density = 1000;          ///< [kg/m^3], gives the particle mass 4/3 pi r^3 rho
    Real stiffness = 2000;        ///< k_n [N/m], normal contact spring
    Real restitution = 0.3;       ///< e [-], particle-particle; sets the dashpot
    Real friction = 0.3;          ///< mu [-], Coulomb cap of the tangential force
    Real jitter = 0.05;           ///< random offset of the start lattice [fraction of r]
    int seed = 1;                 ///< of the jitter
    std::vector<DemSource> sources;
};

class DemSpheres {
  public:
    struct State {
        ParticleSet particles;  ///< attributes: v [m/s], phase
        Real time = 0;
    };

    DemSpheres(DemParams params, const SceneContext& context);
    static DemParams read_params(JsonReader& block);

    void init(State& s) const;
    Real max_stable_dt(const State& s) const;
    void step(State& s, Real dt);
    ParticleSet frame(const State& s) const;
    /// Mass and kinetic energy of the particles.
    Json stats(const State& s) const;
    std::vector<std::string> phase_names() const { return phases_; }
    void save(const State& s, std::ostream& out) const;
    State load(std::istream& in) const;
    const StageTimers& timers() const { return timers_; }

    Real particle_mass() const { return mass_; }

  private:
    void compute_forces(const State& s);
    void integrate(State& s, Real dt) const;
    Real dashpot(Real restitution, Real effective_mass) const;

    DemParams params_;
    SceneContext context_;
    std::vector<std::string> phases_;
    Real mass_ = 0;
    Real damping_pair_ = 0;           ///< c_n for particle pairs [kg/s]
    std::vector<Real> damping_wall_;  ///< c_n against each obstacle (its restitution) [kg/s]
    NeighborGrid grid_;
    std::vector<Vec3> force_;
    StageTimers timers_;
};

}  // namespace tide::solvers
