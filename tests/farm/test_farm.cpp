// The farm: the manifest that many tasks fill at once, the sbatch scripts, and whole shots
// run through a real Slurm on this host (munged, slurmctld and two slurmd, started by
// tools/slurm/local_slurm.sh and stopped by PID at the end).
#include <gtest/gtest.h>

#include <chrono>
#include <fstream>
#include <thread>

#include "core/files.h"
#include "core/image.h"
#include "pipelines/farm.h"
#include "pipelines/manifest.h"
#include "pipelines/process.h"
#include "support/shot_runner.h"

namespace tide {
namespace {

using namespace test;
using pipelines::FrameRecord;
using pipelines::Manifest;

TEST(FrameSpec, CompressesRunsAndParsesBack) {
    const std::vector<int> frames = {1, 2, 3, 5, 7, 8, 9, 10, 12};
    EXPECT_EQ(pipelines::frame_spec(frames), "1-3,5,7-10,12");
    EXPECT_EQ(pipelines::parse_frame_spec("1-3,5,7-10,12"), frames);
    EXPECT_EQ(pipelines::parse_frame_spec("4-6%2"), (std::vector<int>{4, 5, 6}));
    EXPECT_TRUE(pipelines::frame_spec({}).empty());
    EXPECT_THROW(pipelines::parse_frame_spec("a-b"), IoError);
}

TEST(ManifestMerge, ProcessesThatStartAStageTogetherKeepEachOthersFrames) {
    auto dir = temp_dir("manifest_merge");
    // Two tasks load the manifest before either saves, as two array tasks do.
    Manifest a(dir), b(dir);
    a.begin_stage("render", "key1");
    b.begin_stage("render", "key1");
    a.set_frame("render", 1, {"in1", "out1", 0.5});
    b.set_frame("render", 2, {"in2", "out2", 0.5});
    b.set_failed("render", 3, "render: frame 3: disk full");
    a.save();
    b.save();
    Manifest c(dir);
    EXPECT_TRUE(c.frame("render", 1));
    EXPECT_TRUE(c.frame("render", 2));
    ASSERT_NE(c.frame_entry("render", 3), nullptr);
    EXPECT_EQ(c.frame_entry("render", 3)->value("status", ""), "failed");
    EXPECT_EQ(c.frames_done("render"), 2);
    // Saving also shows each process what the others wrote.
    EXPECT_TRUE(b.frame("render", 1));
}

TEST(ManifestMerge, NewParametersReplaceASequentialStageAndStaleTasksCannotWriteIntoIt) {
    auto dir = temp_dir("manifest_reset");
    {
        Manifest m(dir);
        m.begin_stage("simulate", "old");
        m.set_frame("simulate", 1, {"i", "o", 1});
        m.save();
    }
    Manifest stale(dir), fresh(dir);
    stale.begin_stage("simulate", "old");
    fresh.begin_stage("simulate", "new");
    fresh.set_frame("simulate", 2, {"i", "o", 1});
    fresh.save();
    stale.set_frame("simulate", 3, {"i", "o", 1});
    stale.save();
    Manifest c(dir);
    EXPECT_EQ(c.stage_key("simulate"), "new");
    EXPECT_FALSE(c.frame("simulate", 1));  // made with the old parameters
    EXPECT_TRUE(c.frame("simulate", 2));
    EXPECT_FALSE(c.frame("simulate", 3));  // the stale process's frame is not mixed in
}

TEST(ManifestMerge, AFrameStageKeepsEachFramesOwnParameters) {
    auto dir = temp_dir("manifest_frame_keys");
    {
        Manifest m(dir);
        m.begin_frame_stage("render");
        for (int f = 1; f <= 3; ++f) m.set_frame("render", f, {"i", "o", 1, {}, "look"});
        m.save();
    }
    // A trial of frame 2 with another look, and at once a task of the shot's look on frame 3.
    Manifest trial(dir), task(dir);
    trial.begin_frame_stage("render");
    task.begin_frame_stage("render");
    trial.set_frame("render", 2, {"i2", "o2", 1, {}, "trial"});
    task.set_frame("render", 3, {"i3", "o3", 1, {}, "look"});
    trial.save();
    task.save();
    Manifest c(dir);
    EXPECT_TRUE(c.frame_current("render", 1, "look"));
    EXPECT_FALSE(c.frame_current("render", 2, "look"));
    EXPECT_TRUE(c.frame_current("render", 2, "trial"));
    EXPECT_TRUE(c.frame_current("render", 3, "look"));
    EXPECT_EQ(c.frames_done("render"), 3);
}

TEST(ManifestMerge, ConcurrentProcessesLoseNoFrame) {
    auto dir = temp_dir("manifest_processes");
    constexpr int kProcesses = 4, kFrames = 25;
    std::vector<pid_t> children;
    for (int p = 0; p < kProcesses; ++p) {
        pid_t pid = fork();
        ASSERT_GE(pid, 0);
        if (pid == 0) {
            Manifest m(dir);
            m.begin_stage("render", "k");
            for (int f = p * kFrames + 1; f <= (p + 1) * kFrames; ++f) {
                m.set_frame("render", f, {"i", "o", 0});
                m.save();
            }
            _exit(0);
        }
        children.push_back(pid);
    }
    for (pid_t pid : children) {
        int status = 0;
        waitpid(pid, &status, 0);
        EXPECT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 0);
    }
    EXPECT_EQ(Manifest(dir).frames_done("render"), kProcesses * kFrames);
}

TEST(FarmScripts, DryRunShowsTheJobChainAndSubmitsNothing) {
    auto shot = temp_dir("dry_run");
    Result r = run("tide", "run " + kTiny + " --out " + shot.string() +
                               " --farm slurm --dry-run --sim-chunk 4 --throttle 3"
                               " --cpus-per-task 1 --partition tide --mem 1G --time 10:00"
                               " --sbatch-arg=--qos=low --set render.samples=2");
    ASSERT_EQ(r.code, 0) << r.err;
    const std::string& s = r.out;
    // Three simulation jobs of 4, 4 and 2 frames, each resuming from the last.
    EXPECT_NE(s.find("tide-sim"), std::string::npos) << s;
    EXPECT_NE(s.find("--frames 1-4 "), std::string::npos) << s;
    EXPECT_NE(s.find("--frames 1-10 "), std::string::npos) << s;
    EXPECT_NE(s.find("--dependency=afterok:$simulate_2"), std::string::npos) << s;
    // Per-chunk arrays; each render task after its own frame's surface task.
    EXPECT_NE(s.find("#SBATCH --array=5-8%3"), std::string::npos) << s;
    EXPECT_NE(s.find("--dependency=aftercorr:$surface_3"), std::string::npos) << s;
    EXPECT_NE(s.find("--dependency=afterok:$render_1,afterok:$render_2,afterok:$render_3"),
              std::string::npos)
        << s;
    for (const char* line :
         {"#SBATCH --partition=tide", "#SBATCH --cpus-per-task=1", "#SBATCH --mem=1G",
          "#SBATCH --time=10:00", "--qos=low", "#SBATCH --signal=B:USR1@120", "#SBATCH --requeue",
          "#SBATCH --kill-on-invalid-dep=yes", "--set render.samples=2"})
        EXPECT_NE(s.find(line), std::string::npos) << line << "\n" << s;
    EXPECT_FALSE(fs::exists(shot / "farm"));
    EXPECT_FALSE(fs::exists(shot / "manifest.json"));
}

/// A private Slurm on localhost for the tests of this suite.
class Slurm : public ::testing::Test {
  protected:
    static void SetUpTestSuite() {
        if (getuid() != 0) {
            skip_reason_ = "the local Slurm needs root (its daemons switch users)";
            return;
        }
        if (pipelines::run_command({"sh", "-c", "command -v slurmctld >/dev/null"}) != 0) {
            skip_reason_ =
                "Slurm is not installed (apt-get install slurm-wlm slurmctld slurmd "
                "slurm-client munge)";
            return;
        }
        root_ = fs::temp_directory_path() / ("tide_slurm_" + std::to_string(getpid()));
        setenv("TIDE_SLURM_PORT", "16917", 1);
        const auto r = pipelines::capture_command(
            {std::string(TIDE_SOURCE_DIR) + "/tools/slurm/local_slurm.sh", "start", root_});
        ASSERT_EQ(r.status, 0) << r.err;
        setenv("SLURM_CONF", (root_ / "slurm.conf").c_str(), 1);
    }
    static void TearDownTestSuite() {
        if (root_.empty()) return;
        pipelines::run_command(
            {std::string(TIDE_SOURCE_DIR) + "/tools/slurm/local_slurm.sh", "stop", root_});
    }
    void SetUp() override {
        if (!skip_reason_.empty()) GTEST_SKIP() << skip_reason_;
    }

    /// Waits until the cluster's queue is empty.
    static void wait_for_queue(int seconds = 240) {
        const auto end = std::chrono::steady_clock::now() + std::chrono::seconds(seconds);
        while (std::chrono::steady_clock::now() < end) {
            const auto q = pipelines::capture_command({"squeue", "-h", "-o", "%i"});
            if (q.status == 0 && q.out.empty()) return;
            std::this_thread::sleep_for(std::chrono::milliseconds(300));
        }
        FAIL() << "jobs still queued after " << seconds << " s";
    }

    static std::string job_state(const std::string& id) {
        const auto r = pipelines::capture_command({"scontrol", "-o", "show", "job", id});
        const auto p = r.out.find("JobState=");
        return p == std::string::npos ? "" : r.out.substr(p + 9, r.out.find(' ', p) - p - 9);
    }

    /// The id of the job of `stage` named in `tide run --farm slurm`'s report.
    static std::string job_id(const std::string& report, const std::string& stage) {
        const auto p = report.find("farm: " + stage + " job ");
        if (p == std::string::npos) return "";
        const auto start = p + stage.size() + 11;
        return report.substr(start, report.find(',', start) - start);
    }

    static inline std::string skip_reason_;
    static inline fs::path root_;
};

TEST_F(Slurm, AShotRunThroughSlurmEqualsALocalRun) {
    auto local = temp_dir("slurm_local"), farm = temp_dir("slurm_farm");
    ASSERT_EQ(run("tide", "run " + kTiny + " --out " + local.string()).code, 0);
    Result r = run("tide", "run " + kTiny + " --out " + farm.string() +
                               " --farm slurm --sim-chunk 5 --cpus-per-task 1");
    ASSERT_EQ(r.code, 0) << r.err;
    EXPECT_NE(job_id(r.out, "simulate"), "") << r.out;
    wait_for_queue();
    const auto want = shot_files(local), got = shot_files(farm);
    EXPECT_EQ(got.size(), want.size());
    for (const auto& [name, hash] : want) {
        if (name.find("checkpoint") != std::string::npos) continue;  // the local run keeps 2
        ASSERT_TRUE(got.count(name)) << name << " missing from the Slurm run";
        EXPECT_EQ(got.at(name), hash) << name << " differs from the local run";
    }
    EXPECT_TRUE(fs::exists(farm / "tiny.mp4"));
    // Job ids are in the manifest, and status reports every frame done.
    const Json m = Json::parse(read_text_file(farm / "manifest.json"));
    EXPECT_EQ(m["jobs"]["render"].size(), 2u);
    Result status = run("tide", "status " + farm.string(), false);
    ASSERT_EQ(status.code, 0) << status.err;
    EXPECT_NE(status.out.find("render        10       0       0      0       0"), std::string::npos)
        << status.out;
    // Nothing is left to do: a second submission submits nothing.
    Result again = run("tide", "run " + kTiny + " --out " + farm.string() + " --farm slurm");
    EXPECT_NE(again.out.find("nothing to submit"), std::string::npos) << again.out;
}

TEST_F(Slurm, ASecondRunResubmitsOnlyTheKilledRenderTask) {
    auto shot = temp_dir("slurm_killed");
    Result r =
        run("tide", "run " + kTiny + " --out " + shot.string() + " --farm slurm --throttle 1");
    ASSERT_EQ(r.code, 0) << r.err;
    const std::string render = job_id(r.out, "render");
    ASSERT_FALSE(render.empty()) << r.out;
    ASSERT_EQ(pipelines::run_command({"scancel", render + "_3"}), 0);
    wait_for_queue();
    EXPECT_FALSE(fs::exists(frame_path(shot / "render", "frame", 3, "png")));
    // A task cancelled while pending leaves no trace in Slurm: its frame is missing.
    Result status = run("tide", "status " + shot.string(), false);
    EXPECT_NE(status.out.find("render         9       0       0      0       1"), std::string::npos)
        << status.out;

    Result again = run("tide", "run " + kTiny + " --out " + shot.string() + " --farm slurm");
    ASSERT_EQ(again.code, 0) << again.err;
    EXPECT_EQ(again.out.find("farm: simulate"), std::string::npos) << again.out;
    EXPECT_EQ(again.out.find("farm: surface"), std::string::npos) << again.out;
    EXPECT_NE(again.out.find("tasks for frames 3\n"), std::string::npos) << again.out;
    EXPECT_NE(again.out.find("farm: movie"), std::string::npos) << again.out;
    wait_for_queue();
    for (int f = 1; f <= 10; ++f)
        EXPECT_TRUE(fs::exists(frame_path(shot / "render", "frame", f, "png"))) << f;
    EXPECT_TRUE(fs::exists(shot / "tiny.mp4"));
}

TEST_F(Slurm, AFailedSimulationCancelsTheDependentArrays) {
    auto shot = temp_dir("slurm_failed");
    // One substep a frame cannot reach the frame time: the simulation fails at frame 2.
    Result r = run("tide", "run " + kTiny + " --out " + shot.string() +
                               " --farm slurm --set time.max_substeps=1");
    ASSERT_EQ(r.code, 0) << r.err;
    const std::string sim = job_id(r.out, "simulate"), render = job_id(r.out, "render"),
                      surface = job_id(r.out, "surface");
    wait_for_queue();
    EXPECT_EQ(job_state(sim), "FAILED");
    EXPECT_EQ(job_state(surface), "CANCELLED");
    EXPECT_EQ(job_state(render), "CANCELLED");
    EXPECT_FALSE(fs::exists(shot / "render"));
    Result status = run("tide", "status " + shot.string(), false);
    EXPECT_NE(status.out.find("simulate frame 2: simulate: frame 2 needs more than"),
              std::string::npos)
        << status.out;
    EXPECT_NE(status.out.find("DependencyNeverSatisfied"), std::string::npos) << status.out;
}

TEST_F(Slurm, TheTimeLimitWarningCheckpointsRequeuesAndResumesExactly) {
    // An SPH shot of a few seconds a frame, so the warning arrives mid-simulation.
    const std::string scene = std::string(TIDE_TEST_DATA) + "/tiny_sph.json";
    const std::string sets = " --set quality=1.45";
    auto local = temp_dir("slurm_requeue_local"), farm = temp_dir("slurm_requeue");
    ASSERT_EQ(run("tide", "run " + scene + " --out " + local.string() + sets).code, 0);
    Result r = run("tide", "run " + scene + " --out " + farm.string() + sets +
                               " --farm slurm --cpus-per-task 1");
    ASSERT_EQ(r.code, 0) << r.err;
    const std::string sim = job_id(r.out, "simulate");
    const auto end = std::chrono::steady_clock::now() + std::chrono::seconds(120);
    while (!fs::exists(frame_path(farm / "sim", "particles", 2, "ply")) &&
           std::chrono::steady_clock::now() < end)
        std::this_thread::sleep_for(std::chrono::milliseconds(100));
    // What Slurm sends the batch shell before the time limit (--signal=B:USR1@S).
    ASSERT_EQ(pipelines::run_command({"scancel", "--batch", "--signal=USR1", sim}), 0);
    // Slurm holds a requeued job back for two minutes (the last run's credential must
    // expire on the node first); let it start after a few seconds instead.
    // It first finishes the frame in progress (seconds, longer under the sanitizers).
    for (int i = 0; i < 1200 && job_state(sim) != "PENDING"; ++i)
        std::this_thread::sleep_for(std::chrono::milliseconds(100));
    ASSERT_EQ(job_state(sim), "PENDING");
    pipelines::run_command({"scontrol", "update", "JobId=" + sim, "StartTime=now+6"});
    wait_for_queue();
    const std::string log = read_text_file(farm / "farm" / "logs" / ("simulate_1_" + sim + ".out"));
    EXPECT_NE(log.find("requeueing " + sim), std::string::npos) << log;
    EXPECT_NE(log.find("simulate: resuming after frame"), std::string::npos) << log;
    const auto want = shot_files(local), got = shot_files(farm);
    for (const auto& [name, hash] : want) {
        if (name.find("checkpoint") != std::string::npos) continue;
        ASSERT_TRUE(got.count(name)) << name << " missing after the requeue";
        EXPECT_EQ(got.at(name), hash) << name << " differs after the requeue";
    }
    EXPECT_TRUE(fs::exists(farm / "tiny_sph.mp4"));
}

TEST_F(Slurm, ASweepRunsAsAJobArrayAndEndsWithItsSheet) {
    auto dir = temp_dir("slurm_sweep");
    Result r = run("tide", "sweep " + kTiny + " --out " + dir.string() +
                               " --vary simulate.stiffness=1000,3000 --set time.frames=3"
                               " --farm slurm --cpus-per-task 1");
    ASSERT_EQ(r.code, 0) << r.err;
    EXPECT_NE(r.out.find("tasks for variants 1-2"), std::string::npos) << r.out;
    wait_for_queue();
    ASSERT_TRUE(fs::exists(dir / "sweep.png")) << r.out;
    const Json index = Json::parse(read_text_file(dir / "sweep.json"));
    ASSERT_EQ(index["variants"].size(), 2u);
    for (const auto& v : index["variants"]) EXPECT_EQ(v["frames_rendered"], 3) << v.dump();
}

TEST(Sweep, RunsEveryCombinationAndComparesThemOnOneSheet) {
    auto dir = temp_dir("sweep");
    Result r = run("tide", "sweep " + kTiny + " --out " + dir.string() +
                               " --vary render.samples=1,2 --vary simulate.stiffness=1000,3000"
                               " --set time.frames=3 -q");
    ASSERT_EQ(r.code, 0) << r.err;
    const Json index = Json::parse(read_text_file(dir / "sweep.json"));
    ASSERT_EQ(index["variants"].size(), 4u);
    EXPECT_EQ(index["variants"][1]["name"], "02_samples-1_stiffness-3000");
    for (const auto& v : index["variants"]) {
        EXPECT_EQ(v["frames_rendered"], 3) << v.dump();
        EXPECT_TRUE(fs::exists(fs::path(v["shot"].get<std::string>()) / "tiny.mp4"));
    }
    const Image sheet = read_png(dir / "sweep.png");
    EXPECT_EQ(sheet.width, 6 + 3 * (240 + 6));  // three frames a row
    // A bad axis is refused before anything runs, naming it.
    Result bad = run("tide", "sweep " + kTiny + " --out " + dir.string() + "/bad" +
                                 " --vary render.sampels=1,2");
    EXPECT_EQ(bad.code, 2);
    EXPECT_NE(bad.err.find("sampels"), std::string::npos) << bad.err;
    EXPECT_FALSE(fs::exists(dir / "bad" / "sweep.png"));
}

}  // namespace
}  // namespace tide
