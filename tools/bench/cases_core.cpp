// Core benchmark: neighbour search over a jittered lattice at SPH-like density.
#include <random>

#include "core/neighbors.h"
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
