// Every preset run end to end as a user would (`tide run`) at quality 0.5 and a small frame:
// it finishes, and every frame shows a liquid or a solid (the render stage lists the frames
// with nothing in the camera's view in the manifest, as `frames_out_of_view`). A figure whose
// objects leave the picture half-way through tells half its story; such sheets were found
// by eye before (ball_through_disk's last frames were empty).
#include <gtest/gtest.h>

#include "core/json_reader.h"
#include "pipelines/scene.h"
#include "support/shot_runner.h"

namespace tide::pipelines {
namespace {

class EveryPreset : public testing::TestWithParam<std::string> {};

TEST_P(EveryPreset, RunsAtHalfQualityAndEveryFrameShowsALiquidOrASolid) {
    const std::string preset = GetParam();
    const fs::path shot = test::temp_dir("preset_" + preset);
    const test::Result r = test::run("tide",
                                     "run " + preset + " --out " + shot.string() +
                                         " -q --set quality=0.5 --set 'render.resolution=[160,90]'"
                                         " --set render.samples=1",
                                     false);
    ASSERT_EQ(r.code, 0) << r.err;
    const Json manifest = Json::parse(read_text_file(shot / "manifest.json"));
    const Json& render = manifest["stages"]["render"];
    EXPECT_FALSE(render["frames"].empty());
    ASSERT_TRUE(render.contains("frames_out_of_view")) << render.dump();
    EXPECT_TRUE(render["frames_out_of_view"].empty())
        << preset << ": nothing in view at frames " << render["frames_out_of_view"].dump();
    fs::remove_all(shot);
}

std::vector<std::string> preset_names() {
    std::vector<std::string> names;
    for (const auto& p : list_presets()) names.push_back(p.name);
    return names;
}

INSTANTIATE_TEST_SUITE_P(Presets, EveryPreset, testing::ValuesIn(preset_names()),
                         [](const testing::TestParamInfo<std::string>& info) {
                             return info.param;
                         });

}  // namespace
}  // namespace tide::pipelines
