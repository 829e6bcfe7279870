#pragma once
/// Spring-mass solids of Genevaux, Habibi & Dischler 2003 (§2.2, PHYSICS.md §1.5): nodes on
/// a cubic lattice joined by visco-elastic springs to their 26 lattice neighbours (structural,
/// shear and volume springs), gravity, contact with the obstacles, the domain walls and the
/// other solids (every node against every other solid's closed surface; optionally a solid
/// against itself), and
/// symplectic Euler sub-cycled at the network's own stable step, so a stiff, nearly rigid
/// body is as stable as a rubbery one. Each solid carries a surface mesh embedded in its
/// lattice (affine-exact weights) that follows the nodes, for rendering.
///
/// @see Genevaux, Habibi, Dischler, Simulating fluid-solid interaction, GI 2003
#include <memory>
#include <string>
#include <vector>

#include "core/json_reader.h"
#include "core/mesh.h"
#include "core/obstacles.h"
#include "solvers/simulation.h"

namespace tide::solvers {

/// One solid of a scene: its shape, its lattice and its material.
struct SolidSpec {
    std::string name = "solid";  ///< file stem and material name
    std::string shape = "ball";  ///< ball (center, radius), box (min, max), mesh (file)
    Vec3 center{0.5, 0.5, 0.5};
    Real radius = 0.1;
    Vec3 min{0.4, 0.4, 0.4}, max{0.6, 0.6, 0.6};
    std::shared_ptr<const MeshObstacle> mesh;
    Real spacing = 0.02;           ///< s [m], lattice spacing of the nodes
    Real density = 500;            ///< rho_s [kg/m^3]
    Real youngs_modulus = 2e4;     ///< E [Pa]; springs k = E s / 2.7
    Real spring_stiffness = 0;     ///< k [N/m]; overrides youngs_modulus when > 0
    Real damping_ratio = 0.1;      ///< zeta of a spring between two nodes [-]
    Real spring_damping = -1;      ///< lambda [N s/m]; overrides damping_ratio when >= 0
    Vec3 velocity = Vec3::Zero();  ///< initial [m/s]
    ContactParams contact;         ///< with obstacles, walls and the other solids
    bool self_contact = false;     ///< nodes far apart in the lattice repel when they meet

    /// Inside the solid's rest shape.
    bool contains(const Vec3& p) const;
    Real volume() const;
};

struct SpringMassParams {
    std::vector<SolidSpec> solids;
};

class SpringMass {
  public:
    struct State {
        std::vector<Vec3> x, v;  ///< node positions [m] and velocities [m/s]
        Real time = 0;
        /// Per solid, its surface's vertices where contact last fitted its hierarchy (a
        /// part of the state: the queries between two fits depend on it).
        std::vector<std::vector<Vec3>> fitted;
    };
    struct Spring {
        std::uint32_t i, j;
        Real rest, k, damping;
    };

    SpringMass(SpringMassParams params, const SceneContext& context);
    static SpringMassParams read_params(JsonReader& block);
    /// The `solids` list of a block (shared with the coupled solver).
    static std::vector<SolidSpec> read_solids(JsonReader& block);

    void init(State& s) const;
    Real max_stable_dt(const State& s) const;
    /// Advances by dt in substeps() symplectic Euler substeps, without external forces.
    void step(State& s, Real dt);
    /// One symplectic Euler substep of h with per-node external forces [N] (may be null).
    void substep(State& s, Real h, const std::vector<Vec3>* external);
    /// Substeps of dt that keep symplectic Euler within its stability bound with margin:
    /// h <= 0.5 / omega_max (Gershgorin: omega_max^2 <= 2 sum k / m at a node) and
    /// h <= m / sum(lambda), plus `extra_omega` (a coupling spring's) in the first bound.
    int substeps(Real dt, Real extra_omega = 0) const;

    ParticleSet frame(const State& s) const;
    /// Mass and kinetic energy of the solids' nodes.
    Json stats(const State& s) const;
    std::vector<std::string> phase_names() const { return {}; }
    std::vector<std::string> solid_names() const;
    std::vector<TriangleMesh> solid_meshes(const State& s) const;
    void save(const State& s, std::ostream& out) const;
    State load(std::istream& in) const;
    const StageTimers& timers() const { return timers_; }

    std::size_t node_count() const { return mass_.size(); }
    const std::vector<Real>& masses() const { return mass_; }
    const std::vector<Spring>& springs() const { return springs_; }
    /// Solid index of each node.
    const std::vector<std::uint32_t>& solid_of() const { return solid_of_; }
    const SpringMassParams& params() const { return params_; }
    /// Spring forces on every node [N] (no gravity, no contact).
    void spring_forces(const State& s, std::vector<Vec3>& f) const;
    /// Kinetic + gravitational + elastic energy [J].
    double energy(const State& s) const;
    /// The contact forces between solids and within a self-contacting one [N], added to f
    /// (equal and opposite: they sum to zero), for a substep of h.
    void contact_forces(State& s, Real h, std::vector<Vec3>& f);

  private:
    void build_solid(std::size_t index);
    void contact(State& s) const;
    /// Refits solid b's surface to the nodes' positions and velocities.
    void pose_surface(State& s, std::size_t b);
    struct Touch;
    /// Solid b's nodes touching each other (self_contact).
    void self_touches(const State& s, std::size_t b, std::vector<Touch>& out) const;
    void apply_touches(const std::vector<Touch>& touches, Real h, std::vector<Vec3>& f) const;

    SpringMassParams params_;
    SceneContext context_;
    std::vector<Vec3> rest_;  ///< node positions at t = 0
    std::vector<Real> mass_;
    std::vector<std::uint32_t> solid_of_;
    std::vector<Spring> springs_;
    /// Per node: sum of the stiffness and of the damping of its springs.
    std::vector<Real> node_k_, node_damping_;
    /// Surface mesh per solid, with each vertex's 4 nodes and affine weights, and the rest
    /// offset the weights leave: a vertex is at sum_q w_q x_q + offset.
    struct Embedding {
        TriangleMesh rest;
        std::vector<std::array<std::uint32_t, 4>> nodes;
        std::vector<std::array<Real, 4>> weights;
        std::vector<Vec3> offset;
        /// The vertices at rest.
        std::vector<Vec3> rest_vertices() const {
            std::vector<Vec3> out;
            for (const Vec3f& p : rest.positions) out.push_back(p.cast<Real>());
            return out;
        }
        /// Vertex v carried by node values x (positions; velocities with `offset` false).
        Vec3 carried(std::size_t v, const std::vector<Vec3>& x, bool offset = true) const {
            Vec3 p = offset ? this->offset[v] : Vec3(Vec3::Zero());
            for (int q = 0; q < 4; ++q) p += weights[v][q] * x[nodes[v][q]];
            return p;
        }
    };
    std::vector<Embedding> surfaces_;
    /// Per solid: its first node (and the node count at the end), its mass [kg], its
    /// surface as a closed mesh for contact (fitted to hull_fit_) with its vertices'
    /// positions and velocities now, and a node's contact stiffness [N/m].
    std::vector<std::size_t> first_node_;
    std::vector<Real> body_mass_;
    std::vector<std::unique_ptr<MeshObstacle>> hulls_;
    std::vector<std::vector<Vec3>> vertex_position_, vertex_velocity_, hull_fit_;
    std::vector<Real> contact_k_;
    Real stiffest_contact_ = 0;
    bool contacts_ = false;
    StageTimers timers_;
};

}  // namespace tide::solvers
