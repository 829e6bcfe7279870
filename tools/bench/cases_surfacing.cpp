// Surfacing benchmarks: marching cubes on an analytic field, and the whole particle ->
// surface path on a jittered lattice column (the workload OpenVDB's particle surfacing is
// compared on).
#include <algorithm>
#include <chrono>
#include <cmath>
#include <map>
#include <random>

#include "core/mesh.h"
#include "core/parallel.h"
#include "surfacing/marching_cubes.h"
#include "surfacing/mesh_smoothing.h"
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

constexpr Real kColumnRadius = 0.005;  ///< particle radius of the column cases [m]
/// The roughness measure's square [m]: 3 voxels of the ball_in_tank shot.
constexpr double kRoughnessPatch = 0.03;
/// Laplacian iterations of the shots' smooth surfacing.
constexpr int kSmoothIterations = 10;

/// The presets' surface block (scenes/genevaux2003/ball_in_tank.json), with the bench's
/// overrides; the kernels' shape parameters are the method's defaults.
surfacing::SurfaceParams smooth_params(const Args& args, Real voxel) {
    surfacing::SurfaceParams params;
    params.method = args.method.empty() ? "yu_turk2013" : args.method;
    params.mesh_smoothing = args.mesh_smoothing >= 0 ? args.mesh_smoothing : kSmoothIterations;
    params.mesh_smoothing_filter = "laplacian";
    params.keep_volume = true;
    params.voxel_size = voxel;
    params.kernel_scale = 4;
    params.iso = 1.5;
    return params;
}

Result surface_column(const Args& args, const surfacing::SurfaceParams& params,
                      const std::string& name) {
    // A column of particles (footprint : height = 1 : 8) on a lattice of spacing 2r, each
    // jittered by up to +-r/4 per axis; voxel = r.
    const long count = args.size > 0 ? args.size : 1000000;
    const Real r = kColumnRadius;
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

    ParticleSet warm;  // starts the TBB workers and builds the case table
    warm.position.assign(8, Vec3::Zero());
    surfacing::surface_particles(warm, r, params);
    auto t0 = std::chrono::steady_clock::now();
    TriangleMesh mesh = surfacing::surface_particles(particles, r, params);
    double wall = seconds_since(t0);
    // The grid surface_particles builds for round kernels: bounds padded by support + 2 voxels.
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
    surfacing::SurfaceParams params;  // defaults: metaball, kernel support 2.5 r
    params.voxel_size = kColumnRadius;
    return surface_column(args, params, "surface_particles");
}

Result bench_surface_particles_smooth(const Args& args) {
    return surface_column(args, smooth_params(args, kColumnRadius), "surface_particles_smooth");
}

Result bench_surface_still(const Args& args) {
    // A pool 1 m across and 20 particles deep (200k at the default size), r = 5 mm, voxel = r:
    // each particle placed at random in its lattice cell of 2r, the disorder of markers after a
    // splash at the density of the liquid. The next "frame" moves every particle by a random
    // 0.1 r, the jitter of a resting particle liquid between frames.
    const long count = args.size > 0 ? args.size : 200000;
    const Real r = 0.005, voxel = r;
    const int depth = 20;
    const int side = std::max(1, int(std::lround(std::sqrt(double(count) / depth))));
    std::mt19937 rng(7);
    std::uniform_real_distribution<Real> cell(-r, r);
    ParticleSet pool;
    for (int k = 0; k < side; ++k)
        for (int j = 0; j < depth; ++j)
            for (int i = 0; i < side; ++i)
                pool.position.push_back(2 * r * Vec3(Real(i), Real(j), Real(k)) +
                                        Vec3(cell(rng), cell(rng), cell(rng)));
    pool.resize(pool.position.size());
    ParticleSet next = pool;
    std::normal_distribution<Real> step(0, 0.05 * r / std::sqrt(Real(3)));
    for (Vec3& p : next.position) p += Vec3(step(rng), step(rng), step(rng));

    const surfacing::SurfaceParams params = smooth_params(args, voxel);
    auto t0 = std::chrono::steady_clock::now();
    TriangleMesh mesh = surfacing::surface_particles(pool, r, params);
    const double wall = seconds_since(t0);
    const TriangleMesh moved = surfacing::surface_particles(next, r, params);

    const double width = 2 * r * side, margin = 0.05;
    // The top's vertices only: a void inside the liquid has up-facing faces too.
    const Real top_layer = 2 * r * (depth - 3);
    const Aabb window{Vec3(margin, top_layer, margin), Vec3(width - margin, 1, width - margin)};
    const double roughness = surfacing::surface_roughness(mesh, kRoughnessPatch, window).rms;

    const double volume = std::pow(2 * r, 3) * double(pool.size());
    // Frame to frame: the RMS change of the top's height over a lattice of voxel spacing.
    const auto before = surfacing::top_heights(mesh, window, voxel),
               after = surfacing::top_heights(moved, window, voxel);
    double sum2 = 0;
    long columns = 0;
    for (const auto& [key, h] : before)
        if (auto it = after.find(key); it != after.end())
            sum2 += std::pow(it->second - h, 2), ++columns;
    return {"surface_still",
            long(pool.size()),
            wall,
            double(pool.size()) / wall,
            "particles/s",
            {{"roughness_voxels", roughness / voxel},
             {"volume_error", std::abs(mesh_volume(mesh) - volume) / volume},
             {"frame_to_frame_voxels", columns ? std::sqrt(sum2 / double(columns)) / voxel : 0},
             {"triangles", double(mesh.triangles.size())}}};
}

}  // namespace tide::bench
