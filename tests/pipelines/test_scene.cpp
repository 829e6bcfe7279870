#include <gtest/gtest.h>

#include <fstream>

#include "core/files.h"
#include "pipelines/cli.h"
#include "pipelines/scene.h"

namespace tide::pipelines {
namespace {

fs::path temp_dir(const std::string& name) {
    fs::path d =
        fs::temp_directory_path() / ("tide_scene_" + name + "_" + std::to_string(getpid()));
    fs::remove_all(d);
    fs::create_directories(d);
    return d;
}

const std::string kTiny = std::string(TIDE_TEST_DATA) + "/tiny.json";

TEST(Scene, LoadsPresetAndAppliesOverrides) {
    Scene s = load_scene(kTiny, {"time.frames=4", "render.samples=2"});
    EXPECT_EQ(s.name, "tiny");
    EXPECT_EQ(s.time.frames, 4);
    EXPECT_EQ(s.doc["render"]["samples"], 2);
}

TEST(Scene, ExtendsMergesObjectsAndRenamesTheShot) {
    auto dir = temp_dir("extends");
    std::ofstream(dir / "variant.json")
        << R"({"extends": ")" << kTiny << R"(", "simulate": {"density": 800}})";
    Scene s = load_scene((dir / "variant.json").string());
    EXPECT_EQ(s.name, "variant");
    EXPECT_EQ(s.doc["simulate"]["density"], 800);
    EXPECT_EQ(s.doc["simulate"]["solver"], "dem_spheres");  // inherited
    std::ofstream(dir / "a.json") << R"({"extends": "b.json"})";
    std::ofstream(dir / "b.json") << R"({"extends": "a.json"})";
    EXPECT_THROW(load_scene((dir / "a.json").string()), ConfigError);
}

TEST(Scene, TopLevelErrorsNameTheFileAndPath) {
    try {
        load_scene(kTiny, {"time.fpz=3"});
        FAIL() << "no error";
    } catch (const ConfigError& e) {
        EXPECT_NE(std::string(e.what()).find("tiny.json: /time/fpz"), std::string::npos)
            << e.what();
    }
    EXPECT_THROW(load_scene(kTiny, {"time.frames=0"}), ConfigError);
    EXPECT_THROW(load_scene(kTiny, {"domain.max=[0,0,0]"}), ConfigError);
    EXPECT_THROW(load_scene("/nonexistent/scene.json"), IoError);
    EXPECT_THROW(load_scene("no_such_preset"), ConfigError);
}

TEST(Scene, AMisspeltPresetNamesTheClosestOneFirst) {
    try {
        load_scene("ball_in_tnk");
        FAIL() << "no error";
    } catch (const ConfigError& e) {
        const std::string what = e.what();
        EXPECT_EQ(what.rfind("unknown preset \"ball_in_tnk\"; did you mean \"ball_in_tank\"?", 0),
                  0u)
            << what;
        EXPECT_NE(what.find("dam_break"), std::string::npos) << what;  // the list follows
    }
}

TEST(Scene, ShotReadsEveryBlockStrictly) {
    auto dir = temp_dir("strict");
    for (const char* bad :
         {"simulate.stifness=3", "surface.metod=\"x\"", "render.samples=0",
          "render.camera.eye=[0.2,0.15,0.2]", "obstacles[0].wal=1", "simulate.solver=nope"}) {
        Scene s = load_scene(kTiny, {bad});
        EXPECT_THROW(Shot(std::move(s), dir), ConfigError) << bad;
    }
}

TEST(Scene, ResolvedSceneHasEveryDefault) {
    auto dir = temp_dir("resolved");
    Shot shot(load_scene(kTiny), dir);
    const Json& r = shot.resolved();
    EXPECT_EQ(r["simulate"]["density"], 1000);  // not in the file: the default
    EXPECT_EQ(r["render"]["backend"], "osmesa");
    EXPECT_EQ(r["time"]["max_substeps"], 5000);
    EXPECT_EQ(r["obstacles"][0]["type"], "box_container");
}

TEST(Frames, ParsesRangesAndRejectsNonsense) {
    EXPECT_EQ(parse_frames("3-9"), std::make_pair(3, 9));
    EXPECT_EQ(parse_frames("3..9"), std::make_pair(3, 9));
    EXPECT_EQ(parse_frames("5"), std::make_pair(5, 5));
    for (const char* bad : {"0-3", "9-3", "a-b", "-3", "", "1-"})
        EXPECT_THROW(parse_frames(bad), ConfigError) << bad;
}

}  // namespace
}  // namespace tide::pipelines

namespace tide::pipelines {
namespace {

TEST(SceneDocs, ScenesReadmeHasTheCurrentParameterTableOfEveryPreset) {
    const std::string readme = read_text_file(fs::path(TIDE_SCENES_DIR) / "README.md");
    for (const auto& preset : list_presets()) {
        Shot shot(load_scene(preset.name), temp_dir("docs_" + preset.name));
        EXPECT_NE(readme.find(params_markdown(shot.params())), std::string::npos)
            << "scenes/README.md is stale for " << preset.name << ": run tools/gen_scene_docs.sh";
    }
}

}  // namespace
}  // namespace tide::pipelines
