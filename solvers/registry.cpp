#include <cstdio>

#include "solvers/dem/dem_spheres.h"
#include "solvers/genevaux2003/coupled.h"
#include "solvers/mac_liquid/mac_liquid.h"
#include "solvers/simulation.h"
#include "solvers/sph/sph_mao2006.h"
#include "solvers/spring_mass/spring_mass.h"
#include "solvers/viscous/viscous_kim2000.h"

namespace tide::solvers {

namespace {

/// A registry entry for a solver class with read_params(block) and a (params, context)
/// constructor.
template <class Solver>
SolverInfo entry(std::string name, std::string description) {
    return {std::move(name), std::move(description),
            [](JsonReader& block, const SceneContext& context) -> std::unique_ptr<Simulation> {
                return std::make_unique<SolverSimulation<Solver>>(
                    Solver(Solver::read_params(block), context));
            },
            [](JsonReader& block) { (void)Solver::read_params(block); }};
}

}  // namespace

const std::vector<SolverInfo>& solver_registry() {
    static const std::vector<SolverInfo> registry = {
        entry<DemSpheres>("dem_spheres",
                          "soft-sphere discrete elements (Cundall & Strack 1979): balls of "
                          "particles that fall, collide and pile up"),
        entry<MacLiquid>("mac_liquid_genevaux2003",
                         "Eulerian MAC-grid liquid with markers (Genevaux, Habibi & Dischler "
                         "2003): semi-Lagrangian advection, MIC(0)-PCG pressure projection with "
                         "a free surface"),
        entry<SpringMass>("spring_mass",
                          "spring-mass solids on a cubic lattice (Genevaux et al. 2003, §2.2): "
                          "balls, boxes and meshes that fall, bounce and deform"),
        entry<Genevaux2003>("genevaux2003",
                            "the MAC liquid two-way coupled to spring-mass solids by the "
                            "marker-node force (Genevaux, Habibi & Dischler 2003): balls that "
                            "splash, float and bob, cubes pushed by jets"),
        entry<SphMao2006>("sph_mao2006",
                          "SPH viscoelastic fluids that collide without mixing (Mao & Yang "
                          "2006): convex-hull detection, virtual-particle response, projection"),
        entry<ViscousKim2000>("viscous_kim2000",
                              "highly viscous, sticky liquid as a particle system (Kim 2000): "
                              "attraction-repulsion, density-dependent friction, stickiness with "
                              "a collision history; an implicit surface ray traced at render"),
    };
    return registry;
}

void check_memory_budget(const SceneContext& context, const std::string& solver, double bytes,
                         const std::string& breakdown) {
    if (!(context.memory_budget > 0) || bytes <= context.memory_budget) return;
    auto size = [](double b) {
        char text[32];
        if (b >= 1024.0 * 1024 * 1024)
            std::snprintf(text, sizeof text, "%.1f GiB", b / (1024.0 * 1024 * 1024));
        else
            std::snprintf(text, sizeof text, "%.1f MiB", b / (1024.0 * 1024));
        return std::string(text);
    };
    throw ConfigError(solver + ": the scene needs about " + size(bytes) + " (" + breakdown +
                      "), beyond the memory budget of " + size(context.memory_budget) +
                      "; coarsen it or raise limits.memory_gb");
}

void check_lattice_budget(const SceneContext& context, const std::string& solver, const Vec3& size,
                          Real spacing, double bytes_per_point) {
    if (!(spacing > 0)) throw ConfigError(solver + ": the lattice spacing must be positive");
    double points = 1;
    for (int a = 0; a < 3; ++a) points *= std::max(0.0, double(size[a] / spacing)) + 2;
    if (!(points < 2e9))
        throw ConfigError(solver + ": a lattice of spacing " + std::to_string(double(spacing)) +
                          " m over the sources has about " + std::to_string(points) +
                          " points, beyond what tide can index; raise the spacing");
    check_memory_budget(context, solver, points * bytes_per_point,
                        std::to_string(long(points)) + " lattice points at most");
}

std::vector<std::string> solver_names() {
    std::vector<std::string> names;
    for (const auto& s : solver_registry()) names.push_back(s.name);
    return names;
}

void read_simulation_params(JsonReader& block) {
    std::string name = solver_names().front();
    block.read_choice("solver", name, solver_names(), "simulation method");
    for (const auto& s : solver_registry())
        if (s.name == name) s.read_params(block);
    block.finish();
}

std::unique_ptr<Simulation> make_simulation(JsonReader& block, const SceneContext& context) {
    std::string name = solver_names().front();
    block.read_choice("solver", name, solver_names(), "simulation method");
    for (const auto& s : solver_registry())
        if (s.name == name) {
            auto simulation = s.make(block, context);
            block.finish();
            return simulation;
        }
    block.fail("solver", "unknown solver");  // unreachable: read_choice validated the name
}

}  // namespace tide::solvers
