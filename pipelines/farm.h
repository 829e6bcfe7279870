#pragma once
/// Running a shot on a Slurm cluster: the simulation as one job (or a chain of jobs that each
/// resume from the last checkpoint), surfacing and rendering as job arrays over frames tied to
/// it by dependencies, the movie last. Only what the shot's manifest lacks is submitted, and
/// never what is already queued or running; job ids are recorded per stage in the manifest.
#include <string>
#include <vector>

#include "pipelines/cli.h"
#include "pipelines/manifest.h"
#include "pipelines/shot.h"

namespace tide::pipelines {

struct FarmOptions {
    std::string partition;                 ///< sbatch --partition ("": the cluster's default)
    int cpus_per_task = 0;                 ///< sbatch --cpus-per-task (0: the cluster's default)
    std::string memory;                    ///< sbatch --mem, e.g. 8G
    std::string time_limit;                ///< sbatch --time, e.g. 2:00:00
    int throttle = 0;                      ///< at most this many tasks of an array at once
    std::vector<std::string> sbatch_args;  ///< passed to every sbatch as they are
    int sim_chunk = 0;                     ///< frames per simulation job (0: one job)
    int signal_seconds = 120;  ///< the simulation checkpoints and requeues this long before
                               ///< its time limit
    bool dry_run = false;      ///< print the scripts and sbatch commands, submit nothing
};

/// Adds --partition, --cpus-per-task, --mem, --time, --throttle, --sbatch-arg, --sim-chunk,
/// --signal-seconds and --dry-run.
void add_farm_options(CLI::App& app, FarmOptions& o);

/// Submits what shot.plan(stage) lists that no recorded job is making already, and records
/// the new job ids in the manifest. Returns what was submitted (or, dry, what would be).
std::string submit_to_slurm(Shot& shot, const CommonOptions& common, const StageOptions& stage,
                            const FarmOptions& farm);

struct Sweep;

/// Submits a sweep: a job array with one `tide run` per variant, then a job that writes the
/// comparison sheet from what they made.
std::string submit_sweep_to_slurm(const Sweep& sweep, const FarmOptions& farm);

/// One task of a recorded farm job, as Slurm reports it now.
struct FarmTask {
    std::string stage;
    std::string job;     ///< "12" or, for an array task, "12_3"
    int frame = 0;       ///< the frame of an array task; 0 for a simulation job
    int last = 0;        ///< a simulation job's last frame
    std::string state;   ///< PENDING, RUNNING, COMPLETED, FAILED, CANCELLED, ... or GONE
    std::string reason;  ///< why it is pending or failed, when Slurm says
    bool in_flight() const;
    bool failed() const;
};

/// Every task of the jobs recorded in the manifest, with its state from `scontrol`. Jobs
/// Slurm has forgotten (finished long ago) are GONE. Empty when no job was recorded; IoError
/// when jobs were recorded but Slurm cannot be asked.
std::vector<FarmTask> farm_tasks(const Manifest& manifest);

}  // namespace tide::pipelines
