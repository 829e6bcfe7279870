#pragma once
/// The solver side of the pipeline: a Simulation is a solver and its state behind one
/// interface, made by name from the scene's `simulate` block. Substepping a frame happens
/// once, in the driver (pipelines/simulate_stage), never inside a solver.
#include <filesystem>
#include <functional>
#include <istream>
#include <limits>
#include <memory>
#include <ostream>
#include <string>
#include <vector>

#include "core/json_reader.h"
#include "core/mesh.h"
#include "core/obstacles.h"
#include "core/particles.h"
#include "core/timer.h"

namespace tide::solvers {

/// What every solver sees of the scene besides its own block.
struct SceneContext {
    Aabb domain;                ///< simulation bounds [m]; particles leaving it are an error
    Vec3 gravity{0, -9.81, 0};  ///< [m/s^2]
    const ObstacleSet* obstacles = nullptr;
    std::filesystem::path scene_dir;
    /// Watchdog: a speed beyond this [m/s] stops the run as blowing up.
    Real max_speed = std::numeric_limits<Real>::infinity();
    /// Memory a solver may plan for [bytes]; a scene estimated beyond it is refused before
    /// anything is allocated. 0 = no limit.
    double memory_budget = 0;
};

/// Throws ConfigError when `bytes` exceeds the context's budget, with the estimate and what
/// it is made of.
void check_memory_budget(const SceneContext& context, const std::string& solver, double bytes,
                         const std::string& breakdown);
/// Before a lattice of `spacing` is laid over `size` (particle starts, solid nodes): refuses
/// it, with the estimate, when its points at `bytes_per_point` exceed the budget or are too
/// many to index, so a spacing typed a thousand times too small is one clear error.
void check_lattice_budget(const SceneContext& context, const std::string& solver, const Vec3& size,
                          Real spacing, double bytes_per_point);

class Simulation {
  public:
    virtual ~Simulation() = default;

    /// Largest time step [s] the solver is stable at in the current state.
    virtual Real max_stable_dt() const = 0;
    /// Advances by dt [s]. Throws NumericalError naming the element when values go bad.
    virtual void step(Real dt) = 0;
    /// Simulated time [s].
    virtual Real time() const = 0;

    /// Particles of the current state for the frame file: attributes v (velocity), radius
    /// and phase (index into phase_names()).
    virtual ParticleSet frame_particles() const = 0;
    virtual std::vector<std::string> phase_names() const = 0;
    /// Solids (their nodes are the particles of phase phase_names().size() + index) and
    /// their surface meshes in the current state, one per name.
    virtual std::vector<std::string> solid_names() const = 0;
    virtual std::vector<TriangleMesh> solid_meshes() const = 0;

    /// The whole state, exactly: resuming from it reproduces an uninterrupted run bit for bit.
    virtual void save_state(std::ostream& out) const = 0;
    virtual void load_state(std::istream& in) = 0;

    /// Seconds per named stage of step(), for reports and benchmarks.
    virtual const StageTimers& timers() const = 0;
    /// What a technical director checks per frame, as far as the solver knows it: liquid
    /// mass [kg] or volume [m^3], kinetic energy [J], solver iterations of the last step.
    virtual Json frame_stats() const = 0;
};

/// A solver class with Params, State, init(state), max_stable_dt(state), step(state, dt),
/// save(state, writer), load(reader) -> State and frame(state) as a Simulation.
template <class Solver>
class SolverSimulation final : public Simulation {
  public:
    explicit SolverSimulation(Solver solver) : solver_(std::move(solver)) { solver_.init(state_); }

    Real max_stable_dt() const override { return solver_.max_stable_dt(state_); }
    void step(Real dt) override { solver_.step(state_, dt); }
    Real time() const override { return state_.time; }
    ParticleSet frame_particles() const override { return solver_.frame(state_); }
    std::vector<std::string> phase_names() const override { return solver_.phase_names(); }
    std::vector<std::string> solid_names() const override {
        if constexpr (requires { solver_.solid_names(); })
            return solver_.solid_names();
        else
            return {};
    }
    std::vector<TriangleMesh> solid_meshes() const override {
        if constexpr (requires { solver_.solid_meshes(state_); })
            return solver_.solid_meshes(state_);
        else
            return {};
    }
    void save_state(std::ostream& out) const override { solver_.save(state_, out); }
    void load_state(std::istream& in) override { state_ = solver_.load(in); }
    const StageTimers& timers() const override { return solver_.timers(); }
    Json frame_stats() const override {
        if constexpr (requires { solver_.stats(state_); })
            return solver_.stats(state_);
        else
            return Json::object();
    }

    const typename Solver::State& state() const { return state_; }

  private:
    Solver solver_;
    typename Solver::State state_;
};

struct SolverInfo {
    std::string name;
    std::string description;
    std::function<std::unique_ptr<Simulation>(JsonReader& block, const SceneContext& context)> make;
    /// Reads the block strictly without setting anything up.
    std::function<void(JsonReader& block)> read_params;
};

/// Every solver this build has, by name.
const std::vector<SolverInfo>& solver_registry();
std::vector<std::string> solver_names();

/// Reads `solver` from the block, then the solver's own parameters (strictly: unknown keys
/// throw ConfigError), and initialises its state.
std::unique_ptr<Simulation> make_simulation(JsonReader& block, const SceneContext& context);
/// Reads a `simulate` block strictly (every key, default and range) without making anything:
/// what a scene's parameters are before they are final.
void read_simulation_params(JsonReader& block);

}  // namespace tide::solvers
