// The stage executables and the driver as a user runs them: incremental re-runs, exact
// resume after SIGKILL, and errors that are one line with a distinct exit code.
#include <gtest/gtest.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <fstream>
#include <map>
#include <thread>

#include "core/files.h"
#include "core/image.h"
#include "core/ply.h"
#include "pipelines/follower.h"
#include "pipelines/manifest.h"
#include "pipelines/scene.h"
#include "render/render.h"
#include "support/shot_runner.h"

namespace tide {
namespace {

using namespace test;

std::map<std::string, fs::file_time_type> mtimes(const fs::path& shot, const std::string& stage) {
    std::map<std::string, fs::file_time_type> t;
    for (auto& e : fs::directory_iterator(shot / stage))
        if (e.is_regular_file()) t[e.path().filename().string()] = e.last_write_time();
    return t;
}

TEST(EndToEnd, RunWritesEveryStageAndTheMovie) {
    auto shot = temp_dir("run");
    Result r = run("tide", "run " + kTiny + " --out " + shot.string());
    ASSERT_EQ(r.code, 0) << r.err;
    for (int f = 1; f <= 10; ++f) {
        EXPECT_TRUE(fs::exists(frame_path(shot / "sim", "particles", f, "ply")));
        EXPECT_TRUE(fs::exists(frame_path(shot / "surface", "liquid", f, "ply")));
        EXPECT_TRUE(fs::exists(frame_path(shot / "render", "frame", f, "png")));
    }
    EXPECT_GT(fs::file_size(shot / "tiny.mp4"), 1000u);
    EXPECT_TRUE(fs::exists(shot / "manifest.json"));
    // The contact sheet: the 10 frames in rows of 4 cells 320 pixels wide.
    const Image sheet = read_png(shot / "tiny_sheet.png");
    EXPECT_EQ(sheet.width, 6 + 4 * (320 + 6));
    // No temporary files are left behind.
    for (auto& e : fs::recursive_directory_iterator(shot))
        EXPECT_EQ(e.path().extension() == ".tmp", false) << e.path();
}

TEST(EndToEnd, ChangedParametersRecomputeExactlyTheStagesTheyAffect) {
    auto shot = temp_dir("incremental");
    const std::string base = kTiny + " --out " + shot.string() + " --set time.frames=4";
    ASSERT_EQ(run("tide", "run " + base).code, 0);
    auto sim0 = mtimes(shot, "sim"), surf0 = mtimes(shot, "surface"), ren0 = mtimes(shot, "render");

    // Unchanged: nothing is rewritten.
    ASSERT_EQ(run("tide", "run " + base).code, 0);
    EXPECT_EQ(mtimes(shot, "sim"), sim0);
    EXPECT_EQ(mtimes(shot, "surface"), surf0);
    EXPECT_EQ(mtimes(shot, "render"), ren0);

    // A render parameter re-renders only.
    ASSERT_EQ(run("tide", "run " + base + " render.samples=2").code, 0);
    EXPECT_EQ(mtimes(shot, "sim"), sim0);
    EXPECT_EQ(mtimes(shot, "surface"), surf0);
    auto ren1 = mtimes(shot, "render");
    for (auto& [name, t] : ren1) EXPECT_NE(t, ren0[name]) << name;

    // A solver parameter re-runs the simulation; every frame after the initial state (which
    // the density does not change) is surfaced and rendered again.
    ASSERT_EQ(run("tide", "run " + base + " render.samples=2 simulate.density=900").code, 0);
    for (auto& [name, t] : mtimes(shot, "sim"))
        if (name.rfind("particles_", 0) == 0) {
            EXPECT_NE(t, sim0[name]) << name;
        }
    auto surf2 = mtimes(shot, "surface"), ren2 = mtimes(shot, "render");
    EXPECT_EQ(surf2["liquid_0001.ply"], surf0["liquid_0001.ply"]);
    EXPECT_EQ(ren2["frame_0001.png"], ren1["frame_0001.png"]);
    for (int f = 2; f <= 4; ++f) {
        auto mesh = frame_path("", "liquid", f, "ply").string();
        auto png = frame_path("", "frame", f, "png").string();
        EXPECT_NE(surf2[mesh], surf0[mesh]) << mesh;
        EXPECT_NE(ren2[png], ren1[png]) << png;
    }
}

/// The simulate stage's records of a shot: how many frames are done.
int frames_simulated(const fs::path& shot) {
    return pipelines::Manifest(shot).frames_done("simulate");
}

/// Between two listings of a folder, `rewritten` alone was written again.
void expect_only_rewritten(const std::map<std::string, fs::file_time_type>& before,
                           const std::map<std::string, fs::file_time_type>& after,
                           const std::string& rewritten) {
    ASSERT_EQ(before.size(), after.size());
    for (const auto& [name, t] : after)
        if (name == rewritten)
            EXPECT_NE(t, before.at(name)) << name;
        else
            EXPECT_EQ(t, before.at(name)) << name;
}

TEST(EndToEnd, ALookTrialOnAFrameRangeRendersExactlyThoseFramesAndForgetsNothing) {
    auto shot = temp_dir("trial");
    const std::string base = kTiny + " --out " + shot.string() + " --set time.frames=6";
    ASSERT_EQ(run("tide", "run " + base).code, 0);
    auto sim0 = mtimes(shot, "sim"), surf0 = mtimes(shot, "surface"), ren0 = mtimes(shot, "render");
    const auto movie0 = fs::last_write_time(shot / "tiny.mp4");
    const std::string frame3 = hash_file(shot / "render" / "frame_0003.png");

    // Frame 3 with another look: only its picture is made again; the simulation, whose
    // checkpoints of frame 3 are long pruned, is neither re-run nor forgotten.
    Result trial = run("tide", "run " + base + " render.samples=2 --frames 3");
    ASSERT_EQ(trial.code, 0) << trial.err;
    EXPECT_EQ(mtimes(shot, "sim"), sim0);
    EXPECT_EQ(mtimes(shot, "surface"), surf0);
    EXPECT_EQ(frames_simulated(shot), 6);
    const auto ren1 = mtimes(shot, "render");
    expect_only_rewritten(ren0, ren1, "frame_0003.png");
    EXPECT_NE(hash_file(shot / "render" / "frame_0003.png"), frame3);
    // The movie is not re-encoded from pictures of two looks.
    EXPECT_EQ(fs::last_write_time(shot / "tiny.mp4"), movie0);
    EXPECT_EQ(pipelines::Manifest(shot).frames_done("render"), 6);

    // Back to the shot's look: frame 3 alone is rendered again, as it was; the movie, made
    // of the same pictures, is up to date.
    ASSERT_EQ(run("tide", "run " + base).code, 0);
    EXPECT_EQ(mtimes(shot, "sim"), sim0);
    expect_only_rewritten(ren1, mtimes(shot, "render"), "frame_0003.png");
    EXPECT_EQ(hash_file(shot / "render" / "frame_0003.png"), frame3);
    EXPECT_EQ(fs::last_write_time(shot / "tiny.mp4"), movie0);
}

TEST(EndToEnd, EachFrameIsRenderedBesideTheSimulationAndNotAgainAfterIt) {
    const auto dir = temp_dir("follower");
    pipelines::Shot shot(pipelines::load_scene(kTiny, {"time.frames=5"}), dir);
    shot.lock_shot(FileLock::Mode::exclusive);
    const pipelines::StageOptions options;
    std::vector<int> rendered_before_next;
    {
        pipelines::FrameFollower follower(shot, options);
        pipelines::StageOptions sim = options;
        // The simulation waits after each frame (leaving the cores to the follower) until
        // that frame's picture is on disk, or at most a minute.
        sim.frame_simulated = [&](int f) {
            follower.simulated(f);
            const auto png = frame_path(dir / "render", "frame", f, "png");
            const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(60);
            while (!fs::exists(png) && std::chrono::steady_clock::now() < deadline)
                std::this_thread::sleep_for(std::chrono::milliseconds(5));
            if (fs::exists(png)) rendered_before_next.push_back(f);
        };
        shot.simulate(sim);
    }
    EXPECT_EQ(rendered_before_next, (std::vector<int>{1, 2, 3, 4, 5}));
    // The stages after the simulation find every frame made and recorded.
    shot.reload_manifest();
    const auto surfaces = mtimes(dir, "surface"), frames = mtimes(dir, "render");
    shot.surface(options);
    shot.render(options);
    EXPECT_EQ(mtimes(dir, "surface"), surfaces);
    EXPECT_EQ(mtimes(dir, "render"), frames);
    EXPECT_EQ(shot.plan(options).render, std::vector<int>{});
}

TEST(EndToEnd, ACopiedShotFolderRendersAFrameWithoutSimulatingAgain) {
    auto shot = temp_dir("original"), copy = temp_dir("copy");
    const std::string scene = kTiny + " --set time.frames=6";
    ASSERT_EQ(run("tide", "run " + scene + " --out " + shot.string()).code, 0);
    fs::remove_all(copy);
    fs::copy(shot, copy, fs::copy_options::recursive);
    auto sim0 = mtimes(copy, "sim"), surf0 = mtimes(copy, "surface");
    Result r =
        run("tide", "run " + scene + " render.samples=2 --out " + copy.string() + " --frames 5");
    ASSERT_EQ(r.code, 0) << r.err;
    EXPECT_EQ(mtimes(copy, "sim"), sim0);
    EXPECT_EQ(mtimes(copy, "surface"), surf0);
    EXPECT_EQ(frames_simulated(copy), 6);
    // Frame 5 of the copy has the new look; the original keeps its own.
    EXPECT_NE(shot_files(shot).at("render/frame_0005.png"),
              shot_files(copy).at("render/frame_0005.png"));
}

TEST(EndToEnd, PathTracedShotWritesPngAndLinearExr) {
    const auto names = render::backend_names();
    if (std::find(names.begin(), names.end(), "embree") == names.end())
        GTEST_SKIP() << "this build has no Embree backend";
    auto shot = temp_dir("embree");
    const std::string args = "run " + kTiny + " --out " + shot.string() +
                             " --set time.frames=2 render.backend=embree render.exr=true "
                             "render.samples=16 'render.materials.liquid=\"honey\"'";
    Result r = run("tide", args);
    ASSERT_EQ(r.code, 0) << r.err;
    for (int f = 1; f <= 2; ++f) {
        const auto png = frame_path(shot / "render", "frame", f, "png");
        const auto exr = frame_path(shot / "render", "frame", f, "exr");
        ASSERT_TRUE(fs::exists(png) && fs::exists(exr)) << f;
        const Image img = read_png(png);
        EXPECT_EQ(img.width, 96);
        // 3 float channels per pixel plus the header and line offsets.
        EXPECT_GT(fs::file_size(exr), std::uintmax_t(96 * 64 * 12));
        std::ifstream in(exr, std::ios::binary);
        std::int32_t magic = 0;
        in.read(reinterpret_cast<char*>(&magic), 4);
        EXPECT_EQ(magic, 20000630);
    }
    // A preset frame against its committed reference: at most 3 % of pixels off by more
    // than 24/255 (the noise of 4 paths a pixel decorrelates between compilers and
    // precisions: clang's float build differs in 2.3 %).
    const fs::path ref = std::string(TIDE_TEST_DATA) + "/embree_tiny_reference.png";
    const Image frame = read_png(frame_path(shot / "render", "frame", 2, "png"));
    if (std::getenv("TIDE_UPDATE_REFERENCES")) {
        write_png(ref, frame);
        GTEST_SKIP() << "reference rewritten: " << ref;
    }
    const ImageDifference diff = compare_images(frame, read_png(ref), 24);
    EXPECT_LE(diff.fraction_above, 0.03) << "max difference " << diff.max_difference;
}

TEST(EndToEnd, APathTracedShotWritesItsLayersAndThePreviewLeavesThemOut) {
    const auto names = render::backend_names();
    if (std::find(names.begin(), names.end(), "embree") == names.end())
        GTEST_SKIP() << "this build has no Embree backend";
    auto shot = temp_dir("layers");
    const std::string layers =
        " --set time.frames=1 "
        "'render.aovs=[\"albedo\",\"normal\",\"depth\",\"object_id\",\"motion\"]' "
        "render.denoise=true render.samples=4 render.backend=";
    Result r = run("tide", "run " + kTiny + " --out " + shot.string() + layers + "embree");
    ASSERT_EQ(r.code, 0) << r.err;
    const auto exr = frame_path(shot / "render", "frame", 1, "exr");
    ASSERT_TRUE(fs::exists(exr));
    std::ifstream in(exr, std::ios::binary);
    const std::string bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    // The header's channel list, in the format's alphabetical order, then 13 floats a pixel.
    std::size_t at = 0;
    for (const char* name : {"B", "G", "N.X", "N.Y", "N.Z", "R", "Z", "albedo.B", "albedo.G",
                             "albedo.R", "id", "motion.u", "motion.v"}) {
        const std::size_t found = bytes.find(std::string(name) + '\0' + '\2', at);
        ASSERT_NE(found, std::string::npos) << name;
        at = found + 1;
    }
    EXPECT_GT(bytes.size(), std::size_t(96 * 64 * 13 * 4));
    EXPECT_LT(bytes.size(), std::size_t(96 * 64 * 13 * 4 + 64 * 8 * 3 + 4096));
    // The preview has no layers: the shot renders, says so once, and writes no EXR.
    auto preview = temp_dir("layers_preview");
    r = run("tide", "run " + kTiny + " --out " + preview.string() + layers + "osmesa");
    ASSERT_EQ(r.code, 0) << r.err;
    EXPECT_NE(r.err.find("/render/aovs"), std::string::npos) << r.err;
    EXPECT_TRUE(fs::exists(frame_path(preview / "render", "frame", 1, "png")));
    EXPECT_FALSE(fs::exists(frame_path(preview / "render", "frame", 1, "exr")));
}

TEST(EndToEnd, ImplicitSurfaceIsRayTracedFromTheParticles) {
    const std::string tiny = std::string(TIDE_TEST_DATA) + "/tiny_viscous.json";
    auto shot = temp_dir("implicit");
    // The preview draws the particles as spheres; the path tracer ray traces the field.
    for (const char* backend : {"osmesa", "embree"}) {
        const auto names = render::backend_names();
        if (std::find(names.begin(), names.end(), backend) == names.end()) continue;
        Result r = run(
            "tide", "run " + tiny + " --out " + shot.string() + " --set render.backend=" + backend);
        ASSERT_EQ(r.code, 0) << backend << ": " << r.err;
        for (int f = 1; f <= 8; ++f)
            EXPECT_TRUE(fs::exists(frame_path(shot / "render", "frame", f, "png"))) << f;
        EXPECT_FALSE(fs::exists(frame_path(shot / "surface", "honey", 1, "ply")));
    }
    // The frames carry the collision history.
    const ParticleSet last = read_particles_ply(frame_path(shot / "sim", "particles", 8, "ply"));
    EXPECT_TRUE(last.has_scalar("contact_time") && last.has_scalar("stuck"));
}

TEST(EndToEnd, StagesRunAloneGiveTheDriversFiles) {
    auto a = temp_dir("driver"), b = temp_dir("stages");
    const std::string opts = kTiny + " --set time.frames=3 --out ";
    ASSERT_EQ(run("tide", "run " + opts + a.string()).code, 0);
    ASSERT_EQ(run("tide-sim", opts + b.string()).code, 0);
    ASSERT_EQ(run("tide-surface", opts + b.string()).code, 0);
    ASSERT_EQ(run("tide-render", opts + b.string()).code, 0);
    EXPECT_EQ(shot_files(a), shot_files(b));
}

TEST(EndToEnd, AShotSimulatedToItsFirstFrameOnlyGoesOnLater) {
    // Frame 1 is the initial state: a run of it alone takes no step and records no solver
    // time, and the manifest it leaves must still read.
    auto shot = temp_dir("first_frame");
    const std::string opts = kTiny + " --set time.frames=3 --out " + shot.string();
    ASSERT_EQ(run("tide-sim", opts + " --frames 1").code, 0);
    const Result r = run("tide-sim", opts);
    EXPECT_EQ(r.code, 0) << r.err;
}

/// Starts `tide run`, sends `signal` once `marker` exists, then runs it again to the end.
/// Returns the interrupted run's exit status.
int kill_and_resume(const fs::path& shot, const fs::path& marker, int signal = SIGKILL,
                    const std::string& scene = kTiny) {
    pid_t pid = fork();
    if (pid < 0) throw std::runtime_error("fork failed");
    if (pid == 0) {
        std::string tide = kBin + "/tide";
        execl(tide.c_str(), tide.c_str(), "run", scene.c_str(), "--out", shot.c_str(), "--progress",
              "none", "--quiet", "--threads", "1", static_cast<char*>(nullptr));
        _exit(127);
    }
    auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(120);
    while (!fs::exists(marker) && std::chrono::steady_clock::now() < deadline)
        std::this_thread::sleep_for(std::chrono::microseconds(200));
    kill(pid, signal);
    int status = 0;
    waitpid(pid, &status, 0);
    Result r = run("tide", "run " + scene + " --out " + shot.string());
    EXPECT_EQ(r.code, 0) << r.err;
    return status;
}

TEST(EndToEnd, KilledRunResumesToIdenticalFiles) {
    auto reference = temp_dir("reference");
    ASSERT_EQ(run("tide", "run " + kTiny + " --out " + reference.string()).code, 0);
    auto expected = shot_files(reference);
    // Kill once inside the simulation and once inside rendering.
    for (const char* marker : {"sim/particles_0004.ply", "render/frame_0003.png"}) {
        auto shot = temp_dir("killed");
        kill_and_resume(shot, shot / marker);
        auto got = shot_files(shot);
        // Checkpoints older than the last two are pruned either way; compare the frames.
        for (auto& [name, hash] : expected) {
            if (name.find("checkpoint") != std::string::npos) continue;
            ASSERT_TRUE(got.count(name)) << name << " missing after kill at " << marker;
            EXPECT_EQ(got[name], hash) << name << " differs after kill at " << marker;
        }
    }
}

/// Every file of `reference` but the checkpoints is in `shot` with the same content.
void expect_same_files_after_kill(const fs::path& reference, const fs::path& shot) {
    auto expected = shot_files(reference), got = shot_files(shot);
    for (auto& [name, hash] : expected) {
        if (name.find("checkpoint") != std::string::npos) continue;
        ASSERT_TRUE(got.count(name)) << name << " missing after the kill";
        EXPECT_EQ(got[name], hash) << name << " differs after the kill";
    }
}

/// `scene` run uninterrupted, then run again and SIGKILLed while it simulates frame 3 and
/// resumed: every file of the first run is in the second with the same content. Returns the
/// uninterrupted shot.
fs::path expect_resumes_identically_after_sigkill(const std::string& scene,
                                                  const std::string& name) {
    auto reference = temp_dir(name + "_reference");
    Result r = run("tide", "run " + scene + " --out " + reference.string());
    EXPECT_EQ(r.code, 0) << r.err;
    auto shot = temp_dir(name + "_killed");
    kill_and_resume(shot, shot / "sim/particles_0003.ply", SIGKILL, scene);
    expect_same_files_after_kill(reference, shot);
    return reference;
}

TEST(EndToEnd, MacLiquidShotResumesToIdenticalFiles) {
    // The MAC liquid coupled to a ball through every stage, killed mid-simulation while its
    // nozzle is open: markers, grid, nodes, emitted and reseeded markers all come back from
    // the checkpoint, and the ball's mesh is written and rendered with the liquid.
    const fs::path reference = expect_resumes_identically_after_sigkill(kTinyMac, "mac");
    EXPECT_GT(fs::file_size(reference / "tiny_mac.mp4"), 1000u);
    EXPECT_TRUE(fs::exists(frame_path(reference / "sim", "solid_ball", 8, "ply")));
}

TEST(EndToEnd, AShotWithAMovingObstacleResumesToIdenticalFiles) {
    // A paddle sweeping and turning through the liquid, killed mid-simulation: its pose is a
    // function of the time alone, and the MAC liquid's cells and faces follow it from the
    // checkpoint as they did without the kill.
    expect_resumes_identically_after_sigkill(kTinyPaddle, "paddle");
}

TEST(EndToEnd, AnSphShotWithAMovingObstacleResumesToIdenticalFiles) {
    // The paddle through a dfsph pool, killed mid-simulation: the paddle's sites are sampled
    // at its first key's pose whatever the time the solver starts at, and the warm starts'
    // last step length comes back from the checkpoint, so the resumed frames are the same.
    expect_resumes_identically_after_sigkill(std::string(TIDE_TEST_DATA) + "/tiny_sph_paddle.json",
                                             "sph_paddle");
}

TEST(EndToEnd, ViscousShotResumesToIdenticalFiles) {
    // Kim 2000's particles, their glue states and collision history come back from the
    // checkpoint: the frames after a SIGKILL equal an uninterrupted run's, bit for bit.
    expect_resumes_identically_after_sigkill(std::string(TIDE_TEST_DATA) + "/tiny_viscous.json",
                                             "viscous");
}

TEST(EndToEnd, TwoFluidShotHasAMeshPerFluidAndResumesExactly) {
    // Mao & Yang's two fluids: one surface per fluid; after a SIGKILL the resumed frames
    // equal an uninterrupted run's, bit for bit.
    const fs::path reference = expect_resumes_identically_after_sigkill(
        std::string(TIDE_TEST_DATA) + "/tiny_sph.json", "sph");
    for (const char* fluid : {"white", "yolk"}) {
        const TriangleMesh mesh = read_mesh_ply(frame_path(reference / "surface", fluid, 6, "ply"));
        EXPECT_GT(mesh.triangles.size(), 100u) << fluid;
    }
}

TEST(EndToEnd, ATrackingCameraFollowsItsFluidFromTheViewAsWritten) {
    // The white blob moves at 1 m/s: a camera that follows it (no smoothing) shows frame 1 as
    // the fixed camera does and the later frames from elsewhere; the sim is shared.
    const std::string tiny = std::string(TIDE_TEST_DATA) + "/tiny_sph.json";
    auto fixed = temp_dir("camera_fixed");
    ASSERT_EQ(run("tide", "run " + tiny + " --out " + fixed.string()).code, 0);
    auto tracked = temp_dir("camera_tracked");
    Result r = run("tide", "run " + tiny + " --out " + tracked.string() +
                               " --set render.camera.track=white" +
                               " --set render.camera.track_smoothing=0");
    ASSERT_EQ(r.code, 0) << r.err;
    auto image = [](const fs::path& shot, int f) {
        return read_png(frame_path(shot / "render", "frame", f, "png")).rgba;
    };
    EXPECT_EQ(image(fixed, 1), image(tracked, 1));
    EXPECT_NE(image(fixed, 6), image(tracked, 6));

    Result bad = run("tide", "run " + tiny + " --out " + temp_dir("camera_bad").string() +
                                 " --set render.camera.track=whites");
    EXPECT_NE(bad.code, 0);
    EXPECT_NE(bad.err.find("/render/camera/track"), std::string::npos) << bad.err;
    EXPECT_NE(bad.err.find("white, yolk"), std::string::npos) << bad.err;
}

TEST(EndToEnd, AFrameThatShowsNoLiquidIsReportedAndListed) {
    // The camera turned away from the blobs: every frame warns and is listed in the
    // manifest, so a sheet with nothing on it does not pass unnoticed.
    const std::string tiny = std::string(TIDE_TEST_DATA) + "/tiny_sph.json";
    auto shot = temp_dir("camera_away");
    Result r = run("tide", "run " + tiny + " --out " + shot.string() +
                               " --set render.camera.look_at=[0,0.1,1]");
    ASSERT_EQ(r.code, 0) << r.err;
    EXPECT_NE(r.err.find("no liquid or solid is in the camera's view"), std::string::npos) << r.err;
    const pipelines::Manifest manifest(shot);
    const Json* render = manifest.stage_data_if("render");
    ASSERT_NE(render, nullptr);
    ASSERT_TRUE(render->contains("frames_out_of_view")) << render->dump();
    const Json* frames = &(*render)["frames_out_of_view"];
    EXPECT_EQ(frames->size(), 6u) << frames->dump();
}

TEST(EndToEnd, SigtermStopsAfterTheFrameAndResumesExactly) {
    auto reference = temp_dir("reference_term");
    ASSERT_EQ(run("tide", "run " + kTiny + " --out " + reference.string()).code, 0);
    auto shot = temp_dir("terminated");
    int status = kill_and_resume(shot, shot / "sim/particles_0003.ply", SIGTERM);
    // Either stopped cleanly between frames (130) or finished before the signal landed.
    ASSERT_TRUE(WIFEXITED(status)) << "status " << status;
    EXPECT_TRUE(WEXITSTATUS(status) == 130 || WEXITSTATUS(status) == 0) << WEXITSTATUS(status);
    auto got = shot_files(shot);
    for (auto& [name, hash] : shot_files(reference))
        if (name.find("checkpoint") == std::string::npos) {
            EXPECT_EQ(got[name], hash) << name;
        }
}

/// Mounts a tmpfs of `size` (e.g. "300k") on `dir`; false where that is not allowed.
bool mount_tmpfs(const fs::path& dir, const std::string& size) {
    const std::string cmd =
        "mount -t tmpfs -o size=" + size + " tmpfs " + dir.string() + " 2>/dev/null";
    return geteuid() == 0 && std::system(cmd.c_str()) == 0;
}

TEST(EndToEnd, DiskFullStopsWithOneLineAndKeepsEveryEarlierFrame) {
    // A 300 kB tmpfs fills during surfacing (the whole shot takes about 650 kB).
    auto mount_point = temp_dir("full");
    if (!mount_tmpfs(mount_point, "300k")) GTEST_SKIP() << "mounting a small tmpfs needs root";
    const fs::path shot = mount_point / "shot";
    Result r = run("tide", "run " + kTiny + " --out " + shot.string());
    EXPECT_EQ(r.code, 3) << r.err;
    EXPECT_NE(r.err.find("disk full"), std::string::npos) << r.err;
    EXPECT_EQ(std::count(r.err.begin(), r.err.end(), '\n'), 1) << r.err;
    // Every frame written before is whole, and no temporary file is left behind.
    int frames = 0;
    for (auto& e : fs::recursive_directory_iterator(shot)) {
        EXPECT_NE(e.path().extension(), ".tmp") << e.path();
        if (e.path().parent_path().filename() == "checkpoint") continue;
        if (e.path().extension() == ".ply") {
            EXPECT_NO_THROW(read_particles_ply(e.path())) << e.path();
            ++frames;
        }
    }
    EXPECT_GE(frames, 10);  // the simulation's frames at least
    std::system(("umount " + mount_point.string()).c_str());
}

TEST(EndToEnd, AReadOnlyShotFolderStopsWithOneLineAndKeepsEveryFrame) {
    // Frames 1-4 are made, then the file system turns read-only (as a full quota or a
    // remounted disk does): the next run says so in one line and loses nothing.
    auto mount_point = temp_dir("readonly");
    if (!mount_tmpfs(mount_point, "4m"))
        GTEST_SKIP() << "mounting a tmpfs needs root (chmod does not stop root)";
    const fs::path shot = mount_point / "shot";
    ASSERT_EQ(run("tide", "run " + kTiny + " --out " + shot.string() + " --frames 1-4").code, 0);
    const auto before = shot_files(shot);
    ASSERT_EQ(std::system(("mount -o remount,ro " + mount_point.string()).c_str()), 0);
    Result r = run("tide", "run " + kTiny + " --out " + shot.string());
    EXPECT_EQ(r.code, 3) << r.err;
    EXPECT_NE(r.err.find("Read-only file system"), std::string::npos) << r.err;
    EXPECT_NE(r.err.find(shot.string()), std::string::npos) << r.err;
    EXPECT_EQ(std::count(r.err.begin(), r.err.end(), '\n'), 1) << r.err;
    EXPECT_EQ(shot_files(shot), before);
    std::system(("mount -o remount,rw " + mount_point.string()).c_str());
    // Writable again, the run resumes and completes.
    EXPECT_EQ(run("tide", "run " + kTiny + " --out " + shot.string()).code, 0);
    EXPECT_TRUE(fs::exists(shot / "tiny.mp4"));
    std::system(("umount " + mount_point.string()).c_str());
}

TEST(EndToEnd, ASecondWriterOfAShotIsRefused) {
    auto shot = temp_dir("locked");
    fs::create_directories(shot);
    FileLock held(shot / ".lock");
    Result r = run("tide", "run " + kTiny + " --out " + shot.string());
    EXPECT_EQ(r.code, 3);
    EXPECT_NE(r.err.find("another tide process"), std::string::npos) << r.err;
}

TEST(EndToEnd, ErrorsAreOneLineWithADistinctExitCode) {
    auto shot = temp_dir("errors");
    Result bad_key =
        run("tide", "run " + kTiny + " --out " + shot.string() + " --set simulate.stifness=1");
    EXPECT_EQ(bad_key.code, 2);
    EXPECT_NE(bad_key.err.find("/simulate/stifness"), std::string::npos) << bad_key.err;
    EXPECT_EQ(std::count(bad_key.err.begin(), bad_key.err.end(), '\n'), 1) << bad_key.err;

    // Too big for the memory budget: refused before any work, with the estimate.
    Result big = run("tide", "run " + kTinyMac + " --out " + temp_dir("big").string() +
                                 " --set limits.memory_gb=0.00001");
    EXPECT_EQ(big.code, 2) << big.err;
    EXPECT_NE(big.err.find("memory budget"), std::string::npos) << big.err;
    EXPECT_EQ(std::count(big.err.begin(), big.err.end(), '\n'), 1) << big.err;

    Result missing = run("tide", "run /nonexistent.json");
    EXPECT_EQ(missing.code, 3) << missing.err;

    Result no_sim = run("tide-render", kTiny + " --out " + temp_dir("nosim").string());
    EXPECT_EQ(no_sim.code, 3) << no_sim.err;
    EXPECT_NE(no_sim.err.find("tide-sim"), std::string::npos) << no_sim.err;

    // A blow-up keeps the frames written before it.
    auto blown = temp_dir("blown");
    Result unstable =
        run("tide", "run " + kTiny + " --out " + blown.string() + " --set time.max_substeps=30");
    EXPECT_EQ(unstable.code, 4) << unstable.err;
    EXPECT_NE(unstable.err.find("frame 2"), std::string::npos) << unstable.err;
    // It names the checkpoint the next run resumes from, and that checkpoint is there.
    const fs::path checkpoint = blown / "sim" / "checkpoint" / "state_0001.bin";
    EXPECT_NE(unstable.err.find("resumes from " + checkpoint.string()), std::string::npos)
        << unstable.err;
    EXPECT_TRUE(fs::exists(checkpoint));
    EXPECT_TRUE(fs::exists(blown / "sim" / "particles_0001.ply"));
}

TEST(EndToEnd, ListAndValidate) {
    Result list = run("tide", "list", false);
    EXPECT_EQ(list.code, 0);
    Result valid = run("tide", "validate " + kTiny + " --out " + temp_dir("validate").string());
    EXPECT_EQ(valid.code, 0) << valid.err;
}

TEST(EndToEnd, StatusReportsFramesPerStage) {
    auto shot = temp_dir("info");
    ASSERT_EQ(run("tide", "run " + kTiny + " --out " + shot.string() + " --frames 1-3").code, 0);
    Result status = run("tide", "status " + shot.string(), false);
    ASSERT_EQ(status.code, 0) << status.err;
    std::string s = status.out;
    //                       stage      done running pending failed missing
    EXPECT_NE(s.find("simulate       3       0       0      0       7"), std::string::npos) << s;
    EXPECT_NE(s.find("render         3       0       0      0       7"), std::string::npos) << s;
    EXPECT_NE(s.find("movie:  not encoded"), std::string::npos) << s;
    EXPECT_EQ(s.find("now:"), std::string::npos) << s;  // nothing holds the shot
    // A frame that failed is counted and explained.
    {
        pipelines::Manifest m(shot);
        m.set_failed("render", 4, "render: frame 4: out of memory");
        m.save();
    }
    s = run("tide", "status " + shot.string(), false).out;
    EXPECT_NE(s.find("render         3       0       0      1       6"), std::string::npos) << s;
    EXPECT_NE(s.find("failed: render frame 4: render: frame 4: out of memory"), std::string::npos)
        << s;
    // While a local run holds the shot, status says so; `info` is the same command.
    {
        FileLock held(shot / ".lock");
        s = run("tide", "info " + shot.string(), false).out;
        EXPECT_NE(s.find("now:    a `tide run` is writing this shot"), std::string::npos) << s;
    }
    EXPECT_EQ(run("tide", "status " + (shot / "absent").string(), false).code, 3);
}

}  // namespace
}  // namespace tide
