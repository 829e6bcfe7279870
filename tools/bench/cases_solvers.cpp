// Solver benchmarks on the fixed `db` dam break (BENCHMARKS.md): a closed 4 x 3 x 1.5 m tank,
// a 1 m^3 block of water in one corner, gravity, 128 x 96 x 48 cells (dx = 3.125 cm) with 8
// markers per liquid cell; --size 64 is the 64 x 48 x 24 small size.
#include <filesystem>
#include <random>

#include "core/timer.h"
#include "pipelines/scene.h"
#include "pipelines/shot.h"
#include "solvers/mac_liquid/mac_liquid.h"
#include "solvers/sph/sph_mao2006.h"
#include "solvers/viscous/viscous_kim2000.h"
#include "tools/bench/bench.h"

namespace tide::bench {
namespace {

using solvers::MacLiquid;

struct DamBreak {
    solvers::SceneContext context;
    solvers::MacLiquidParams params;
    long nx = 128;

    explicit DamBreak(const Args& args, Real cfl = 5) {
        nx = args.size > 0 ? args.size : 128;
        if (nx != 64 && nx != 128 && nx != 256)
            throw ConfigError("the db workload has --size 64, 128 or 256");
        context.domain = {Vec3::Zero(), Vec3(4, 3, 1.5)};
        params.cell_size = Real(4) / Real(nx);
        params.markers_per_cell = 8;
        params.cfl = cfl;
        Region block;
        block.min = Vec3::Zero();
        block.max = Vec3(1, 1, 1);
        params.liquid = {block};
        if (!args.preconditioner.empty())
            params.preconditioner = args.preconditioner == "mic0"
                                        ? solvers::Preconditioner::mic0
                                        : solvers::Preconditioner::multigrid;
    }
    double cells() const { return double(nx) * double(nx * 3 / 4) * double(nx * 3 / 8); }
};

/// Advances to `until` [s] with the solver's own adaptive substeps; returns the substeps.
long run_until(MacLiquid& solver, MacLiquid::State& s, Real until, long& pcg_iterations) {
    long substeps = 0;
    while (s.time < until - Real(1e-9)) {
        const Real dt = std::min(solver.max_stable_dt(s), until - s.time);
        solver.step(s, dt);
        pcg_iterations += solver.last_pcg().iterations;
        ++substeps;
    }
    return substeps;
}

}  // namespace

Result bench_mac_step(const Args& args) {
    DamBreak db(args);
    MacLiquid solver(db.params, db.context);
    MacLiquid::State s;
    solver.init(s);
    const std::size_t markers = s.markers.size();
    long pcg = 0;
    Timer timer;
    const long substeps = run_until(solver, s, 1, pcg);
    const double wall = timer.seconds();
    Result r{"mac_step", db.nx, wall, db.cells() * double(substeps) / wall, "cell-steps/s", {}};
    r.extra = {{"cells", db.cells()},
               {"markers", double(markers)},
               {"substeps", double(substeps)},
               {"cfl", double(db.params.cfl)},
               {"wall_s_per_simulated_s", wall},
               {"mean_pcg_iterations", double(pcg) / double(substeps)}};
    for (const auto& [phase, entry] : solver.timers().entries())
        r.extra["phase_s_" + phase] = entry.seconds;
    return r;
}

Result bench_mac_pressure(const Args& args) {
    // The state at t = 0.25 s (the front half-way along the floor), solved repeatedly.
    DamBreak db(args);
    MacLiquid solver(db.params, db.context);
    MacLiquid::State s;
    solver.init(s);
    long pcg = 0;
    run_until(solver, s, Real(0.25), pcg);
    solver.label_cells(s);
    const Real dt = solver.max_stable_dt(s);
    solver.advect_velocity(s, dt);
    solver.add_forces(s, dt);
    solver.enforce_solid_faces(s);
    const MacLiquid::State before = s;
    const int solves = 5;
    Timer timer;
    for (int n = 0; n < solves; ++n) {
        s = before;
        solver.project_pressure(s, dt);
    }
    const double per_solve = timer.seconds() / solves;
    std::size_t fluid = 0;
    for (auto l : s.labels) fluid += l == MacLiquid::kFluid;
    return {"mac_pressure",
            db.nx,
            per_solve,
            double(fluid) / per_solve,
            "unknowns/s",
            {{"unknowns", double(fluid)},
             {"pcg_iterations", double(solver.last_pcg().iterations)},
             {"relative_residual", solver.last_pcg().residual / solver.last_pcg().rhs},
             {"seconds_per_solve", per_solve}}};
}

}  // namespace tide::bench

namespace tide::bench {

namespace {

/// A genevaux2003 preset at its own resolution, `simulated` seconds from its start.
Result coupled_preset(const char* case_name, const char* preset, double simulated) {
    pipelines::Shot shot(
        pipelines::load_scene(preset),
        std::filesystem::temp_directory_path() / ("tide_bench_" + std::string(case_name)));
    auto sim = shot.make_simulation();
    const Real dt_max = shot.scene().time.dt_max;
    long steps = 0;
    Timer timer;
    while (sim->time() < Real(simulated) - Real(1e-9)) {
        sim->step(std::min({sim->max_stable_dt(), dt_max, Real(simulated) - sim->time()}));
        ++steps;
    }
    const double wall = timer.seconds();
    const auto& t = sim->timers();
    const double total = t.total();
    auto share = [&](const char* name) { return t.seconds(name) / total; };
    return {case_name,
            long(simulated * 1000),
            wall,
            double(steps) / wall,
            "steps/s",
            {{"steps", double(steps)},
             {"simulated_s", simulated},
             {"wall_s_per_simulated_s", wall / simulated},
             {"coupling_share", share("coupling")},
             {"solids_share", share("solids")},
             {"contact_share", share("contact")},
             {"pressure_share", share("project_pressure")},
             {"markers_share", share("advect_markers")}}};
}

}  // namespace

Result bench_coupled_step(const Args& args) {
    // The ball_in_tank preset: 0.6 s from the drop, through the impact.
    return coupled_preset("coupled_step", "ball_in_tank",
                          args.size > 0 ? double(args.size) / 1000 : 0.6);
}

Result bench_contact(const Args& args) {
    // The balls_in_tank preset: five balls dropped together, 1 s (they meet in the air and
    // in the water), the contact share of the step.
    return coupled_preset("contact", "balls_in_tank",
                          args.size > 0 ? double(args.size) / 1000 : 1.0);
}

}  // namespace tide::bench

namespace tide::bench {

Result bench_sph_step(const Args& args) {
    // The db64k dam break (BENCHMARKS.md): a closed 4 x 3 x 1.5 m tank, a 1 m^3 block of water
    // in one corner on a lattice of 2.5 cm (64k particles; --size resamples the block), one
    // Newtonian fluid of viscosity 0.01 Pa s, 1 s simulated.
    const double n = args.size > 0 ? double(args.size) : 64000.0;
    solvers::SceneContext context;
    context.domain = {Vec3::Zero(), Vec3(4, 3, 1.5)};
    solvers::SphParams p;
    p.spacing = Real(1 / std::cbrt(n));
    p.sound_speed = 45;  // 10 x the front speed sqrt(2 g H)
    p.support = 2;       // 2 spacings, as SPlisHSPlasH (4 particle radii): about 33 neighbours
    if (args.pressure == "dfsph") p.pressure = solvers::PressureSolver::dfsph;
    p.divergence_solve = args.divergence;
    if (args.density_tolerance >= 0) p.density_tolerance = Real(args.density_tolerance);
    if (args.peak_density_tolerance >= 0)
        p.peak_density_tolerance = Real(args.peak_density_tolerance);
    if (args.divergence_tolerance >= 0) p.divergence_tolerance = Real(args.divergence_tolerance);
    if (args.flow_cfl >= 0) p.flow_cfl = Real(args.flow_cfl);
    solvers::SphFluid water;
    water.name = "water";
    water.viscosity = 0.01;
    // --fluids k: k slabs side by side along x, each its own fluid (the collision model
    // between them runs where they touch).
    for (int f = 0; f < args.fluids; ++f) {
        Region block;
        block.min = Vec3(Real(f) / Real(args.fluids), 0, 0);
        block.max = Vec3(Real(f + 1) / Real(args.fluids), 1, 1);
        water.name = "water" + std::to_string(f + 1);
        water.regions = {block};
        p.fluids.push_back(water);
    }
    solvers::SphMao2006 sph(p, context);
    solvers::SphMao2006::State s;
    sph.init(s);
    const double particles = double(s.x.size());
    long steps = 0;
    double compression = 0, worst = 0;  // mean over the steps of the mean; the largest
    Timer timer;
    const Real duration = args.seconds > 0 ? Real(args.seconds) : Real(1);
    while (s.time < duration) {
        // At most 5 ms, the cap a scene's time.dt_max would set (dfsph starts at rest).
        sph.step(s, std::min({sph.max_stable_dt(s), Real(0.005), duration - s.time + Real(1e-9)}));
        ++steps;
        compression += sph.mean_compression();
        worst = std::max(worst, sph.max_compression());
    }
    const double wall = timer.seconds();
    const auto& t = sph.timers();
    auto seconds = [&](const char* name) { return t.seconds(name); };
    return {"sph_step",
            long(particles),
            wall,
            particles * double(steps) / wall,
            "particle-steps/s",
            {{"particles", particles},
             {"steps", double(steps)},
             {"halved_steps", double(sph.halved_steps())},
             {"mean_dt", double(duration) / double(steps)},
             {"simulated_s", double(duration)},
             {"mean_pressure_iterations", double(sph.pressure_iterations()) / double(steps)},
             {"mean_divergence_iterations", double(sph.divergence_iterations()) / double(steps)},
             {"mean_compression", compression / double(steps)},
             {"max_compression", worst},
             {"pressure_share", seconds("pressure") / wall},
             {"wall_s_per_simulated_s", wall / double(duration)},
             {"neighbors_share", seconds("neighbors") / wall},
             {"collision_share", seconds("collision") / wall}}};
}

Result bench_moving_obstacle(const Args& args) {
    // The cost of meeting a moving obstacle: the same steps with a paddle (a 0.1 m plate
    // across the tank, in the dam break's path) that sweeps +-0.3 m at 0.5 Hz, against the
    // same paddle at rest. Each solver takes fixed steps from the same start, so the two runs
    // do the same work but for the motion: the MAC liquid on the db dam break at --size 64
    // (100 steps of 10 ms), SPH (state equation) on a 16k-particle dam break in the same tank
    // (1000 steps of 0.5 ms); both fronts reach the paddle. Each pair runs twice, interleaved,
    // and the faster run of each counts. overhead = moving / static wall time.
    auto paddle = [](bool moving) {
        auto plate =
            std::make_unique<BoxObstacle>("paddle", Vec3(1.95, 0.2, 0.1), Vec3(2.05, 2.5, 1.4));
        ObstacleSet set;
        if (!moving) {
            set.add(std::move(plate));
            return set;
        }
        set.add(std::make_unique<MovingObstacle>(
            std::move(plate),
            Motion({{0, Vec3::Zero(), Vec3::Zero(), 1},
                    {0.5, Vec3(0.3, 0, 0), Vec3::Zero(), 1},
                    {1.5, Vec3(-0.3, 0, 0), Vec3::Zero(), 1},
                    {2, Vec3::Zero(), Vec3::Zero(), 1}},
                   Motion::Interpolation::smooth, Motion::Extrapolation::cycle, Vec3::Zero())));
        return set;
    };
    // The moving run's pose of the paddle (MacLiquid's "moving_obstacles" phase) [s].
    double mac_pose = 1e30;
    auto mac_seconds = [&](bool moving) {
        Args small = args;
        small.size = 64;
        DamBreak db(small);
        ObstacleSet obstacles = paddle(moving);
        db.context.obstacles = &obstacles;
        MacLiquid solver(db.params, db.context);
        MacLiquid::State s;
        solver.init(s);
        Timer timer;
        for (int step = 0; step < 100; ++step) {
            obstacles.set_time(s.time);
            solver.step(s, Real(0.01));
        }
        if (moving) mac_pose = std::min(mac_pose, solver.timers().seconds("moving_obstacles"));
        return timer.seconds();
    };
    auto sph_seconds = [&](bool moving) {
        solvers::SceneContext context;
        context.domain = {Vec3::Zero(), Vec3(4, 3, 1.5)};
        ObstacleSet obstacles = paddle(moving);
        context.obstacles = &obstacles;
        solvers::SphParams p;
        p.spacing = Real(1 / std::cbrt(16000.0));
        p.sound_speed = 45;
        p.support = 2;
        solvers::SphFluid water;
        water.name = "water";
        water.viscosity = 0.01;
        Region block;
        block.min = Vec3::Zero();
        block.max = Vec3(1, 1, 1);
        water.regions = {block};
        p.fluids = {water};
        solvers::SphMao2006 sph(p, context);
        solvers::SphMao2006::State s;
        sph.init(s);
        Timer timer;
        for (int step = 0; step < 1000; ++step) {
            obstacles.set_time(s.time);
            sph.step(s, Real(5e-4));
        }
        return timer.seconds();
    };
    double mac_static = 1e30, mac_moving = 1e30, sph_static = 1e30, sph_moving = 1e30;
    Timer total;
    for (int round = 0; round < 2; ++round) {
        mac_static = std::min(mac_static, mac_seconds(false));
        mac_moving = std::min(mac_moving, mac_seconds(true));
        sph_static = std::min(sph_static, sph_seconds(false));
        sph_moving = std::min(sph_moving, sph_seconds(true));
    }
    const double wall = total.seconds();
    return {"moving_obstacle",
            64,
            wall,
            (100.0 + 1000.0) * 4 / wall,
            "steps/s",
            {{"mac_static_s", mac_static},
             {"mac_moving_s", mac_moving},
             {"mac_overhead", mac_moving / mac_static},
             {"mac_pose_s", mac_pose},
             {"sph_static_s", sph_static},
             {"sph_moving_s", sph_moving},
             {"sph_overhead", sph_moving / sph_static},
             {"overhead", std::max(mac_moving / mac_static, sph_moving / sph_static)}}};
}

Result bench_viscous_step(const Args& args) {
    // A blob of honey (viscous_drip's parameters) dropped 5 cm onto a floor, 0.25 s through
    // the impact; --size sets the particle count (1000, 10000, 100000).
    const double n = args.size > 0 ? double(args.size) : 10000.0;
    ObstacleSet floor;
    floor.add(std::make_unique<PlaneObstacle>("floor", Vec3::Zero(), Vec3::UnitY()));
    solvers::SceneContext context;
    context.domain = {Vec3(-2, -0.1, -2), Vec3(2, 2, 2)};
    context.obstacles = &floor;
    solvers::ViscousParams p;
    p.pair_stiffness = 60;
    p.friction = 0.2;
    p.stickiness = 6;
    const Real radius = Real(std::cbrt(3 * n / (4 * M_PI))) * p.spacing;  // n lattice points
    solvers::ViscousSource blob;
    blob.region.shape = "sphere";
    blob.region.center = Vec3(0, radius + 0.05, 0);
    blob.region.radius = radius;
    p.sources = {blob};
    solvers::ViscousKim2000 solver(p, context);
    solvers::ViscousKim2000::State s;
    solver.init(s);
    const double particles = double(s.particles.size());
    long steps = 0;
    Timer timer;
    while (s.time < 0.25) {
        solver.step(s, solver.max_stable_dt(s));
        ++steps;
    }
    const double wall = timer.seconds();
    const auto& t = solver.timers();
    auto seconds = [&](const char* name) { return t.seconds(name); };
    return {"viscous_step",
            long(particles),
            wall,
            particles * double(steps) / wall,
            "particle-steps/s",
            {{"particles", particles},
             {"steps", double(steps)},
             {"mean_dt", 0.25 / double(steps)},
             {"neighbors_share", seconds("neighbors") / wall},
             {"contacts_share", seconds("contacts") / wall}}};
}

}  // namespace tide::bench

namespace tide::bench {

Result bench_hull(const Args& args) {
    // The collision test's convex hulls (Mao & Yang 2006 §2.4): microseconds per hull of
    // --size points uniform in a ball (default 20), SmallHull against CGAL, one thread.
    const int n =
        args.size > 0 ? int(std::min<long>(args.size, solvers::SmallHull::kMaxPoints)) : 20;
    std::mt19937 rng(11);
    std::uniform_real_distribution<Real> u(-1, 1);
    const int sets = 2000;
    std::vector<Vec3> points;
    while (points.size() < std::size_t(sets * n)) {
        const Vec3 p(u(rng), u(rng), u(rng));
        if (p.squaredNorm() <= 1) points.push_back(p);
    }
    auto time_per_hull = [&](auto&& build, int repeats) {
        Timer timer;
        int faces = 0;
        for (int r = 0; r < repeats; ++r)
            for (int k = 0; k < sets; ++k) {
                solvers::SmallHull hull;
                if (build(points.data() + std::size_t(k) * std::size_t(n), hull))
                    faces += hull.face_count();
            }
        if (faces == 0) throw Error("hull benchmark: no hull was built");
        return timer.seconds() / double(repeats * sets) * 1e6;
    };
    const double small =
        time_per_hull([&](const Vec3* p, solvers::SmallHull& h) { return h.build(p, n); }, 20);
    const double cgal = time_per_hull(
        [&](const Vec3* p, solvers::SmallHull& h) { return solvers::cgal_hull(p, n, h); }, 1);
    return {"hull",
            n,
            small * 1e-6 * sets,
            1e6 / small,
            "hulls/s",
            {{"points", double(n)},
             {"small_us", small},
             {"cgal_us", cgal},
             {"cgal_over_small", cgal / small}}};
}

}  // namespace tide::bench

namespace tide::bench {

Result bench_egg_floor(const Args& args) {
    // The egg_floor preset (Mao & Yang 2006 Fig. 9(a), 3000 particles): motion seconds per
    // frame over --size frames (default 30) from the drop, next to the paper's 5.7 s on a
    // 3 GHz Pentium (Table 1; surfaces and rendering excluded, as there).
    const int frames = args.size > 0 ? int(args.size) : 30;
    pipelines::Shot shot(pipelines::load_scene("egg_floor"),
                         std::filesystem::temp_directory_path() / "tide_bench_egg_floor");
    auto sim = shot.make_simulation();
    const Real frame_dt = 1 / shot.scene().time.fps, dt_max = shot.scene().time.dt_max;
    long steps = 0;
    Timer timer;
    for (int f = 0; f < frames; ++f) {
        const Real end = Real(f + 1) * frame_dt;
        while (sim->time() < end - Real(1e-9)) {
            sim->step(std::min({sim->max_stable_dt(), dt_max, end - sim->time()}));
            ++steps;
        }
    }
    const double wall = timer.seconds();
    const auto& t = sim->timers();
    return {"egg_floor",
            frames,
            wall,
            wall / frames,
            "s/frame",
            {{"particles", double(sim->frame_particles().size())},
             {"steps_per_frame", double(steps) / frames},
             {"paper_s_per_frame", 5.7},
             {"collision_share", t.seconds("collision") / t.total()}}};
}

}  // namespace tide::bench
