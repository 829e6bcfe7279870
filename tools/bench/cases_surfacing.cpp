// Surfacing benchmarks: marching cubes on an analytic field, and the whole particle ->
// surface path on a jittered lattice column (the workload OpenVDB's particle surfacing is
// compared on).
#include <algorithm>
#include <chrono>
#include <cmath>
#include <random>

#include "core/mesh.h"
#include "core/parallel.h"
#include "surfacing/marching_cubes.h"
#include "surfacing/surfacer.h"
#include "tools/bench/bench.h"

namespace tide::bench {
namespace {

double seconds_since(std::chrono::steady_clock::time_point t0) {
    return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

}  // namespace

Result bench_marching_cubes(const Args& args) {
    // A wobbly sphere filling the unit cube: a sphere SDF plus a sine perturbation, so the
    // surface is large, curved and crosses cells in every configuration class.
    const int n = args.size > 0 ? std::max(2, int(args.size)) : 256;
    const Real h = Real(1) / (n - 1);
    ScalarGrid<float> field(Vec3i(n, n, n), Vec3::Zero(), h);
    parallel_for(
        0, std::size_t(n),
        [&](std::size_t k) {
            for (int j = 0; j < n; ++j)
                for (int i = 0; i < n; ++i) {
                    Vec3 p = field.position(i, j, int(k));
                    double f =
                        0.4 - (p - Vec3::Constant(0.5)).norm() +
                        0.03 * std::sin(25 * p.x()) * std::sin(25 * p.y()) * std::sin(25 * p.z());
                    field(i, j, int(k)) = float(f);
                }
        },
        1);
    // Warm-up on a small grid: starts the TBB workers and builds the case table.
    surfacing::marching_cubes(ScalarGrid<float>(Vec3i(16, 16, 16), Vec3::Zero(), h, 1.f), 0.f);
    auto t0 = std::chrono::steady_clock::now();
    TriangleMesh mesh = surfacing::marching_cubes(field, 0.f);
    double wall = seconds_since(t0);
    const double cells = std::pow(double(n - 1), 3);
    return {"marching_cubes",
            n,
            wall,
            cells / wall,
            "cells/s",
            {{"triangles", double(mesh.triangles.size())},
             {"vertices", double(mesh.positions.size())}}};
}

namespace {

Result surface_column(const Args& args, const std::string& method, const std::string& name) {
    // A column of particles (footprint : height = 1 : 8) on a lattice of spacing 2r, each
    // jittered by up to +-r/4 per axis; voxel = r.
    const long count = args.size > 0 ? args.size : 1000000;
    const Real r = 0.005;
    const int side = std::max(1, int(std::lround(std::cbrt(double(count) / 8))));
    ParticleSet particles;
    particles.position.reserve(count);
    std::mt19937 rng(2024);
    std::uniform_real_distribution<Real> jitter(-0.25 * r, 0.25 * r);
    for (long p = 0; p < count; ++p) {
        const long i = p % side, j = (p / side) % side, k = p / (long(side) * side);
        particles.position.push_back(2 * r * Vec3(Real(i), Real(j), Real(k)) +
                                     Vec3(jitter(rng), jitter(rng), jitter(rng)));
    }
    particles.resize(particles.position.size());

    surfacing::SurfaceParams params;  // defaults: kernel support 2.5 r, one smoothing pass
    params.method = method;
    params.voxel_size = r;
    ParticleSet warm;  // starts the TBB workers and builds the case table
    warm.position.assign(8, Vec3::Zero());
    surfacing::surface_particles(warm, r, params);
    auto t0 = std::chrono::steady_clock::now();
    TriangleMesh mesh = surfacing::surface_particles(particles, r, params);
    double wall = seconds_since(t0);
    // The grid surface_particles builds: bounds padded by support + 2 voxels.
    const Aabb b = particles.bounds();
    double voxels = 1;
    for (int a = 0; a < 3; ++a)
        voxels *= std::floor((b.max[a] - b.min[a] + 2 * (params.kernel_scale * r + 2 * r)) / r) + 2;
    return {name,          count,
            wall,          double(count) / wall,
            "particles/s", {{"triangles", double(mesh.triangles.size())}, {"voxels", voxels}}};
}

}  // namespace

Result bench_surface_particles(const Args& args) {
    return surface_column(args, "metaball", "surface_particles");
}

Result bench_surface_particles_smooth(const Args& args) {
    return surface_column(args, "zhu_bridson2005", "surface_particles_smooth");
}

}  // namespace tide::bench
