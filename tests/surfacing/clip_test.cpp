/// Liquid is cut out of solids and the far side of thin walls: kernels reach through a
/// wall, and what they leave beyond it would render as a skin of water outside a tank.
#include <gtest/gtest.h>

#include "core/mesh.h"
#include "surfacing/surfacer.h"

namespace tide::surfacing {
namespace {

/// A slab of particles against a wall x in [0.01, 0.02] (the liquid on the x > 0.02 side).
ParticleSet slab_against_wall(Real r) {
    ParticleSet p;
    auto& radius = p.add_scalar("radius");
    for (Real x = 0.02 + r; x < 0.3; x += 2 * r)
        for (Real y = r; y < 0.2; y += 2 * r)
            for (Real z = r; z < 0.2; z += 2 * r) {
                p.position.emplace_back(x, y, z);
                radius.push_back(r);
            }
    return p;
}

TEST(SurfaceClip, LiquidEndsInsideTheWallAndNothingIsLeftBeyondIt) {
    const Real r = 0.005;
    const ParticleSet particles = slab_against_wall(r);
    SurfaceParams params;
    params.method = "metaball";
    params.kernel_scale = 6;  // 3 cm kernels: they reach through the 2 cm wall
    params.iso = 1.5;
    params.voxel_size = 0.005;
    const SolidDistance wall = [](const Vec3& p) {
        return std::abs(p.x() - 0.015) - 0.005;  // negative inside x in [0.01, 0.02]
    };
    const TriangleMesh free = surface_particles(particles, r, params);
    EXPECT_LT(free.bounds().min.x(), 0.01) << "the kernels must reach through for this test";
    const TriangleMesh cut = surface_particles(particles, r, params, wall);
    EXPECT_EQ(mesh_open_or_inconsistent_edges(cut), 0u);
    const Real depth = params.clip_depth_voxels * params.voxel_size;
    EXPECT_NEAR(cut.bounds().min.x(), 0.02 - depth, 0.25 * params.voxel_size);
    // Away from the wall the surface is unchanged.
    EXPECT_NEAR(cut.bounds().max.x(), free.bounds().max.x(), 1e-6);
}

}  // namespace
}  // namespace tide::surfacing
