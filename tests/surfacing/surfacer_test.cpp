// read_surface_params: defaults, strict ranges and choices.
#include "surfacing/surfacer.h"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>

namespace tide::surfacing {
namespace {

TEST(SurfaceParams, DefaultsAndValues) {
    Json empty = Json::object();
    JsonReader r0(empty, "test.json", "/surface");
    SurfaceParams d = read_surface_params(r0);
    r0.finish();
    EXPECT_EQ(d.method, "metaball");
    EXPECT_EQ(d.voxel_size, 0);

    Json j = Json::parse(R"({"method": "zhu_bridson2005", "voxel_size": 0.01,
                             "kernel_scale": 3, "iso": 1.2, "smoothing_passes": 2})");
    JsonReader r(j, "test.json", "/surface");
    SurfaceParams p = read_surface_params(r);
    r.finish();
    EXPECT_EQ(p.method, "zhu_bridson2005");
    EXPECT_DOUBLE_EQ(p.voxel_size, Real(0.01));
    EXPECT_DOUBLE_EQ(p.kernel_scale, 3);
    EXPECT_DOUBLE_EQ(p.iso, Real(1.2));
    EXPECT_EQ(p.smoothing_passes, 2);

    Json a = Json::parse(R"({"method": "yu_turk2013", "anisotropy_scale": 6, "max_stretch": 3,
                             "centre_smoothing": 0.9, "min_neighbours": 20,
                             "mesh_smoothing": 4, "keep_volume": true})");
    JsonReader ra(a, "test.json", "/surface");
    SurfaceParams q = read_surface_params(ra);
    ra.finish();
    EXPECT_DOUBLE_EQ(q.anisotropy_scale, 6);
    EXPECT_DOUBLE_EQ(q.max_stretch, 3);
    EXPECT_DOUBLE_EQ(q.centre_smoothing, Real(0.9));
    EXPECT_DOUBLE_EQ(q.min_neighbours, 20);
    EXPECT_EQ(q.mesh_smoothing, 4);
    EXPECT_TRUE(q.keep_volume);
}

TEST(SurfaceParams, RejectsBadValues) {
    for (const char* text :
         {R"({"method": "vdb"})", R"({"voxel_size": -1})", R"({"kernel_scale": 1})",
          R"({"iso": 2.5})", R"({"smoothing_passes": 1.5})",
          R"({"method": "yu_turk2013", "centre_smoothing": 1.5})",
          R"({"method": "yu_turk2013", "max_stretch": 0.5})", R"({"mesh_smoothing": -1})"}) {
        Json j = Json::parse(text);
        JsonReader r(j, "test.json", "/surface");
        EXPECT_THROW(read_surface_params(r), ConfigError) << text;
    }
    Json j = Json::parse(R"({"voxel_sise": 0.1})");
    JsonReader r(j, "test.json", "/surface");
    read_surface_params(r);
    EXPECT_THROW(r.finish(), ConfigError);
}

TEST(SurfaceParams, Names) {
    EXPECT_EQ(surfacer_names(), (std::vector<std::string>{"metaball", "zhu_bridson2005",
                                                          "marker_field", "yu_turk2013"}));
}

TEST(VertexVelocities, ABallSpinningAsOneBodyGivesItsVerticesOmegaCrossR) {
    // A ball of particles (radius 0.01, spacing 0.02) spinning rigidly about +y and drifting:
    // the velocity field is linear, so the kernel mean at a vertex is u + omega x x up to the
    // kernel's lopsidedness at the surface (the particles all lie inside), a fraction of R
    // times omega.
    ParticleSet p;
    for (Real x = -0.2; x <= 0.2; x += 0.02)
        for (Real y = -0.2; y <= 0.2; y += 0.02)
            for (Real z = -0.2; z <= 0.2; z += 0.02)
                if (x * x + y * y + z * z <= 0.2 * 0.2) p.position.emplace_back(x, y, z);
    const Vec3 drift(0.3, 0, 0), omega(0, 2, 0);
    auto& v = p.add_vector("v");
    for (std::size_t i = 0; i < p.size(); ++i) v[i] = drift + omega.cross(p.position[i]);
    SurfaceParams params;
    TriangleMesh mesh = surface_particles(p, 0.01, params);
    ASSERT_FALSE(mesh.empty());
    add_vertex_velocities(mesh, p, 0.01, params);
    ASSERT_EQ(mesh.velocities.size(), mesh.positions.size());
    double worst = 0;
    for (std::size_t k = 0; k < mesh.positions.size(); ++k) {
        const Vec3 x = mesh.positions[k].cast<Real>();
        // (the particles within reach lie inwards of the vertex, by under the kernel's
        // reach R = 0.025: the mean is the velocity of a point up to R inside)
        const Vec3 expected = drift + omega.cross(x);
        worst = std::max(worst, double((mesh.velocities[k].cast<Real>() - expected).norm()));
    }
    std::printf("[ info ] spinning ball: vertex velocities within %.4f m/s of u + omega x r\n",
                worst);
    EXPECT_LT(worst, 2 * 0.025);  // omega times the kernel's reach
    // Particles without velocities leave the mesh without them.
    ParticleSet still;
    still.position = p.position;
    add_vertex_velocities(mesh, still, 0.01, params);
    EXPECT_TRUE(mesh.velocities.empty());
}

}  // namespace
}  // namespace tide::surfacing
