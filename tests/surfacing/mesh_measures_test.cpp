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

}  // namespace
}  // namespace tide
