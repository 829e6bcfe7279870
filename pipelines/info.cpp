#include "pipelines/info.h"

#include <map>
#include <set>
#include <sstream>
#include <tuple>

#include "core/error.h"
#include "core/files.h"
#include "pipelines/farm.h"
#include "pipelines/manifest.h"

namespace tide::pipelines {
namespace {

/// The first line of `text`, at most `width` characters.
std::string first_line(const std::string& text, std::size_t width = 110) {
    std::string line = text.substr(0, text.find('\n'));
    return line.size() > width ? line.substr(0, width - 3) + "..." : line;
}

}  // namespace

std::string shot_writer(const std::filesystem::path& dir) {
    try {
        FileLock probe(dir / ".lock", FileLock::Mode::exclusive);
        return "";
    } catch (const IoError&) {
    }
    try {
        FileLock probe(dir / ".lock", FileLock::Mode::shared);
        return "farm tasks or stage processes are writing this shot";
    } catch (const IoError&) {
        return "a `tide run` is writing this shot";
    }
}

std::string describe_shot(const std::filesystem::path& dir) {
    if (!std::filesystem::exists(dir / "manifest.json"))
        throw IoError(dir.string() +
                      ": no manifest.json; not a shot folder (run `tide run` first)");
    Manifest m(dir);
    const Json& doc = m.json();
    const std::vector<FarmTask> tasks = farm_tasks(m);
    std::ostringstream s;
    const Json& scene = doc.value("scene", Json::object());
    const int total = scene.contains("time") ? scene["time"].value("frames", 0) : 0;
    s << "shot:   " << dir.string() << "\n";
    s << "scene:  " << scene.value("name", std::string("?")) << " (hash "
      << doc.value("scene_hash", std::string("?")) << ", " << doc.value("tool", std::string("?"))
      << ")\n";
    if (const std::string holder = shot_writer(dir); !holder.empty())
        s << "now:    " << holder << "\n";
    s << "stage       done running pending failed missing   wall s  jobs\n";
    std::vector<std::string> failures;
    for (const char* stage : {"simulate", "surface", "render"}) {
        std::map<int, std::string> state;  // frame -> done | running | pending | failed
        double wall = 0;
        for (int f = 1; f <= total; ++f) {
            const Json* e = m.frame_entry(stage, f);
            if (!e) continue;
            const std::string status = e->value("status", "");
            if (status == "done") wall += e->value("wall_s", 0.0);
            state[f] = status;
            if (status == "failed")
                failures.push_back(std::string(stage) + " frame " + std::to_string(f) + ": " +
                                   first_line(e->value("error", "")));
        }
        std::set<long long> jobs;  // numerically ordered
        std::map<std::tuple<std::string, std::string, std::string>, std::vector<int>> failed_tasks;
        for (const auto& t : tasks) {
            if (t.stage != stage) continue;
            jobs.insert(std::stoll(t.job.substr(0, t.job.find('_'))));
            // A simulation job makes every frame after the last one done, up to its last; when
            // it fails, the first of them failed and the others were never reached.
            std::vector<int> frames;
            for (int f = t.frame > 0 ? t.frame : 1; f <= (t.frame > 0 ? t.frame : t.last); ++f)
                if (state[f] != "done") frames.push_back(f);
            if (frames.empty()) continue;
            if (t.in_flight()) {
                for (int f : frames) state[f] = t.state == "PENDING" ? "pending" : "running";
            } else if (t.failed()) {
                if (state[frames.front()] != "failed")
                    failed_tasks[{t.job.substr(0, t.job.find('_')), t.state, t.reason}].push_back(
                        t.frame);
                state[frames.front()] = "failed";
            }
        }
        // One line per job and cause: "render job 14 tasks 3-9: CANCELLED (...)".
        for (const auto& [what, frames] : failed_tasks) {
            const auto& [job, job_state, reason] = what;
            std::string tasks_part;
            if (frames.front() > 0) tasks_part = " tasks " + frame_spec(frames);
            failures.push_back(std::string(stage) + " job " + job + tasks_part + ": " + job_state +
                               (reason.empty() ? "" : " (" + reason + ")"));
        }
        int count[4] = {0, 0, 0, 0};
        const char* names[4] = {"done", "running", "pending", "failed"};
        for (int f = 1; f <= total; ++f)
            for (int k = 0; k < 4; ++k) count[k] += state[f] == names[k];
        std::string job_list;
        for (long long j : jobs) job_list += (job_list.empty() ? "" : ",") + std::to_string(j);
        char line[200];
        std::snprintf(line, sizeof line, "%-9s %6d %7d %7d %6d %7d %8.1f  %s\n", stage, count[0],
                      count[1], count[2], count[3],
                      total - count[0] - count[1] - count[2] - count[3], wall, job_list.c_str());
        s << line;
    }
    if (const Json* sim = m.stage_data_if("simulate");
        sim && sim->contains("solver_seconds_last_run")) {
        s << "solver stages (last run):";
        for (const auto& [name, seconds] : (*sim)["solver_seconds_last_run"].items()) {
            char part[96];
            std::snprintf(part, sizeof part, " %s %.2f s", name.c_str(), seconds.get<double>());
            s << part;
        }
        s << "\n";
    }
    std::string movie_job;
    for (const auto& t : tasks)
        if (t.stage == "movie")
            movie_job =
                " (job " + t.job + " " + t.state + (t.reason.empty() ? "" : ", " + t.reason) + ")";
    if (const Json* mv = m.stage_data_if("movie"); mv && mv->contains("file"))
        s << "movie:  " << (dir / (*mv)["file"].get<std::string>()).string() << movie_job << "\n";
    else
        s << "movie:  not encoded" << movie_job << "\n";
    for (const auto& f : failures) s << "failed: " << f << "\n";
    return s.str();
}

}  // namespace tide::pipelines
