// core/mesh.h measures on a hand-built unit cube.
#include <gtest/gtest.h>

#include "core/mesh.h"

namespace tide {
namespace {

TriangleMesh unit_cube() { return box_mesh(Vec3f::Zero(), Vec3f::Ones()); }

TEST(MeshMeasures, UnitCube) {
    TriangleMesh m = unit_cube();
    EXPECT_DOUBLE_EQ(mesh_area(m), 6.0);
    EXPECT_DOUBLE_EQ(mesh_volume(m), 1.0);
    EXPECT_EQ(mesh_open_or_inconsistent_edges(m), 0u);
    compute_vertex_normals(m);
    ASSERT_EQ(m.normals.size(), 8u);
    for (int c = 0; c < 8; ++c) {
        Vec3f outward = (m.positions[c] - Vec3f::Constant(0.5f)).normalized();
        EXPECT_GT(m.normals[c].dot(outward), 0.5f);
        EXPECT_NEAR(m.normals[c].norm(), 1.f, 1e-6f);
    }
}

TEST(MeshMeasures, DetectsOpenAndFlippedTriangles) {
    TriangleMesh open = unit_cube();
    open.triangles.pop_back();
    EXPECT_EQ(mesh_open_or_inconsistent_edges(open), 3u);

    TriangleMesh flipped = unit_cube();
    std::swap(flipped.triangles[2][1], flipped.triangles[2][2]);  // not touching vertex 0
    EXPECT_EQ(mesh_open_or_inconsistent_edges(flipped), 3u);
    EXPECT_LT(mesh_volume(flipped), 1.0);
}

TEST(MeshMeasures, TankWallsAreClosedWithTheWallVolume) {
    const Vec3f lo(0, 0, 0), hi(1, 0.8f, 1);
    const float w = 0.02f;
    for (bool open : {false, true}) {
        const TriangleMesh m = tank_mesh(lo, hi, w, open);
        EXPECT_EQ(mesh_open_or_inconsistent_edges(m), 0u) << open;
        const double outer_h = open ? 0.8 + w : 0.8 + 2 * w;
        const double expected = (1 + 2 * w) * outer_h * (1 + 2 * w) - 1 * 0.8 * 1;
        EXPECT_NEAR(mesh_volume(m), expected, 1e-5) << open;
    }
}

}  // namespace
}  // namespace tide
