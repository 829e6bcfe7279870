#pragma once
/// Highly viscous, sticky liquid as a particle system (Kim 2000; PHYSICS.md §3.1-3.2):
/// shifted Lennard-Jones attraction and repulsion, a pairwise friction that grows with the
/// local particle density, gravity, penalty contact with every obstacle, and stickiness: a
/// particle that touches an obstacle is glued to it until the other forces pull it off
/// harder than its substance's stickiness. Every first contact is kept in a collision
/// history. The surface is the implicit layer of core/implicit_field.h, ray traced at render.
///
/// @see K. Kim, Animating highly viscous liquids with particle system and implicit surface
///      modeling, 2000.
/// @see G. Miller, A. Pearce, Globular dynamics: a connected particle system for animating
///      viscous fluids, Computers & Graphics 1989 (the Lennard-Jones lineage).
#include <string>
#include <vector>

#include "core/json_reader.h"
#include "core/neighbors.h"
#include "core/region.h"
#include "solvers/simulation.h"

namespace tide::solvers {

struct ViscousSource {
    Region region;
    std::string fluid = "liquid";
    Real stickiness = -1;  ///< sigma_s [m/s^2] of this substance; < 0: the solver's default
};

struct ViscousParams {
    Real spacing = 0.01;           ///< d0 [m]: rest distance and start lattice
    Real density = 1400;           ///< [kg/m^3]: particle mass = density d0^3
    Real pair_stiffness = 50;      ///< kappa [N/m]: slope of the pair force at d0
    Real cutoff = 2;               ///< d_c / d0 [-]
    Real friction = 0.05;          ///< alpha_0 [N s/m]: density-dependent pair friction
    Real contact_stiffness = 200;  ///< k_c [N/m]: obstacle penalty
    Real contact_damping = 1.0;    ///< c_c [N s/m]: on the normal approach speed (about critical)
    Real contact_friction = 0.05;  ///< mu_t [N s/m]: on the tangential speed
    Real stickiness = 10;          ///< sigma_s [m/s^2]: glue per unit mass (> g sticks to ceilings)
    Real cfl = 0.2;                ///< largest move per step / d0 [-]
    std::vector<ViscousSource> sources;
};

/// One first contact of a particle with an obstacle (the paper's collision history).
struct ContactEvent {
    Real time = 0;
    std::uint32_t particle = 0;
    std::int32_t obstacle = -1;
    Vec3 point = Vec3::Zero();  ///< the closest obstacle point at contact
};

class ViscousKim2000 {
  public:
    struct State {
        ParticleSet particles;  ///< v [m/s], phase, stuck (0/1), contacts (count)
        std::vector<ContactEvent> history;
        Real time = 0;
    };

    ViscousKim2000(ViscousParams params, const SceneContext& context);
    static ViscousParams read_params(JsonReader& block);

    void init(State& s) const;
    Real max_stable_dt(const State& s) const;
    void step(State& s, Real dt);
    ParticleSet frame(const State& s) const;
    /// Mass and kinetic energy of the liquid, and how many particles stick.
    Json stats(const State& s) const;
    std::vector<std::string> phase_names() const { return phases_; }
    void save(const State& s, std::ostream& out) const;
    State load(std::istream& in) const;
    const StageTimers& timers() const { return timers_; }

    Real particle_mass() const { return mass_; }
    /// phi(d) of §3.1: > 0 repulsive, 0 at and beyond the cut-off.
    Real pair_force(Real d) const;
    /// w(d) = (1 - d^2/d_c^2)^3, the density and friction weight.
    Real weight(Real d) const;
    Real reference_density() const { return rho_ref_; }
    /// d_rest / d0 of the shifted potential (1.155 at d_c = 2 d0).
    Real rest_ratio() const { return rest_ratio_; }

  private:
    Real pair_force_squared(Real d2) const;  ///< phi of the distance squared (no root)
    Real weight_squared(Real d2) const;
    void forces(const State& s);
    void contacts(State& s);

    ViscousParams params_;
    SceneContext context_;
    std::vector<std::string> phases_;
    std::vector<Real> stickiness_;  ///< per phase
    Real mass_ = 0, A_ = 0, B_ = 0, shift_ = 0, dc_ = 0, rho_ref_ = 1, rest_ratio_ = 1;
    NeighborGrid grid_;
    std::vector<Real> density_;
    std::vector<Vec3> pull_;                 ///< every force but contact and glue, per particle [N]
    std::vector<ContactEvent> events_;       ///< this step's first contacts, by particle
    std::vector<std::uint8_t> new_contact_;  ///< 1 where events_ holds one
    StageTimers timers_;
};

}  // namespace tide::solvers
