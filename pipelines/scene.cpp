#include "pipelines/scene.h"

#include <cstdlib>
#include <set>

#include "core/error.h"

namespace tide::pipelines {
namespace {

/// Objects merge key by key (the child wins); anything else is replaced whole.
void merge_into(Json& base, const Json& child) {
    if (!base.is_object() || !child.is_object()) {
        base = child;
        return;
    }
    for (const auto& [key, value] : child.items()) {
        if (base.contains(key))
            merge_into(base[key], value);
        else
            base[key] = value;
    }
}

Json load_with_extends(const fs::path& file, std::set<fs::path>& seen) {
    fs::path canonical = fs::weakly_canonical(file);
    if (!seen.insert(canonical).second)
        throw ConfigError(file.string() + ": /extends: preset cycle through " + canonical.string());
    Json doc = load_json_file(file.string());
    if (!doc.is_object()) throw ConfigError(file.string() + ": the scene must be a JSON object");
    auto it = doc.find("extends");
    if (it == doc.end() || it->is_null()) return doc;
    if (!it->is_string())
        throw ConfigError(file.string() + ": /extends: expected a preset name or file, got " +
                          it->dump());
    std::string base_name = it->get<std::string>();
    fs::path base_file = file.parent_path() / base_name;
    if (!fs::exists(base_file)) base_file = find_preset(base_name);
    Json base = load_with_extends(base_file, seen);
    base.erase("name");  // a preset that extends another is a different shot
    doc.erase("extends");
    merge_into(base, doc);
    return base;
}

}  // namespace

fs::path scenes_dir() {
    if (const char* env = std::getenv("TIDE_SCENES")) return env;
    return TIDE_SCENES_DIR;
}

std::vector<PresetInfo> list_presets() {
    std::vector<PresetInfo> out;
    std::error_code ec;
    for (auto it = fs::recursive_directory_iterator(scenes_dir(), ec);
         it != fs::recursive_directory_iterator(); ++it) {
        if (it->path().extension() != ".json") continue;
        PresetInfo info{it->path().stem().string(), "", it->path()};
        try {
            Json doc = load_json_file(it->path().string());
            if (doc.contains("description") && doc["description"].is_string())
                info.description = doc["description"].get<std::string>();
        } catch (const Error& e) {
            info.description = std::string("(unreadable: ") + e.what() + ")";
        }
        out.push_back(info);
    }
    std::sort(out.begin(), out.end(),
              [](const PresetInfo& a, const PresetInfo& b) { return a.name < b.name; });
    return out;
}

fs::path find_preset(const std::string& name_or_file) {
    fs::path p(name_or_file);
    if (p.extension() == ".json" || p.has_parent_path()) {
        if (!fs::exists(p)) throw IoError(name_or_file + ": scene file not found");
        return p;
    }
    std::string names;
    std::vector<std::string> known;
    for (const auto& preset : list_presets()) {
        if (preset.name == name_or_file) return preset.file;
        names += (names.empty() ? "" : ", ") + preset.name;
        known.push_back(preset.name);
    }
    const std::string hint = did_you_mean(name_or_file, known);
    throw ConfigError("unknown preset \"" + name_or_file + "\"" +
                      (hint.empty() ? "; presets" : hint + " Presets") + " in " +
                      scenes_dir().string() + ": " + names + " (or give a path to a .json file)");
}

Scene load_scene(const std::string& name_or_file, const std::vector<std::string>& overrides) {
    Scene s;
    s.file = find_preset(name_or_file);
    s.dir = s.file.parent_path();
    std::set<fs::path> seen;
    s.doc = load_with_extends(s.file, seen);
    for (const auto& o : overrides) apply_override(s.doc, o);

    JsonReader r(s.doc, s.file.string(), "", &s.schema);
    s.name = s.file.stem().string();
    r.read("name", s.name, "shot name (default: the file name); names the output folder");
    if (s.name.empty() || s.name.find('/') != std::string::npos)
        r.fail("name", "must be a non-empty name without '/'");
    r.read("description", s.description, "one line shown by `tide list`");
    JsonReader ref = r.object("reference", "the paper figure this preset reproduces");
    ref.read("paper", s.paper, "authors, title, venue and year");
    ref.read("figure", s.figure, "figure number(s) in the paper");
    ref.read("particles", s.paper_particles, Range::closed(0, 1e9),
             "particles the paper's figure used, where it says (0 = not given) [-]");
    ref.read("seconds_per_frame", s.paper_seconds_per_frame, Range::non_negative(),
             "simulation seconds per frame the paper reports, surfacing and rendering excluded "
             "(0 = not given) [s]");
    ref.read("preview_quality", s.preview_quality, Range::closed(0.25, 4),
             "the quality `tide reproduce --quality preview` runs this preset at, so that every "
             "figure previews in under 30 minutes [-]");
    ref.finish();
    r.read("quality", s.quality, Range::closed(0.25, 4),
           "resolution scale: particle spacing, cell and voxel sizes are divided by it, so "
           "particle and cell counts grow as quality^3 (0.5 for a quick look, 2 for a final) [-]");

    JsonReader t = r.object("time", "frames and time stepping");
    t.read("fps", s.time.fps, Range::positive(), "frames per second [1/s]");
    t.read("frames", s.time.frames, Range::closed(1, 1000000),
           "number of frames; frame 1 is the initial state");
    t.read("dt_max", s.time.dt_max, Range::positive(), "largest substep [s]");
    t.read("max_substeps", s.time.max_substeps, Range::closed(1, 10000000),
           "substeps per frame beyond which the run stops as unstable");
    t.finish();

    JsonReader l = r.object("limits", "what a run may take before it is stopped or refused");
    l.read("max_speed", s.limits.max_speed, Range::positive(),
           "a velocity beyond this stops the simulation as blowing up [m/s]");
    l.read("memory_gb", s.limits.memory_gb, Range::non_negative(),
           "a scene estimated to need more memory is refused before it starts [GiB]; 0 = 80 % "
           "of this machine's memory");
    l.finish();

    JsonReader d = r.object("domain", "simulation bounds");
    d.read("min", s.domain.min, Range{}, "minimum corner [m]");
    d.read("max", s.domain.max, Range{}, "maximum corner [m]");
    d.finish();
    if ((s.domain.max.array() <= s.domain.min.array()).any())
        d.fail("max", "must exceed domain.min on every axis");
    r.read("gravity", s.gravity, Range{}, "gravitational acceleration [m/s^2]");

    JsonReader o = r.object("output", "movie encoding");
    o.read("movie", s.output.movie, "encode the rendered frames to <shot>/<name>.mp4");
    o.read("crf", s.output.crf, Range::closed(0, 51), "x264 constant rate factor (lower = better)");
    o.finish();

    for (const char* block : {"obstacles", "simulate", "surface", "render"}) r.skip(block);
    for (const char* block : {"simulate", "surface", "render"})
        if (s.doc.contains(block) && !s.doc[block].is_object()) r.fail(block, "expected an object");
    r.finish();
    return s;
}

}  // namespace tide::pipelines
