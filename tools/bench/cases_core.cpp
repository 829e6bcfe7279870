// Core benchmarks: neighbour search over a jittered lattice at SPH-like density; the refit
// of a skinned mesh obstacle.
#include <unistd.h>

#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <random>

#include "core/neighbors.h"
#include "core/obstacles.h"
#include "core/parallel.h"
#include "core/timer.h"
#include "tools/bench/bench.h"

namespace tide::bench {

Result bench_neighbors(const Args& args) {
    const long n = args.size > 0 ? args.size : 1000000;
    const Real spacing = 0.01, radius = 2 * spacing;  // ~33 neighbours, a typical SPH support
    const int side = int(std::ceil(std::cbrt(double(n))));
    std::vector<Vec3> points;
    points.reserve(std::size_t(n));
    std::mt19937 rng(7);
    std::uniform_real_distribution<Real> jitter(-0.25 * spacing, 0.25 * spacing);
    for (long i = 0; i < n; ++i) {
        long x = i % side, y = (i / side) % side, z = i / (long(side) * side);
        points.push_back(spacing * Vec3(Real(x), Real(y), Real(z)) +
                         Vec3(jitter(rng), jitter(rng), jitter(rng)));
    }
    NeighborGrid grid;
    std::vector<std::uint32_t> counts(points.size());
    const int repeats = 3;
    Timer timer;
    for (int r = 0; r < repeats; ++r) {
        grid.build(points, radius);
        parallel_for(
            0, points.size(),
            [&](std::size_t i) {
                std::uint32_t c = 0;
                grid.for_each_neighbor(points[i], radius, [&](std::uint32_t, Real) { ++c; });
                counts[i] = c;
            },
            1024);
    }
    double wall = timer.seconds() / repeats;
    double mean = 0;
    for (auto c : counts) mean += c;
    mean /= double(counts.size());
    return {"neighbors",
            n,
            wall,
            double(n) / wall,
            "particles/s (build + query)",
            {{"particles", double(n)}, {"mean_neighbors", mean}}};
}

}  // namespace tide::bench

namespace tide::bench {

namespace fs = std::filesystem;

Result bench_mesh_refit(const Args& args) {
    // A skinned mesh of 100k triangles (the wading preset's leg, made finer by
    // tools/blender/make_leg.py) posed at 24 times through its walk: each set_time skins
    // every vertex three times (the pose and its central difference) and refits the mesh.
    // Without Blender the preset's own 2k-triangle leg is measured (the size field says so).
    const fs::path source = fs::path(TIDE_SOURCE_DIR);
    fs::path file = source / "scenes/assets/leg.glb";
    const fs::path dir =
        fs::temp_directory_path() / ("tide_bench_refit_" + std::to_string(getpid()));
    if (std::system("command -v blender >/dev/null 2>&1") == 0) {
        fs::create_directories(dir);
        const long sides =
            args.size > 0 ? std::max(4L, long(std::sqrt(double(args.size) / 2.5))) : 200;
        const long rings = args.size > 0 ? std::max(2L, args.size / (2 * sides)) : 250;
        const std::string cmd = "blender -b --factory-startup -P " +
                                (source / "tools/blender/make_leg.py").string() + " -- " +
                                (dir / "leg.glb").string() + " " + std::to_string(rings) + " " +
                                std::to_string(sides) + " >/dev/null 2>&1";
        if (std::system(cmd.c_str()) == 0) file = dir / "leg.glb";
    }
    AnimatedMeshObstacle leg("leg", std::make_shared<const MeshAnimation>(file), {}, file.string());
    const int poses = 24;
    Timer timer;
    for (int k = 0; k < poses; ++k) leg.set_time(Real(3.0 * (k + 0.5) / poses));
    const double wall = timer.seconds();
    // Queries against the posed mesh, as a solver makes them near its surface.
    const Aabb b = leg.bounds().padded(Real(0.02));
    std::mt19937 rng(3);
    std::uniform_real_distribution<Real> u(0, 1);
    std::vector<Vec3> points(200000);
    for (Vec3& p : points) p = b.min + Vec3(u(rng), u(rng), u(rng)).cwiseProduct(b.size());
    std::vector<Real> d(points.size());
    Timer query;
    parallel_for(
        0, points.size(), [&](std::size_t i) { d[i] = leg.distance(points[i]); }, 256);
    const double query_s = query.seconds();
    std::error_code ignore;
    fs::remove_all(dir, ignore);
    const long triangles = long(leg.mesh().triangle_count());
    return {"mesh_refit",
            triangles,
            wall,
            double(poses) * double(triangles) / wall,
            "triangles refitted/s",
            {{"refit_ms", 1e3 * wall / poses},
             {"distance_queries_per_s", double(points.size()) / query_s}}};
}

}  // namespace tide::bench
