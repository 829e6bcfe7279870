#pragma once
/// tide-bench cases: each measures a fixed workload and returns one result line.
#include <functional>
#include <map>
#include <string>

namespace tide::bench {

struct Args {
    long size = 0;  ///< case-specific size knob; 0 = the case's default
    int threads = 0;
    int fluids = 1;      ///< sph_step: the block split into this many fluids
    double seconds = 0;  ///< simulated seconds, where a case runs a simulation; 0 = its default
    std::string pressure = "eos";  ///< sph_step: eos or dfsph
    bool divergence = false;       ///< sph_step, dfsph: the divergence solve too
    /// sph_step, dfsph: the solves' tolerances and the flow CFL; < 0: the solver's defaults
    double density_tolerance = -1, peak_density_tolerance = -1, divergence_tolerance = -1;
    double flow_cfl = -1;
    /// surface_still, surface_particles_smooth: the surface method and its mesh smoothing
    /// iterations; "" / < 0: the case's own
    std::string method;
    int mesh_smoothing = -1;
    /// mac_step, mac_pressure: multigrid or mic0; "" = the solver's default
    std::string preconditioner;
};

struct Result {
    std::string name;
    long size = 0;
    double wall_s = 0;
    double throughput = 0;
    std::string unit;
    std::map<std::string, double> extra;  ///< case-specific figures (printed as JSON fields)
};

using Case = std::function<Result(const Args&)>;

// Case entry points, one per workload (defined in the cases_*.cpp files).
Result bench_neighbors(const Args& args);
Result bench_mesh_refit(const Args& args);  ///< a 100k-triangle skinned mesh posed (--size)
Result bench_marching_cubes(const Args& args);
Result bench_surface_particles(const Args& args);         ///< metaball field
Result bench_surface_particles_smooth(const Args& args);  ///< the shots' smooth surfacing
Result bench_surface_still(const Args& args);  ///< a disordered resting pool: roughness, volume
Result bench_osmesa_frame(const Args& args);
Result bench_mac_step(const Args& args);      ///< db dam break, 1 s simulated, CFL 5
Result bench_mac_pressure(const Args& args);  ///< db dam break, one pressure solve at 0.25 s
Result bench_coupled_step(const Args& args);  ///< ball_in_tank, 0.6 s (--size: ms simulated)
Result bench_contact(const Args& args);       ///< balls_in_tank, 1 s: contact_share (--size: ms)
Result bench_egg_floor(const Args& args);     ///< Mao & Yang Fig. 9(a), s/frame (--size: frames)
Result bench_hull(const Args& args);          ///< SmallHull vs CGAL, us per hull (--size: points)
Result bench_sph_step(const Args& args);      ///< db64k SPH dam break, 1 s (--size: particles)
Result bench_moving_obstacle(const Args& args);  ///< MAC and SPH steps, moving vs static paddle
Result bench_embree_primary(const Args& args);   ///< clay camera rays, 1920x1080, 1M triangles
Result bench_embree_frame(const Args& args);     ///< ball_in_tank_final frame (--size: samples)
Result bench_bvh_build(const Args& args);        ///< one BVH over 1M triangles
Result bench_implicit_frame(const Args& args);   ///< a viscous_drip frame, implicit surface
Result bench_denoise(const Args& args);          ///< the denoiser's error and time on both frames
Result bench_viscous_step(const Args& args);     ///< honey blob on a floor (--size: particles)

}  // namespace tide::bench
