// tide-bench: fixed workloads, one JSON line per case (see ../shared BENCHMARKS.md shape):
// {"case":..., "size":..., "threads":..., "wall_s":..., "throughput":..., "unit":...,
//  "peak_rss_mb":..., ...case-specific fields}
#include <CLI/CLI.hpp>
#include <cstdio>
#include <map>
#include <nlohmann/json.hpp>

#include "core/parallel.h"
#include "core/timer.h"
#include "tools/bench/bench.h"

int main(int argc, char** argv) {
    using namespace tide::bench;
    const std::map<std::string, Case> cases = {
        {"neighbors", bench_neighbors},
        {"mesh_refit", bench_mesh_refit},
        {"marching_cubes", bench_marching_cubes},
        {"surface_particles", bench_surface_particles},
        {"surface_particles_smooth", bench_surface_particles_smooth},
        {"surface_still", bench_surface_still},
        {"osmesa_frame", bench_osmesa_frame},
        {"mac_step", bench_mac_step},
        {"mac_pressure", bench_mac_pressure},
        {"coupled_step", bench_coupled_step},
        {"contact", bench_contact},
        {"sph_step", bench_sph_step},
        {"moving_obstacle", bench_moving_obstacle},
        {"hull", bench_hull},
        {"egg_floor", bench_egg_floor},
        {"viscous_step", bench_viscous_step},
#ifdef TIDE_WITH_EMBREE
        {"embree_primary", bench_embree_primary},
        {"embree_frame", bench_embree_frame},
        {"bvh_build", bench_bvh_build},
        {"implicit_frame", bench_implicit_frame},
        {"denoise", bench_denoise},
#endif
    };
    std::vector<std::string> names;
    for (const auto& [name, c] : cases) names.push_back(name);

    CLI::App app{"tide-bench: measure fixed workloads; prints one JSON line per case",
                 "tide-bench"};
    std::vector<std::string> selected;
    Args args;
    app.add_option("cases", selected, "cases to run (default: all)")->check(CLI::IsMember(names));
    app.add_option("--size", args.size, "size knob of the case (default: the case's own)");
    app.add_option("-j,--threads", args.threads, "worker threads (default: all cores)");
    app.add_option("--fluids", args.fluids, "sph_step: split the block into this many fluids")
        ->check(CLI::Range(1, 8));
    app.add_flag("--divergence", args.divergence,
                 "sph_step --pressure dfsph: also the divergence-free solve before the forces");
    app.add_option("--density-tolerance", args.density_tolerance,
                   "sph_step --pressure dfsph: mean compression the density solve leaves")
        ->check(CLI::Range(0.0, 0.1));
    app.add_option("--peak-density-tolerance", args.peak_density_tolerance,
                   "sph_step --pressure dfsph: largest compression it leaves one particle")
        ->check(CLI::Range(0.0, 0.1));
    app.add_option("--divergence-tolerance", args.divergence_tolerance,
                   "sph_step --pressure dfsph --divergence: mean compression rate x dt left")
        ->check(CLI::Range(0.0, 0.1));
    app.add_option("--flow-cfl", args.flow_cfl,
                   "sph_step --pressure dfsph: the step is at most this x spacing / fastest speed")
        ->check(CLI::Range(0.0, 1.0));
    app.add_option("--pressure", args.pressure, "sph_step: eos (weakly compressible) or dfsph")
        ->check(CLI::IsMember({"eos", "dfsph"}));
    app.add_option("--method", args.method,
                   "surface_still, surface_particles_smooth: surface method (default: the "
                   "case's own)");
    app.add_option("--preconditioner", args.preconditioner,
                   "mac_step, mac_pressure: the pressure solve's preconditioner (default: the "
                   "solver's)")
        ->check(CLI::IsMember({"multigrid", "mic0"}));
    app.add_option("--mesh-smoothing", args.mesh_smoothing,
                   "surface_still, surface_particles_smooth: Taubin iterations of the mesh");
    app.add_option("--seconds", args.seconds,
                   "sph_step: simulated seconds (default 1; shorter for a quick figure)")
        ->check(CLI::PositiveNumber);
    app.footer(
        "\nCases: neighbors (1M particles), marching_cubes (256^3), surface_particles "
        "(1M particles, metaball), surface_particles_smooth (the same, the shots' smooth "
        "surfacing: Yu & Turk 2013 kernels, Taubin smoothing, volume kept), surface_still (a "
        "disordered resting pool of 200k particles: roughness_voxels, volume_error, "
        "frame_to_frame_voxels; --size = particles), osmesa_frame (1920x1080, 1M triangles), "
        "mac_step and mac_pressure (the db dam "
        "break: "
        "--size 128 = 128 x 96 x 48 cells, 64 = 64 x 48 x 24, 256 = 256 x 192 x 96), coupled_step "
        "(ball_in_tank, "
        "0.6 s through the impact; --size = ms simulated), contact (balls_in_tank, 1 s: "
        "contact_share of the step; --size = ms simulated), hull (SmallHull against CGAL, us per "
        "hull; --size = points), egg_floor (Mao & Yang Fig. 9(a), s/frame; --size = frames), "
        "mesh_refit (a skinned 100k-triangle leg posed through its walk: refit_ms; --size = "
        "triangles), sph_step (the db64k SPH dam break, "
        "1 s; --size = particles, --fluids 2 splits the block), embree_primary (clay camera rays "
        "at 1920x1080 on 1M "
        "triangles filling the frame), embree_frame (a ball_in_tank_final frame at 1920x1080, "
        "the preset's 8 samples denoised; --size = samples), bvh_build (1M triangles), "
        "viscous_step (a honey blob "
        "dropped on a floor, 0.25 s; --size = particles), implicit_frame (a viscous_drip "
        "frame's implicit surface at 1920x1080, 16 samples), denoise (both frames at a quarter "
        "size each way, 16 samples denoised and 64 as they are against 1024: relMSE; the "
        "preset's samples denoised and 16 unsplit; the filter's time at 1920x1080; --size = "
        "the divisor)\n"
        "Examples:\n  tide-bench\n  tide-bench neighbors --size 100000 -j 1\n");
    CLI11_PARSE(app, argc, argv);
    if (selected.empty()) selected = names;

    tide::ThreadLimit limit(args.threads);
    for (const auto& name : selected) {
        Result r = cases.at(name)(args);
        nlohmann::ordered_json line = {{"case", name},
                                       {"size", r.size},
                                       {"threads", tide::ThreadLimit::active()},
                                       {"wall_s", r.wall_s},
                                       {"throughput", r.throughput},
                                       {"unit", r.unit},
                                       {"peak_rss_mb", tide::peak_rss_mib()}};
        for (const auto& [k, v] : r.extra) line[k] = v;
        std::printf("%s\n", line.dump().c_str());
        std::fflush(stdout);
    }
    return 0;
}
