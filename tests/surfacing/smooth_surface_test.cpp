// The smooth surfacing of the shots (Yu & Turk 2013 kernels, Laplacian mesh smoothing, volume
// kept): a disordered resting pool comes out flat and moves less than its particles, a
// one-particle sheet and a one-particle jet are one closed surface each holding their
// particles' volume, and the Taubin filter with the volume step keeps a body's volume.
#include <gtest/gtest.h>

#include <cmath>
#include <numbers>
#include <random>

#include "core/mesh.h"
#include "surfacing/mesh_smoothing.h"
#include "surfacing/surfacer.h"

namespace tide::surfacing {
namespace {

const Real r = 0.005;

/// The presets' surface block (scenes/genevaux2003/ball_in_tank.json) at voxel `voxel`.
SurfaceParams shot_params(Real voxel) {
    SurfaceParams p;
    p.method = "yu_turk2013";
    p.voxel_size = voxel;
    p.kernel_scale = 4;
    p.iso = 1.5;
    p.mesh_smoothing = 10;
    p.mesh_smoothing_filter = "laplacian";
    p.keep_volume = true;
    return p;
}

long euler_characteristic(const TriangleMesh& m) {
    return long(m.positions.size()) - long(3 * m.triangles.size() / 2) + long(m.triangles.size());
}

double particles_volume(std::size_t n) { return double(n) * std::pow(2 * r, 3); }

constexpr int kSide = 40, kDepth = 10;

/// kSide x kDepth x kSide particles, each at random in its lattice cell of 2r: the disorder
/// of markers after a splash.
ParticleSet disordered_pool() {
    std::mt19937 rng(11);
    std::uniform_real_distribution<Real> cell(-r, r);
    ParticleSet pool;
    for (int k = 0; k < kSide; ++k)
        for (int j = 0; j < kDepth; ++j)
            for (int i = 0; i < kSide; ++i)
                pool.position.push_back(2 * r * Vec3(i, j, k) +
                                        Vec3(cell(rng), cell(rng), cell(rng)));
    pool.resize(pool.position.size());
    return pool;
}

/// The pool's top, 5 cm inside its rim and above its third layer from the top.
const Aabb kTop{Vec3(0.05, 2 * r * (kDepth - 3), 0.05),
                Vec3(2 * r * kSide - 0.05, 1, 2 * r * kSide - 0.05)};

TEST(SmoothSurface, ADisorderedRestingPoolIsFlatAndHoldsItsVolume) {
    // Voxel = r. Before: metaball 1.1 voxels, zhu_bridson2005 0.64 (tide-bench surface_still,
    // 200k particles); the same workload measures 0.011 with this method.
    const ParticleSet pool = disordered_pool();
    TriangleMesh mesh = surface_particles(pool, r, shot_params(r));
    EXPECT_EQ(mesh_open_or_inconsistent_edges(mesh), 0u);
    EXPECT_NEAR(mesh_volume(mesh) / particles_volume(pool.size()), 1.0, 0.02);
    // The top away from the rounded rim (a void inside has up-facing faces too).
    const Roughness top = surface_roughness(mesh, 0.03, kTop);
    ASSERT_GT(top.vertices, 1000u);
    EXPECT_LT(top.rms / r, 0.05);
}

TEST(SmoothSurface, AStillPoolsSurfaceMovesLessThanItsParticles) {
    // From one frame to the next every particle moves by 0.05 r RMS (a resting particle
    // liquid's jitter): the top's height moves by less than 0.05 voxel RMS (measured: 0.015 on
    // tide-bench surface_still), so the surface does not shimmer more than the particles.
    const ParticleSet pool = disordered_pool();
    ParticleSet next = pool;
    std::mt19937 rng(5);
    std::normal_distribution<Real> step(0, 0.05 * r / std::sqrt(Real(3)));
    for (Vec3& p : next.position) p += Vec3(step(rng), step(rng), step(rng));
    const auto before = top_heights(surface_particles(pool, r, shot_params(r)), kTop, r);
    const auto after = top_heights(surface_particles(next, r, shot_params(r)), kTop, r);
    double sum2 = 0;
    long nodes = 0;
    for (const auto& [node, y] : before)
        if (auto it = after.find(node); it != after.end())
            sum2 += std::pow(it->second - y, 2), ++nodes;
    ASSERT_GT(nodes, 500);
    EXPECT_LT(std::sqrt(sum2 / double(nodes)) / r, 0.05);
}

TEST(SmoothSurface, AOneParticleSheetIsOneClosedSurfaceWithItsVolume) {
    ParticleSet sheet;
    for (int k = 0; k < 30; ++k)
        for (int i = 0; i < 30; ++i) sheet.position.push_back(2 * r * Vec3(i, 0, k));
    sheet.resize(sheet.position.size());
    TriangleMesh mesh = surface_particles(sheet, r, shot_params(r / 2));
    EXPECT_EQ(mesh_open_or_inconsistent_edges(mesh), 0u);
    EXPECT_EQ(euler_characteristic(mesh), 2);  // one piece, no holes
    EXPECT_NEAR(mesh_volume(mesh) / particles_volume(sheet.size()), 1.0, 0.03);
}

TEST(SmoothSurface, AOneParticleJetIsOneClosedSurfaceWithItsVolume) {
    ParticleSet jet;
    for (int i = 0; i < 60; ++i) jet.position.push_back(2 * r * Vec3(0, -i, 0));
    jet.resize(jet.position.size());
    TriangleMesh mesh = surface_particles(jet, r, shot_params(r / 2));
    EXPECT_EQ(mesh_open_or_inconsistent_edges(mesh), 0u);
    EXPECT_EQ(euler_characteristic(mesh), 2);
    EXPECT_NEAR(mesh_volume(mesh) / particles_volume(jet.size()), 1.0, 0.03);
    // Round and thin: its width across stays near the disc of the particles' cross-section
    // (area 4 r^2, radius 1.13 r), not the 3 r of a round kernel of support 4 r at iso 1.5.
    float width = 0;
    for (const Vec3f& p : mesh.positions)
        if (std::abs(p.y() + 60 * r) < 10 * r) width = std::max(width, std::abs(p.x()));
    EXPECT_LT(width / r, 1.6);
}

TEST(SmoothSurface, TaubinSmoothingRemovesBumpsAndTheCorrectionKeepsTheVolume) {
    // A sphere with 2 % bumps: smoothed, its radius spread falls (to 0.38 of it, measured);
    // corrected, its volume is the target to 1e-4.
    TriangleMesh sphere = icosphere_mesh(Vec3f::Zero(), 1, 5);
    std::mt19937 rng(3);
    std::uniform_real_distribution<float> bump(-0.02f, 0.02f);
    for (Vec3f& p : sphere.positions) p *= 1 + bump(rng);
    auto spread = [](const TriangleMesh& m) {  // RMS of the radius about its mean
        double s = 0, s2 = 0;
        for (const Vec3f& p : m.positions) s += p.norm(), s2 += double(p.norm()) * p.norm();
        const double n = double(m.positions.size());
        return std::sqrt(std::max(0.0, s2 / n - (s / n) * (s / n)));
    };
    const double before = spread(sphere), volume = mesh_volume(sphere);
    smooth_mesh(sphere, 10, 0.5f, -0.53f);
    EXPECT_LT(spread(sphere), 0.5 * before);  // white noise: its low frequencies pass
    correct_volumes(sphere, std::vector<int>(sphere.positions.size(), 0), {volume}, 0.05);
    EXPECT_NEAR(mesh_volume(sphere) / volume, 1.0, 1e-4);
    EXPECT_EQ(mesh_open_or_inconsistent_edges(sphere), 0u);
}

}  // namespace
}  // namespace tide::surfacing
