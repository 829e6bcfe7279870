#include "pipelines/farm.h"

#include <algorithm>
#include <map>
#include <sstream>

#include "core/error.h"
#include "core/files.h"
#include "core/log.h"
#include "pipelines/process.h"
#include "pipelines/sweep.h"

namespace tide::pipelines {
namespace {

const char* kStages[] = {"simulate", "surface", "render", "movie"};

/// A job to submit: its script, what it waits for, and once submitted its id.
struct Job {
    Job(std::string name_, std::string stage_, std::string frames_, bool array_ = false)
        : name(std::move(name_)),
          stage(std::move(stage_)),
          frames(std::move(frames_)),
          array(array_) {}
    std::string name;    ///< file stem: simulate_1, surface_0, render_2, movie
    std::string stage;   ///< manifest stage it makes
    std::string frames;  ///< frame spec: the array's tasks, or a simulation job's 1-N
    bool array = false;
    std::string script;
    /// Dependencies: (type, job) where job is the name of a job of this submission or, with
    /// a leading '#', the id of a job already queued.
    std::vector<std::pair<std::string, std::string>> after;
    std::string id;
    std::string items = "frames";  ///< what the array's task ids count
};

std::filesystem::path executable_dir() {
    return std::filesystem::read_symlink("/proc/self/exe").parent_path();
}

/// The #SBATCH lines every job shares. `what` says in the script what the job makes.
std::string header(const std::string& scene, const std::filesystem::path& logs,
                   const std::string& what, const FarmOptions& f, const Job& job) {
    std::ostringstream s;
    s << "#!/bin/bash\n"
      << "# tide farm job: " << what << "\n"
      << "#SBATCH --job-name=" << shell_quote("tide." + scene + "." + job.name) << "\n"
      << "#SBATCH --output="
      << shell_quote((logs / (job.name + (job.array ? "_%A_%a" : "_%j"))).string() + ".out") << "\n"
      << "#SBATCH --kill-on-invalid-dep=yes\n";
    if (job.array)
        s << "#SBATCH --array=" << job.frames
          << (f.throttle > 0 ? "%" + std::to_string(f.throttle) : "") << "\n";
    if (!f.partition.empty()) s << "#SBATCH --partition=" << shell_quote(f.partition) << "\n";
    if (f.cpus_per_task > 0) s << "#SBATCH --cpus-per-task=" << f.cpus_per_task << "\n";
    if (!f.memory.empty()) s << "#SBATCH --mem=" << shell_quote(f.memory) << "\n";
    if (!f.time_limit.empty()) s << "#SBATCH --time=" << shell_quote(f.time_limit) << "\n";
    return s.str();
}

std::string header(const Shot& shot, const FarmOptions& f, const Job& job) {
    return header(shot.scene().name, std::filesystem::absolute(shot.dir()) / "farm" / "logs",
                  job.stage + (job.array ? " tasks, frames " : ", frames ") + job.frames +
                      " of shot " + std::filesystem::absolute(shot.dir()).string(),
                  f, job);
}

/// `program scene --out shot <extra> --progress plain --set ...`, quoted for the script.
std::string stage_command(const Shot& shot, const CommonOptions& common, const char* program,
                          const std::string& extra) {
    std::string cmd = shell_quote((executable_dir() / program).string());
    if (std::string(program) == "tide") cmd += " movie";
    cmd += " " + shell_quote(std::filesystem::absolute(shot.scene().file).string()) + " --out " +
           shell_quote(std::filesystem::absolute(shot.dir()).string()) + extra +
           " --progress plain";
    for (const auto& s : common.sets) cmd += " --set " + shell_quote(s);
    if (common.threads > 0) cmd += " --threads " + std::to_string(common.threads);
    return cmd;
}

/// The simulation runs as a child of the batch shell, which turns Slurm's warning before
/// the time limit (--signal=B:USR1) into a stop after the current frame (its checkpoint is
/// on disk) and a requeue: the job starts again from that checkpoint.
std::string simulation_script(const Shot& shot, const CommonOptions& common, const FarmOptions& f,
                              const Job& job, int last, bool force) {
    std::ostringstream s;
    s << header(shot, f, job) << "#SBATCH --signal=B:USR1@" << f.signal_seconds << "\n"
      << "#SBATCH --requeue\n"
      << "#SBATCH --open-mode=append\n"  // a requeued job's log continues the first one
      << "requeue=0\n"
      << stage_command(shot, common, "tide-sim",
                       " --frames 1-" + std::to_string(last) + (force ? " --force" : ""))
      << " &\n"
      << "child=$!\n"
      << "trap 'requeue=1; kill -USR1 $child' USR1\n"
      << "trap 'kill -TERM $child' TERM\n"
      << "while :; do\n"
      << "  wait $child; status=$?\n"
      << "  kill -0 $child 2>/dev/null || break  # wait returns early when a trap runs\n"
      << "done\n"
      << "if [ $requeue = 1 ] && [ $status = 130 ]; then\n"
      << "  echo \"tide farm: checkpointed before the time limit; requeueing $SLURM_JOB_ID\"\n"
      << "  scontrol requeue \"$SLURM_JOB_ID\"\n"
      << "fi\n"
      << "exit $status\n";
    return s.str();
}

std::string task_script(const Shot& shot, const CommonOptions& common, const FarmOptions& f,
                        const Job& job, const char* program, bool force) {
    return header(shot, f, job) + "exec " +
           stage_command(
               shot, common, program,
               std::string(" --frames \"$SLURM_ARRAY_TASK_ID\"") + (force ? " --force" : "")) +
           "\n";
}

std::string dependency_of(const Job& job, const std::vector<Job>& jobs, bool dry) {
    std::string dep;
    for (const auto& dependency : job.after) {
        const std::string &type = dependency.first, &target = dependency.second;
        std::string id = target.substr(1);
        if (target[0] != '#') {
            auto it = std::find_if(jobs.begin(), jobs.end(),
                                   [&](const Job& j) { return j.name == target; });
            id = dry ? "$" + target : it->id;
        }
        dep += (dep.empty() ? "" : ",") + type + ":" + id;
    }
    return dep;
}

std::vector<std::string> sbatch_command(const Job& job, const std::vector<Job>& jobs,
                                        const FarmOptions& f, const std::string& script, bool dry) {
    std::vector<std::string> cmd = {"sbatch", "--parsable"};
    if (const std::string dep = dependency_of(job, jobs, dry); !dep.empty())
        cmd.push_back("--dependency=" + dep);
    cmd.insert(cmd.end(), f.sbatch_args.begin(), f.sbatch_args.end());
    cmd.push_back(script);
    return cmd;
}

/// The jobs for `plan`, minus what `queued` tasks are making already.
std::vector<Job> make_jobs(const Shot& shot, const CommonOptions& common, const StageOptions& stage,
                           const FarmOptions& f, const WorkPlan& plan,
                           const std::vector<FarmTask>& queued) {
    std::string sim_in_flight;
    std::map<std::string, std::vector<int>> busy;
    bool movie_in_flight = false;
    for (const auto& t : queued) {
        if (!t.in_flight()) continue;
        if (t.stage == "simulate") sim_in_flight = t.job;
        if (t.stage == "movie") movie_in_flight = true;
        if (t.frame > 0) busy[t.stage].push_back(t.frame);
    }
    auto idle = [&](const char* s, std::vector<int> frames) {
        std::erase_if(frames, [&](int fr) {
            return std::find(busy[s].begin(), busy[s].end(), fr) != busy[s].end();
        });
        return frames;
    };
    std::vector<Job> jobs;
    // The simulation: chunks of sim_chunk frames, each resuming from the last's checkpoint.
    std::vector<int> chunk_last;  // last frame of each new simulation job
    if (plan.simulate() && sim_in_flight.empty()) {
        const int chunk = f.sim_chunk > 0 ? f.sim_chunk : plan.last;
        for (int end = plan.sim_resume; end < plan.last;) {
            const int first = end + 1;
            end = std::min(plan.last, end + chunk);
            Job j{"simulate_" + std::to_string(chunk_last.size() + 1), "simulate",
                  std::to_string(first) + "-" + std::to_string(end)};
            if (!chunk_last.empty()) j.after.emplace_back("afterok", jobs.back().name);
            j.script =
                simulation_script(shot, common, f, j, end, stage.force && chunk_last.empty());
            jobs.push_back(j);
            chunk_last.push_back(end);
        }
    }
    // Frames group by what simulates them: 0 = done (or a queued simulation), k = job k.
    auto group_of = [&](int frame) {
        if (frame <= plan.sim_done) return 0;
        for (std::size_t k = 0; k < chunk_last.size(); ++k)
            if (frame <= chunk_last[k]) return int(k) + 1;
        return 0;
    };
    auto sim_dependency = [&](int group, Job& j) {
        if (group > 0)
            j.after.emplace_back("afterok", "simulate_" + std::to_string(group));
        else if (!sim_in_flight.empty())
            j.after.emplace_back("afterok", "#" + sim_in_flight);
    };
    const std::vector<int> surface = idle("surface", plan.surface);
    const std::vector<int> render = idle("render", plan.render);
    const int groups = int(chunk_last.size());
    std::vector<std::string> render_jobs;
    for (int g = 0; g <= groups; ++g) {
        std::vector<int> sf, rf;
        for (int fr : surface)
            if (group_of(fr) == g) sf.push_back(fr);
        for (int fr : render)
            if (group_of(fr) == g) rf.push_back(fr);
        std::string surface_job;
        if (!sf.empty()) {
            Job j{"surface_" + std::to_string(g), "surface", frame_spec(sf), true};
            sim_dependency(g, j);
            j.script = task_script(shot, common, f, j, "tide-surface", stage.force);
            jobs.push_back(j);
            surface_job = j.name;
        }
        if (rf.empty()) continue;
        Job j{"render_" + std::to_string(g), "render", frame_spec(rf), true};
        // Each render task waits for its own frame's surface task where both are submitted
        // for the same frames (aftercorr pairs tasks by index); else for the whole array.
        if (!surface_job.empty())
            j.after.emplace_back(sf == rf ? "aftercorr" : "afterok", surface_job);
        else
            sim_dependency(g, j);
        j.script = task_script(shot, common, f, j, "tide-render", stage.force);
        jobs.push_back(j);
        render_jobs.push_back(j.name);
    }
    if (plan.movie && !movie_in_flight) {
        Job j{"movie", "movie", "1-" + std::to_string(plan.last)};
        for (const auto& r : render_jobs) j.after.emplace_back("afterok", r);
        for (const auto& t : queued)
            if (t.in_flight() && t.stage == "render")
                j.after.emplace_back("afterok", "#" + t.job.substr(0, t.job.find('_')));
        std::sort(j.after.begin(), j.after.end());
        j.after.erase(std::unique(j.after.begin(), j.after.end()), j.after.end());
        j.script = header(shot, f, j) + "exec " +
                   stage_command(shot, common, "tide", stage.force ? " --force" : "") + "\n";
        jobs.push_back(j);
    }
    return jobs;
}

/// Parses `scontrol -o show job` output: one line per job or pending array remainder.
std::vector<std::map<std::string, std::string>> parse_scontrol(const std::string& text) {
    std::vector<std::map<std::string, std::string>> records;
    std::istringstream lines(text);
    for (std::string line; std::getline(lines, line);) {
        std::map<std::string, std::string> fields;
        std::istringstream words(line);
        for (std::string w; words >> w;)
            if (auto eq = w.find('='); eq != std::string::npos)
                fields.emplace(w.substr(0, eq), w.substr(eq + 1));
        if (fields.count("JobId")) records.push_back(std::move(fields));
    }
    return records;
}

/// Writes each job's script into `dir` and submits the jobs in order, each with its
/// dependencies on those before it; dry, prints the scripts and commands instead. A failed
/// sbatch cancels the jobs submitted before it.
std::string submit_jobs(std::vector<Job>& jobs, const std::filesystem::path& dir,
                        const FarmOptions& f) {
    std::ostringstream report;
    if (!f.dry_run) ensure_directory(dir / "logs");
    std::vector<std::string> submitted;
    for (Job& j : jobs) {
        const auto script = dir / (j.name + ".sbatch");
        const auto cmd = sbatch_command(j, jobs, f, script.string(), f.dry_run);
        std::string line;
        for (const auto& a : cmd)
            line += (line.empty() ? "" : " ") +
                    (a.find('$') != std::string::npos ? '"' + a + '"' : shell_quote(a));
        if (f.dry_run) {
            report << "# ---- " << script.string() << "\n"
                   << j.script << "# submit: " << j.name << "=$(" << line << ")\n\n";
            continue;
        }
        write_text_atomic(script, j.script);
        const CommandResult r = capture_command(cmd);
        if (r.status != 0) {
            // Leave no half a chain behind: cancel what this call submitted.
            if (!submitted.empty()) {
                std::vector<std::string> cancel = {"scancel"};
                cancel.insert(cancel.end(), submitted.begin(), submitted.end());
                run_command(cancel);
            }
            const std::string why = r.status == 127 ? "sbatch not found (install slurm-client)"
                                                    : r.err.substr(0, r.err.find('\n'));
            throw IoError("farm: submitting " + j.name + " failed: " + why +
                          (submitted.empty() ? "" : "; cancelled the jobs submitted before it"));
        }
        j.id = r.out.substr(0, r.out.find_first_of(";\n"));
        submitted.push_back(j.id);
        report << "farm: " << j.stage << " job " << j.id << (j.array ? ", tasks for " : ", ")
               << j.items << " " << j.frames;
        if (const std::string dep = dependency_of(j, jobs, false); !dep.empty())
            report << " (after " << dep << ")";
        report << "\n";
    }
    return report.str();
}

}  // namespace

bool FarmTask::in_flight() const {
    return state == "PENDING" || state == "RUNNING" || state == "CONFIGURING" ||
           state == "COMPLETING" || state == "REQUEUED" || state == "REQUEUE_HOLD" ||
           state == "RESIZING" || state == "SUSPENDED" || state == "STAGE_OUT";
}

bool FarmTask::failed() const { return state != "COMPLETED" && state != "GONE" && !in_flight(); }

void add_farm_options(CLI::App& app, FarmOptions& o) {
    const char* group = "Slurm (--farm slurm)";
    app.add_option("--partition", o.partition, "sbatch --partition")->group(group);
    app.add_option("--cpus-per-task", o.cpus_per_task, "CPUs of each job and task")
        ->check(CLI::Range(0, 4096))
        ->group(group);
    app.add_option("--mem", o.memory, "memory of each job, e.g. 8G")->group(group);
    app.add_option("--time", o.time_limit, "time limit of each job, e.g. 2:00:00")->group(group);
    app.add_option("--throttle", o.throttle, "at most N tasks of an array run at once")
        ->check(CLI::Range(0, 100000))
        ->group(group);
    app.add_option("--sbatch-arg", o.sbatch_args, "an extra sbatch argument (repeatable)")
        ->group(group);
    app.add_option("--sim-chunk", o.sim_chunk,
                   "frames per simulation job; the next job resumes from its checkpoint")
        ->check(CLI::Range(0, 1000000))
        ->group(group);
    app.add_option("--signal-seconds", o.signal_seconds,
                   "checkpoint and requeue the simulation this long before its time limit")
        ->check(CLI::Range(1, 86400))
        ->group(group);
    app.add_flag("--dry-run", o.dry_run, "print the sbatch scripts and commands, submit nothing")
        ->group(group);
}

std::vector<FarmTask> farm_tasks(const Manifest& manifest) {
    std::vector<FarmTask> tasks;
    for (const char* stage : kStages) {
        if (!manifest.jobs().contains(stage)) continue;
        for (const Json& job : manifest.jobs()[stage]) {
            const std::string id = job.value("id", "");
            const bool array = job.value("array", false);
            const std::vector<int> frames = parse_frame_spec(job.value("frames", ""));
            const CommandResult r = capture_command({"scontrol", "-o", "show", "job", id});
            if (r.status == 127)
                throw IoError("scontrol not found: the shot has Slurm jobs (" + id +
                              "); run this where Slurm's clients are installed");
            if (r.status != 0 && r.err.find("Invalid job id") == std::string::npos)
                throw IoError("scontrol show job " + id + ": " + r.err.substr(0, r.err.find('\n')));
            std::map<int, FarmTask> by_frame;
            for (int fr : array ? frames : std::vector<int>{0})
                by_frame[fr] = {stage,  array ? id + "_" + std::to_string(fr) : id,
                                fr,     array ? fr : frames.empty() ? 0 : frames.back(),
                                "GONE", ""};
            for (const auto& rec : parse_scontrol(r.out)) {
                const std::string state = rec.count("JobState") ? rec.at("JobState") : "";
                const std::string reason = rec.count("Reason") ? rec.at("Reason") : "";
                if (!array) {
                    by_frame[0].state = state;
                    by_frame[0].reason = reason == "None" ? "" : reason;
                    continue;
                }
                if (!rec.count("ArrayTaskId")) continue;
                for (int fr : parse_frame_spec(rec.at("ArrayTaskId")))
                    if (by_frame.count(fr)) {
                        by_frame[fr].state = state;
                        by_frame[fr].reason = reason == "None" ? "" : reason;
                    }
            }
            for (auto& [fr, t] : by_frame) tasks.push_back(t);
        }
    }
    return tasks;
}

std::string submit_to_slurm(Shot& shot, const CommonOptions& common, const StageOptions& stage,
                            const FarmOptions& f) {
    if (!f.dry_run) shot.lock_shot(FileLock::Mode::shared);  // no local `tide run` meanwhile
    const std::vector<FarmTask> queued =
        f.dry_run ? std::vector<FarmTask>{} : farm_tasks(shot.manifest());
    const WorkPlan plan = shot.plan(stage);
    std::vector<Job> jobs = make_jobs(shot, common, stage, f, plan, queued);
    std::ostringstream report;
    const auto farm_dir = std::filesystem::absolute(shot.dir()) / "farm";
    if (jobs.empty()) {
        const auto busy = std::count_if(queued.begin(), queued.end(),
                                        [](const FarmTask& t) { return t.in_flight(); });
        report << "farm: nothing to submit; " << busy
               << " task(s) of this shot still queued or running\n";
        return report.str();
    }
    report << submit_jobs(jobs, farm_dir, f);
    if (f.dry_run) return report.str();
    // Record the new jobs with those still queued, per stage.
    Manifest& m = shot.manifest();
    for (const char* s : kStages) {
        Json list = Json::array();
        std::map<std::string, bool> kept;
        if (m.json()["jobs"].contains(s))
            for (const Json& job : m.json()["jobs"][s])
                for (const auto& t : queued)
                    if (t.stage == s && t.in_flight() &&
                        t.job.substr(0, t.job.find('_')) == job.value("id", "") &&
                        !kept[job.value("id", "")]) {
                        list.push_back(job);
                        kept[job.value("id", "")] = true;
                    }
        for (const Job& j : jobs)
            if (j.stage == s)
                list.push_back({{"id", j.id}, {"frames", j.frames}, {"array", j.array}});
        m.jobs()[s] = list;
    }
    m.save();
    report << "farm: " << jobs.size() << " job(s) submitted; follow with `tide status "
           << shot.dir().string() << "`\n";
    return report.str();
}

std::string submit_sweep_to_slurm(const Sweep& sweep, const FarmOptions& f) {
    const auto dir = std::filesystem::absolute(sweep.dir);
    const auto variants = sweep.variants();
    const Scene scene = load_scene(sweep.common.scene, sweep.common.sets);
    const std::string tide = shell_quote((executable_dir() / "tide").string());
    const std::string scene_file = shell_quote(std::filesystem::absolute(scene.file).string());
    std::string shared;  // the options every variant shares
    for (const auto& s : sweep.common.sets) shared += " --set " + shell_quote(s);
    if (sweep.common.threads > 0) shared += " --threads " + std::to_string(sweep.common.threads);
    if (sweep.common.force) shared += " --force";

    Job run("variants", "sweep", "1-" + std::to_string(variants.size()), true);
    run.items = "variants";
    std::ostringstream body;
    body << "case \"$SLURM_ARRAY_TASK_ID\" in\n";
    for (std::size_t i = 0; i < variants.size(); ++i) {
        body << "  " << i + 1 << ") out=" << shell_quote((dir / variants[i].name).string())
             << "; sets=(";
        for (const auto& s : variants[i].sets) body << " --set " << shell_quote(s);
        body << " ) ;;\n";
    }
    body << "esac\n"
         << "exec " << tide << " run " << scene_file << " --out \"$out\" --progress plain" << shared
         << " \"${sets[@]}\"\n";
    run.script = header(scene.name, dir / "farm" / "logs",
                        "one shot per variant of the sweep " + dir.string(), f, run) +
                 body.str();

    // The sheet shows whatever the variants made, so it follows them even when some fail.
    Job sheet("sheet", "sweep", "1");
    sheet.items = "sheet";
    sheet.after.emplace_back("afterany", run.name);
    std::string vary;
    for (const auto& a : sweep.axes) {
        std::string values;
        for (const auto& v : a.values) values += (values.empty() ? "" : ",") + v;
        vary += " --vary " + shell_quote(a.path + "=" + values);
    }
    sheet.script =
        header(scene.name, dir / "farm" / "logs", "the sweep's contact sheet", f, sheet) + "exec " +
        tide + " sweep " + scene_file + vary + " --out " + shell_quote(dir.string()) + shared +
        " --sheet-only\n";
    std::vector<Job> jobs = {run, sheet};
    return submit_jobs(jobs, dir / "farm", f);
}

}  // namespace tide::pipelines
