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
}

TEST(SurfaceParams, RejectsBadValues) {
    for (const char* text :
         {R"({"method": "vdb"})", R"({"voxel_size": -1})", R"({"kernel_scale": 1})",
          R"({"iso": 2.5})", R"({"smoothing_passes": 1.5})"}) {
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
    EXPECT_EQ(surfacer_names(),
              (std::vector<std::string>{"metaball", "zhu_bridson2005", "marker_field"}));
}

}  // namespace
}  // namespace tide::surfacing
