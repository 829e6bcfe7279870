// read_surface_params: defaults, strict ranges and choices.
#include "surfacing/surfacer.h"

#include <gtest/gtest.h>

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

}  // namespace
}  // namespace tide::surfacing
