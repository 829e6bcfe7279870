// tide reproduce, the quality knob, tide report (loaded in headless Chromium), tide export
// (read back) and the Blender import script (run in Blender) on small shots.
#include <gtest/gtest.h>

#include <regex>
#include <sstream>

#include "core/json_reader.h"
#include "core/motion.h"
#include "core/ply.h"
#include "core/vtu.h"
#include "pipelines/report.h"
#include "pipelines/reproduce.h"
#include "support/shot_runner.h"
#include "surfacing/vdb_level_set.h"

namespace tide::pipelines {
namespace {

using test::have;
using test::run;
using test::temp_dir;

const std::string kTinySph = std::string(TIDE_TEST_DATA) + "/tiny_sph.json";

const Figure* find_figure(const std::vector<Figure>& figures, const std::string& id) {
    for (const auto& f : figures)
        if (f.id == id) return &f;
    return nullptr;
}

TEST(Reproduce, EveryFigureOfTheThreePapersHasItsPresets) {
    const auto figures = list_figures();
    for (const char* id :
         {"genevaux2003-fig1", "genevaux2003-fig2", "genevaux2003-fig7", "genevaux2003-fig8",
          "genevaux2003-fig9", "genevaux2003-fig10", "genevaux2003-fig11", "maoyang2006-fig6",
          "maoyang2006-fig7", "maoyang2006-fig8", "maoyang2006-fig9", "kim2000-viscous-drip"})
        EXPECT_NE(find_figure(figures, id), nullptr) << id;
    const Figure* fig6 = find_figure(figures, "maoyang2006-fig6");
    ASSERT_NE(fig6, nullptr);
    EXPECT_EQ(fig6->presets, (std::vector<std::string>{"two_blobs", "two_blobs_elastic"}));
    const Figure* fig1 = find_figure(figures, "genevaux2003-fig1");
    ASSERT_NE(fig1, nullptr);
    EXPECT_EQ(fig1->presets, std::vector<std::string>{"ball_in_tank"});
    EXPECT_EQ(fig1->final_presets, std::vector<std::string>{"ball_in_tank_final"});
    // In figure order: fig2 before fig10.
    EXPECT_LT(find_figure(figures, "genevaux2003-fig2"),
              find_figure(figures, "genevaux2003-fig10"));

    EXPECT_EQ(select_figures("kim2000").size(), 3u);
    EXPECT_EQ(select_figures("all").size(), figures.size());
    try {
        select_figures("maoyang2006-fig99");
        FAIL() << "an unknown figure must be refused";
    } catch (const ConfigError& e) {
        EXPECT_NE(std::string(e.what()).find("maoyang2006-fig6"), std::string::npos) << e.what();
    }
}

TEST(Quality, DividesEveryResolutionLengthIncludingDefaults) {
    const auto dir = temp_dir("quality");
    Shot base(load_scene("two_blobs"), dir / "a");
    Shot coarse(load_scene("two_blobs", {"quality=0.5"}), dir / "b");
    EXPECT_DOUBLE_EQ(coarse.resolved()["simulate"]["spacing"].get<double>(),
                     2 * base.resolved()["simulate"]["spacing"].get<double>());
    const double n1 = double(base.make_simulation()->frame_particles().size());
    const double n2 = double(coarse.make_simulation()->frame_particles().size());
    EXPECT_NEAR(n2 / n1, 0.125, 0.05);  // particle counts go as quality^3

    // Lengths left at their defaults are scaled too: the MAC cell (default 0.02 m), a solid's
    // node lattice (0.02 m); a voxel given in the file as well.
    const auto mac = dir / "mac.json", solid = dir / "solid.json";
    write_text_atomic(mac, R"({"simulate": {"solver": "mac_liquid_genevaux2003", "liquid": [{}]},
                               "surface": {"voxel_size": 0.01}})");
    write_text_atomic(solid, R"({"simulate": {"solver": "spring_mass",
                                              "solids": [{"shape": "ball"}]}})");
    Shot fine(load_scene(mac.string(), {"quality=2"}), dir / "c");
    EXPECT_DOUBLE_EQ(fine.resolved()["simulate"]["cell_size"].get<double>(), 0.01);
    EXPECT_DOUBLE_EQ(fine.resolved()["surface"]["voxel_size"].get<double>(), 0.005);
    EXPECT_DOUBLE_EQ(fine.resolved()["quality"].get<double>(), 1);  // applied once only
    Shot nodes(load_scene(solid.string(), {"quality=2"}), dir / "d");
    EXPECT_DOUBLE_EQ(nodes.resolved()["simulate"]["solids"][0]["spacing"].get<double>(), 0.01);
    EXPECT_THROW(load_scene("two_blobs", {"quality=0"}), ConfigError);
}

/// `tide reproduce FIGURE` at a fraction of the resolution and a few frames: every shot's
/// movie, the figure's sheet and its summary table.
/// Returns the figure's summary table.
std::string reproduce_small(const std::string& figure, const std::vector<std::string>& shots) {
    const auto out = temp_dir("reproduce_" + figure);
    const auto r = run("tide", "reproduce " + figure + " --out " + out.string() +
                                   " --set time.frames=4 --set quality=0.5 -q");
    EXPECT_EQ(r.code, 0) << r.err;
    const auto dir = out / "preview";
    EXPECT_TRUE(fs::exists(dir / (figure + ".png")));
    const std::string table = read_text_file(dir / (figure + ".md"));
    const std::string summary = read_text_file(dir / "summary.md");
    for (const auto& shot : shots) {
        EXPECT_TRUE(fs::exists(dir / shot / (shot + ".mp4"))) << shot;
        // The shot's row: every frame rendered, seconds per frame measured.
        EXPECT_TRUE(std::regex_search(table, std::regex("\\| `" + shot + "` \\|[^\n]*\\| 4/4 \\|")))
            << table;
        EXPECT_NE(summary.find("`" + shot + "`"), std::string::npos);
    }
    return table;
}

TEST(Reproduce, MaoYangFig6RunsEndToEndWithThePapersTable) {
    const std::string table =
        reproduce_small("maoyang2006-fig6", {"two_blobs", "two_blobs_elastic"});
    EXPECT_NE(table.find("| 1200 | 2.3 |"), std::string::npos) << table;  // Table 1
}

TEST(Reproduce, GenevauxFig2RunsEndToEnd) { reproduce_small("genevaux2003-fig2", {"dam_break"}); }

TEST(Reproduce, KimViscousDripRunsEndToEnd) {
    reproduce_small("kim2000-viscous-drip", {"viscous_drip"});
}

TEST(Report, PlotsDrawTheirCurvesAndSayWhenThereIsNoData) {
    Plot plot{"p", "T", "y", {{"a", {{1, 0.5}, {2, 0.7}, {3, 0.2}}}, {"b", {}}}};
    const std::string svg = plot_svg(plot);
    EXPECT_NE(svg.find("<polyline"), std::string::npos);
    EXPECT_EQ(svg.find("<polyline", svg.find("<polyline") + 1), std::string::npos);  // b empty
    EXPECT_NE(plot_svg({"q", "T", "y", {}}).find("no data"), std::string::npos);
    // Values finer than their own precision, or spanning all of double, still end.
    EXPECT_NE(plot_svg({"r", "T", "y", {{"a", {{1, 1e17}, {2, 1e17 + 16}}}}}).find("<polyline"),
              std::string::npos);
    EXPECT_NE(plot_svg({"s", "T", "y", {{"a", {{1, -1e308}, {2, 1e308}}}}}).find("out of range"),
              std::string::npos);
}

/// A rendered tiny two-fluid shot, made once for the report, export and Blender tests.
const fs::path& tiny_shot() {
    static const fs::path shot = [] {
        const auto dir = temp_dir("report_shot") / "shot";
        const auto r = run("tide", "run " + kTinySph + " --out " + dir.string() + " -q");
        EXPECT_EQ(r.code, 0) << r.err;
        return dir;
    }();
    return shot;
}

TEST(Report, OnePageWithMovieSheetAndPlotsThatChromiumRenders) {
    const auto r = run("tide", "report " + tiny_shot().string(), false);
    ASSERT_EQ(r.code, 0) << r.err;
    const auto page = tiny_shot() / "report.html";
    const std::string html = read_text_file(page);
    EXPECT_NE(html.find("data:video/mp4;base64,"), std::string::npos);
    EXPECT_NE(html.find("data:image/png;base64,"), std::string::npos);
    // Nothing outside the page: every source is a data URI.
    for (std::size_t at = html.find("src=\""); at != std::string::npos;
         at = html.find("src=\"", at + 1))
        EXPECT_EQ(html.compare(at + 5, 5, "data:"), 0) << html.substr(at, 40);
    if (!have("chromium")) GTEST_SKIP() << "chromium is not installed (apt-get install chromium)";
    const auto dom = temp_dir("report_dom") / "dom.html";
    const std::string cmd =
        "chromium --headless --no-sandbox --disable-gpu --enable-logging=stderr "
        "--dump-dom file://" +
        fs::absolute(page).string() + " >" + dom.string() + " 2>" + dom.string() + ".log";
    ASSERT_EQ(std::system(cmd.c_str()), 0) << read_text_file(dom.string() + ".log");
    const std::string out = read_text_file(dom);
    std::smatch m;
    ASSERT_TRUE(std::regex_search(out, m, std::regex("data-plots-drawn=\"(\\d+)\""))) << out;
    // Every plot but the pressure iterations (the tiny shot's SPH has no pressure solve).
    EXPECT_EQ(std::stoi(m[1].str()), 5);
    EXPECT_NE(out.find("data-plots-empty=\"iterations\""), std::string::npos);
    EXPECT_EQ(read_text_file(dom.string() + ".log").find("Uncaught"), std::string::npos);
}

TEST(Export, VtuAndVdbReadBackWithTheirAttributes) {
    const auto r = run("tide", "export " + tiny_shot().string(), false);
    ASSERT_EQ(r.code, 0) << r.err;
    const auto dir = tiny_shot() / "export";
    for (int f = 1; f <= 6; ++f) {
        const ParticleSet ply =
            read_particles_ply(frame_path(tiny_shot() / "sim", "particles", f, "ply"));
        const ParticleSet vtu = read_particles_vtu(frame_path(dir, "particles", f, "vtu"));
        ASSERT_EQ(vtu.size(), ply.size());
        for (const char* name : {"phase", "radius"}) EXPECT_TRUE(vtu.has_scalar(name)) << name;
        EXPECT_TRUE(vtu.has_vector("v"));
        EXPECT_EQ(vtu.scalar("phase"), ply.scalar("phase"));
        const auto grids = surfacing::read_vdb_grids(frame_path(dir, "fluids", f, "vdb"));
        ASSERT_EQ(grids.size(), 2u);
        for (const auto& g : grids) {
            EXPECT_TRUE(g.name == "white" || g.name == "yolk") << g.name;
            EXPECT_TRUE(g.level_set && g.active_voxels > 0) << g.name;
        }
    }
    EXPECT_NE(read_text_file(dir / "particles.pvd").find("particles_0006.vtu"), std::string::npos);
    EXPECT_NE(run("tide", "export " + temp_dir("no_shot").string(), false).code, 0);
}

TEST(Blender, TheImportScriptLoadsEveryMeshOfTheShot) {
    if (!have("blender")) GTEST_SKIP() << "blender is not installed (apt-get install blender)";
    const auto log = temp_dir("blender") / "log.txt";
    const std::string cmd = "blender -b --factory-startup -P " + std::string(TIDE_SOURCE_DIR) +
                            "/tools/blender/import_tide.py -- " + tiny_shot().string() +
                            " --save " + (log.parent_path() / "shot.blend").string() + " >" +
                            log.string() + " 2>&1";
    ASSERT_EQ(std::system(cmd.c_str()), 0) << read_text_file(log);
    const std::string out = read_text_file(log);
    EXPECT_NE(out.find("\"sequences\": {\"white\": 6, \"yolk\": 6}"), std::string::npos) << out;
    EXPECT_NE(out.find("\"materials\": [\"white\", \"yolk\"]"), std::string::npos) << out;
    EXPECT_TRUE(fs::exists(log.parent_path() / "shot.blend"));
}

/// A rendered tiny shot with a paddle swept on keyframes.
const fs::path& tiny_paddle_shot() {
    static const fs::path shot = [] {
        const auto dir = temp_dir("paddle_shot") / "shot";
        const auto r = run("tide", "run " + test::kTinyPaddle + " --out " + dir.string() + " -q");
        EXPECT_EQ(r.code, 0) << r.err;
        return dir;
    }();
    return shot;
}

TEST(Export, AMovingObstacleIsWrittenAtEveryFramesPose) {
    // The paddle is a box [0.18, 0.22] x [0.02, 0.28] x [0.03, 0.17] that sweeps and turns
    // about its centre: ParaView's meshes have that box's centre where the motion puts it at
    // each frame, and its size; the VDB frames carry the same matrix as metadata.
    const fs::path shot = tiny_paddle_shot();
    ASSERT_EQ(run("tide", "export " + shot.string() + " --format vtu,vdb", false).code, 0);
    const Json scene = load_json_file(test::kTinyPaddle);
    const Vec3 centre(0.2, 0.15, 0.1);
    JsonReader keys(scene["obstacles"][0]["motion"], "tiny_paddle.json", "/obstacles/0/motion");
    const Motion motion = read_motion(keys, centre);
    for (int f = 1; f <= 8; ++f) {
        const ParticleSet mesh =
            read_particles_vtu(frame_path(shot / "export", "obstacle_paddle", f, "vtu"));
        ASSERT_EQ(mesh.size(), 8u);  // the box's corners
        Vec3 mean = Vec3::Zero();
        for (const Vec3& p : mesh.position) mean += p / 8;
        const Vec3 expected = motion.at(Real(f - 1) / 24).to_world(centre);
        EXPECT_LT((mean - expected).norm(), 1e-5) << "frame " << f;
        const auto meta =
            surfacing::read_vdb_metadata(frame_path(shot / "export", "fluids", f, "vdb"));
        ASSERT_TRUE(meta.count("tide_obstacle_paddle_matrix")) << "frame " << f;
        std::istringstream numbers(meta.at("tide_obstacle_paddle_matrix"));
        double m[16];
        for (double& v : m) numbers >> v;
        for (int r = 0; r < 3; ++r)  // the matrix takes the box's centre where it goes
            EXPECT_NEAR(m[4 * r] * 0.2 + m[4 * r + 1] * 0.15 + m[4 * r + 2] * 0.1 + m[4 * r + 3],
                        double(expected[r]), 1e-5)
                << "frame " << f;
    }
    EXPECT_TRUE(fs::exists(shot / "export" / "obstacle_paddle.pvd"));
}

TEST(Blender, AMovingObstacleIsImportedAsAnObjectKeyedToEveryFramesPose) {
    if (!have("blender")) GTEST_SKIP() << "blender is not installed (apt-get install blender)";
    const fs::path shot = tiny_paddle_shot();
    const auto dir = temp_dir("blender_paddle");
    const std::string blend = (dir / "shot.blend").string();
    std::string cmd = "blender -b --factory-startup -P " + std::string(TIDE_SOURCE_DIR) +
                      "/tools/blender/import_tide.py -- " + shot.string() + " --save " + blend +
                      " >" + (dir / "import.txt").string() + " 2>&1";
    ASSERT_EQ(std::system(cmd.c_str()), 0) << read_text_file(dir / "import.txt");
    EXPECT_NE(read_text_file(dir / "import.txt").find("\"obstacles\": {\"paddle\": \"rigid\"}"),
              std::string::npos)
        << read_text_file(dir / "import.txt");
    // The paddle's transform in Blender at frame 5 is the one the simulation wrote for it.
    cmd = "blender -b " + blend +
          " --python-expr 'import bpy, json; bpy.context.scene.frame_set(5); "
          "o = bpy.data.objects[\"paddle\"]; "
          "print(\"POSE\", json.dumps([v for row in o.matrix_basis for v in row]))' >" +
          (dir / "pose.txt").string() + " 2>&1";
    ASSERT_EQ(std::system(cmd.c_str()), 0) << read_text_file(dir / "pose.txt");
    const std::string out = read_text_file(dir / "pose.txt");
    const auto at = out.find("POSE ");
    ASSERT_NE(at, std::string::npos) << out;
    const Json blender = Json::parse(out.substr(at + 5, out.find('\n', at) - at - 5));
    const Json written = Json::parse(read_text_file(shot / "sim" / "obstacles_0005.json"));
    const Json& matrix = written["obstacles"]["paddle"]["matrix"];
    ASSERT_EQ(blender.size(), 16u);
    double worst = 0, turn = 0;
    for (std::size_t k = 0; k < 16; ++k)
        worst = std::max(worst, std::abs(blender[k].get<double>() - matrix[k].get<double>()));
    turn = std::abs(matrix[2].get<double>());  // the paddle has turned by frame 5
    EXPECT_LT(worst, 1e-6);
    EXPECT_GT(turn, 0.01);
}

}  // namespace
}  // namespace tide::pipelines

namespace tide::pipelines {
namespace {

TEST(Warnings, EveryPresetIsQuietAndLikelyMistakesAreExplained) {
    for (const auto& preset : list_presets()) {
        Shot shot(load_scene(preset.name), test::temp_dir("warn_" + preset.name));
        EXPECT_TRUE(shot.warnings().empty()) << preset.name << ": " << shot.warnings().front();
    }
    Shot odd(
        load_scene(kTinySph, {"simulate.sound_speed=1", "time.dt_max=0.5", "gravity=[0,-98.1,0]",
                              "surface.voxel_size=0.05", "simulate.fluids[0].density=1"}),
        test::temp_dir("warn_odd"));
    std::string all;
    for (const auto& w : odd.warnings()) all += w + "\n";
    for (const char* path : {"/simulate/sound_speed", "/time/dt_max", "/gravity",
                             "/surface/voxel_size", "/simulate/fluids/0/density"})
        EXPECT_NE(all.find(std::string("tiny_sph.json: ") + path), std::string::npos)
            << path << " in\n"
            << all;
    EXPECT_NE(all.find("10 times Earth's"), std::string::npos) << all;
    Shot colliding(load_scene("two_blobs", {"simulate.pressure=dfsph"}),
                   test::temp_dir("warn_dfsph"));
    ASSERT_EQ(colliding.warnings().size(), 1u);
    EXPECT_NE(colliding.warnings()[0].find("two_blobs.json: /simulate/pressure: dfsph"),
              std::string::npos)
        << colliding.warnings()[0];
}

}  // namespace
}  // namespace tide::pipelines
