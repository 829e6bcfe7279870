#pragma once
/// What every executable shares: the common flags, and the mapping of typed errors to one
/// line on stderr and an exit code. Mains stay a few lines long.
#include <CLI/CLI.hpp>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "core/parallel.h"
#include "core/progress.h"
#include "pipelines/shot.h"

namespace tide::pipelines {

struct CommonOptions {
    std::string scene;              ///< preset name or .json file
    std::string out;                ///< shot folder; default shots/<name>
    std::string frames;             ///< "A-B", "A..B" or "N"; default all
    int threads = 0;                ///< 0: all cores (or the CPU affinity mask)
    std::vector<std::string> sets;  ///< path=value overrides
    bool quiet = false;
    bool force = false;
    std::string progress = "auto";  ///< auto | bar | plain | none
};

/// Adds the scene argument and the common flags to `app`.
void add_common_options(CLI::App& app, CommonOptions& o);

/// Parses "A-B", "A..B" or "N" into [first, last] (ConfigError otherwise).
std::pair<int, int> parse_frames(const std::string& text);

/// Everything a stage main needs, built from the options: logging, thread limit, progress,
/// the loaded scene and its shot.
/// While a Session lives, SIGINT, SIGTERM and SIGUSR1 ask its stage to stop after the current
/// frame (a second signal ends the process at once; atomic writes keep every file whole).
/// Without --threads, a Slurm task uses the CPUs of its allocation (SLURM_CPUS_PER_TASK).
struct Session {
    explicit Session(const CommonOptions& o);
    ~Session();
    Session(const Session&) = delete;
    Session& operator=(const Session&) = delete;
    ThreadLimit threads;
    std::unique_ptr<Progress> progress;
    Shot shot;
    StageOptions stage;
};

/// Runs `body`, turning tide's exceptions into "tide: error: message" and an exit code:
/// 2 configuration, 3 file, 4 numerical, 130 interrupted, 1 anything else.
int run_guarded(const char* program, const std::function<void()>& body);

/// The whole main of a stage executable: parses the common flags, then runs `stage` of the
/// shot under run_guarded. The driver calls the same Shot members.
int stage_main(int argc, char** argv, const char* program, const char* description,
               void (Shot::*stage)(const StageOptions&));

/// The examples shown by --help of each executable.
std::string help_footer(const std::string& program);

}  // namespace tide::pipelines
