#include "solvers/dem/dem_spheres.h"
#include "solvers/mac_liquid/mac_liquid.h"
#include "solvers/simulation.h"

namespace tide::solvers {

const std::vector<SolverInfo>& solver_registry() {
    static const std::vector<SolverInfo> registry = {
        {"dem_spheres",
         "soft-sphere discrete elements (Cundall & Strack 1979): balls of particles that fall, "
         "collide and pile up",
         [](JsonReader& block, const SceneContext& context) -> std::unique_ptr<Simulation> {
             return std::make_unique<SolverSimulation<DemSpheres>>(
                 DemSpheres(DemSpheres::read_params(block), context));
         }},
        {"mac_liquid_genevaux2003",
         "Eulerian MAC-grid liquid with markers (Genevaux, Habibi & Dischler 2003): "
         "semi-Lagrangian advection, MIC(0)-PCG pressure projection with a free surface",
         [](JsonReader& block, const SceneContext& context) -> std::unique_ptr<Simulation> {
             return std::make_unique<SolverSimulation<MacLiquid>>(
                 MacLiquid(MacLiquid::read_params(block), context));
         }},
    };
    return registry;
}

std::vector<std::string> solver_names() {
    std::vector<std::string> names;
    for (const auto& s : solver_registry()) names.push_back(s.name);
    return names;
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
