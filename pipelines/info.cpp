#include "pipelines/info.h"

#include <sstream>

#include "core/error.h"
#include "pipelines/manifest.h"

namespace tide::pipelines {

std::string describe_shot(const std::filesystem::path& dir) {
    if (!std::filesystem::exists(dir / "manifest.json"))
        throw IoError(dir.string() +
                      ": no manifest.json; not a shot folder (run `tide run` first)");
    Manifest m(dir);
    const Json& doc = m.json();
    std::ostringstream s;
    const Json& scene = doc.value("scene", Json::object());
    int total = scene.contains("time") ? scene["time"].value("frames", 0) : 0;
    s << "shot:   " << dir.string() << "\n";
    s << "scene:  " << scene.value("name", std::string("?")) << " (hash "
      << doc.value("scene_hash", std::string("?")) << ", " << doc.value("tool", std::string("?"))
      << ")\n";
    for (const char* stage : {"simulate", "surface", "render"}) {
        double wall = 0;
        if (const Json* st = m.stage_data_if(stage); st && st->contains("frames"))
            for (const auto& [k, v] : (*st)["frames"].items()) wall += v.value("wall_s", 0.0);
        char line[160];
        std::snprintf(line, sizeof line, "%-9s %4d / %d frames done, %.1f s\n", stage,
                      m.frames_done(stage), total, wall);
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
    if (const Json* mv = m.stage_data_if("movie"); mv && mv->contains("file"))
        s << "movie:  " << (dir / (*mv)["file"].get<std::string>()).string() << "\n";
    else
        s << "movie:  not encoded\n";
    return s.str();
}

}  // namespace tide::pipelines
