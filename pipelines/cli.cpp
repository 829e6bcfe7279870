#include "pipelines/cli.h"

#include <algorithm>
#include <atomic>
#include <csignal>
#include <cstdio>
#include <cstdlib>

#include "core/error.h"
#include "core/log.h"

namespace tide::pipelines {
namespace {

constexpr int kExitInterrupted = 130;

/// The progress object of the live Session, for the signal handler (signals are per process).
std::atomic<Progress*> g_interruptible{nullptr};

extern "C" void request_stop(int signal) {
    if (Progress* p = g_interruptible.load()) p->request_cancel();
    std::signal(signal, SIG_DFL);  // a second signal ends the process at once
}

ProgressStyle progress_style(const CommonOptions& o) {
    if (o.quiet || o.progress == "none") return ProgressStyle::none;
    if (o.progress == "bar") return ProgressStyle::bar;
    if (o.progress == "plain") return ProgressStyle::plain;
    return ProgressStyle::automatic;
}

/// --threads, else the CPUs a Slurm allocation gives each task, else 0 (every core).
int allocated_threads(int requested) {
    if (requested > 0) return requested;
    if (const char* cpus = std::getenv("SLURM_CPUS_PER_TASK")) return std::max(0, std::atoi(cpus));
    return 0;
}

Scene load(const CommonOptions& o) {
    setup_logging(o.quiet ? Verbosity::quiet : Verbosity::normal);
    return load_scene(o.scene, o.sets);
}

}  // namespace

void add_common_options(CLI::App& app, CommonOptions& o) {
    app.add_option("scene", o.scene, "preset name (see `tide list`) or path to a scene .json")
        ->required();
    app.add_option("-o,--out", o.out, "shot folder (default: shots/<name>)");
    app.add_option("-f,--frames", o.frames, "frame range A-B (or A..B, or one frame N)");
    app.add_option("-j,--threads", o.threads, "worker threads (default: all cores)")
        ->check(CLI::Range(0, 1024));
    app.add_option("-s,--set", o.sets, "override a scene value: path=value, e.g. render.samples=8")
        ->take_all();
    app.add_flag("-q,--quiet", o.quiet, "print warnings and errors only");
    app.add_flag("--force", o.force, "recompute frames even if they are up to date");
    app.add_option("--progress", o.progress, "progress display")
        ->check(CLI::IsMember({"auto", "bar", "plain", "none"}));
}

std::pair<int, int> parse_frames(const std::string& text) {
    auto bad = [&] {
        return ConfigError("--frames " + text + ": expected A-B, A..B or N with 1 <= A <= B");
    };
    std::string a = text, b = text;
    if (auto p = text.find(".."); p != std::string::npos) {
        a = text.substr(0, p);
        b = text.substr(p + 2);
    } else if (auto q = text.find('-'); q != std::string::npos) {
        a = text.substr(0, q);
        b = text.substr(q + 1);
    }
    auto number = [&](const std::string& s) {
        if (s.empty() || s.find_first_not_of("0123456789") != std::string::npos || s.size() > 7)
            throw bad();
        return std::stoi(s);
    };
    int first = number(a), last = number(b);
    if (first < 1 || last < first) throw bad();
    return {first, last};
}

Session::Session(const CommonOptions& o)
    : threads(allocated_threads(o.threads)),
      progress(make_progress(progress_style(o))),
      shot(load(o), o.out),
      stage{} {
    if (!o.frames.empty()) std::tie(stage.first, stage.last) = parse_frames(o.frames);
    stage.force = o.force;
    stage.progress = progress.get();
    g_interruptible = progress.get();
    // SIGUSR1: a scheduler's warning before the time limit (sbatch --signal).
    for (int s : {SIGINT, SIGTERM, SIGUSR1}) std::signal(s, request_stop);
}

Session::~Session() {
    for (int s : {SIGINT, SIGTERM, SIGUSR1}) std::signal(s, SIG_DFL);
    g_interruptible = nullptr;
}

int run_guarded(const char* program, const std::function<void()>& body) {
    auto report = [&](const char* kind, const std::exception& e) {
        std::fprintf(stderr, "%s: %s: %s\n", program, kind, e.what());
    };
    try {
        body();
        return kExitOk;
    } catch (const ConfigError& e) {
        report("error", e);
        return kExitConfig;
    } catch (const IoError& e) {
        report("error", e);
        return kExitIo;
    } catch (const NumericalError& e) {
        report("error", e);
        return kExitNumerical;
    } catch (const Interrupted& e) {
        report("stopped", e);
        return kExitInterrupted;
    } catch (const std::exception& e) {
        report("error", e);
        return kExitOther;
    }
}

int stage_main(int argc, char** argv, const char* program, const char* description,
               void (Shot::*stage)(const StageOptions&)) {
    CLI::App app{description, program};
    CommonOptions options;
    add_common_options(app, options);
    app.footer(help_footer(program));
    CLI11_PARSE(app, argc, argv);
    return run_guarded(program, [&] {
        Session session(options);
        (session.shot.*stage)(session.stage);
    });
}

std::string help_footer(const std::string& program) {
    std::string p = program;
    if (program == "tide")
        return "\nExamples:\n"
               "  tide list\n"
               "  tide run ball_in_tank                        # shots/ball_in_tank/...\n"
               "  tide run ball_in_tank --frames 1-12 --set render.samples=8\n"
               "  tide run scenes/demo/falling_balls.json --out /tmp/shot -j 2\n"
               "  tide validate my_shot.json --set simulate.density=800\n"
               "  tide status shots/ball_in_tank\n"
               "  tide serve shots/ball_in_tank                # a live page while it runs\n"
               "  tide run ball_in_tank --farm slurm --cpus-per-task 2 --throttle 8 --dry-run\n";
    return "\nExamples:\n"
           "  " +
           p +
           " falling_balls\n"
           "  " +
           p +
           " falling_balls --frames 1-24 --out /tmp/shot\n"
           "  " +
           p + " my_shot.json --set time.frames=12 --quiet\n";
}

}  // namespace tide::pipelines
