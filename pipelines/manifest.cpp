#include "pipelines/manifest.h"

#include <sstream>

#include "core/error.h"
#include "core/files.h"

namespace tide::pipelines {
namespace {

/// Checks every value the stages, the farm and `tide status` read for its type, so a
/// damaged or hand-edited manifest is one clear error instead of a failure deep inside.
void check_manifest(const Json& doc, const std::filesystem::path& file) {
    auto bad = [&](const std::string& where, const char* expected) {
        return IoError(file.string() + ": not a tide manifest: " + where + " should be " +
                       expected + "; move it away to start the shot afresh");
    };
    auto expect = [&](const Json& parent, const std::string& where, const char* key,
                      bool (Json::*is)() const noexcept, const char* expected) {
        if (parent.contains(key) && !(parent[key].*is)()) throw bad(where + "/" + key, expected);
    };
    if (!doc.is_object()) throw bad("the document", "an object");
    for (const char* key : {"scene", "stages", "jobs"})
        expect(doc, "", key, &Json::is_object, "an object");
    for (const char* key : {"scene_hash", "tool"})
        expect(doc, "", key, &Json::is_string, "a string");
    if (const auto scene = doc.find("scene"); scene != doc.end()) {
        expect(*scene, "/scene", "name", &Json::is_string, "a string");
        expect(*scene, "/scene", "time", &Json::is_object, "an object");
        if (scene->contains("time"))
            expect((*scene)["time"], "/scene/time", "frames", &Json::is_number_integer,
                   "an integer");
    }
    if (const auto stages = doc.find("stages"); stages != doc.end())
        for (const auto& [name, stage] : stages->items()) {
            const std::string where = "/stages/" + name;
            if (!stage.is_object()) throw bad(where, "an object");
            for (const char* key : {"key", "inputs", "file"})
                expect(stage, where, key, &Json::is_string, "a string");
            expect(stage, where, "wall_s", &Json::is_number, "a number");
            for (const char* key : {"fluids", "solids"}) {
                expect(stage, where, key, &Json::is_array, "an array");
                if (stage.contains(key))
                    for (const auto& n : stage[key])
                        if (!n.is_string()) throw bad(where + "/" + key, "an array of names");
            }
            expect(stage, where, "solver_seconds_last_run", &Json::is_object, "an object");
            if (stage.contains("solver_seconds_last_run"))
                for (const auto& [k, v] : stage["solver_seconds_last_run"].items())
                    if (!v.is_number())
                        throw bad(where + "/solver_seconds_last_run/" + k, "a number");
            expect(stage, where, "frames", &Json::is_object, "an object");
            if (!stage.contains("frames")) continue;
            for (const auto& [frame, entry] : stage["frames"].items()) {
                const std::string at = where + "/frames/" + frame;
                if (frame.empty() || frame.size() > 7 ||
                    frame.find_first_not_of("0123456789") != std::string::npos)
                    throw bad(at, "keyed by a frame number");
                if (!entry.is_object()) throw bad(at, "an object");
                for (const char* key : {"status", "inputs", "output", "error", "key"})
                    expect(entry, at, key, &Json::is_string, "a string");
                expect(entry, at, "wall_s", &Json::is_number, "a number");
                expect(entry, at, "stats", &Json::is_object, "an object");
            }
        }
    if (const auto jobs = doc.find("jobs"); jobs != doc.end())
        for (const auto& [stage, list] : jobs->items()) {
            const std::string where = "/jobs/" + stage;
            if (!list.is_array()) throw bad(where, "an array");
            for (const auto& job : list) {
                if (!job.is_object()) throw bad(where, "an array of objects");
                for (const char* key : {"id", "frames"})
                    expect(job, where, key, &Json::is_string, "a string");
                expect(job, where, "array", &Json::is_boolean, "true or false");
                const std::string id = job.value("id", "");
                if (id.empty() || id.size() > 18 ||
                    id.find_first_not_of("0123456789") != std::string::npos)
                    throw bad(where + "/id", "a Slurm job number");
            }
        }
}

/// manifest.json as on disk, or an empty manifest; IoError when it is not a tide manifest.
Json read_manifest(const std::filesystem::path& file) {
    Json doc = Json::object();
    if (std::filesystem::exists(file)) {
        try {
            doc = Json::parse(read_text_file(file));
        } catch (const Json::exception& e) {  // a syntax error, or a number beyond double
            throw IoError(file.string() + ": corrupt manifest (" + e.what() +
                          "); move it away to start the shot afresh");
        }
        check_manifest(doc, file);
    }
    doc["tool"] = std::string("tide ") + TIDE_VERSION;
    if (!doc.contains("stages")) doc["stages"] = Json::object();
    if (!doc["jobs"].is_object()) doc["jobs"] = Json::object();
    return doc;
}

}  // namespace

Manifest::Manifest(std::filesystem::path shot_dir)
    : dir_(std::move(shot_dir)), doc_(read_manifest(dir_ / "manifest.json")) {}

void Manifest::set_scene(const Json& resolved_scene) {
    doc_["scene"] = resolved_scene;
    doc_["scene_hash"] = hash_string(resolved_scene.dump());
    scene_changed_ = true;
}

Json& Manifest::stage_data(const std::string& stage) {
    Json& s = doc_["stages"][stage];
    if (!s.is_object()) s = Json::object();
    touched_stages_.insert(stage);
    return s;
}

Json& Manifest::jobs() {
    jobs_changed_ = true;
    return doc_["jobs"];
}

const Json* Manifest::stage_data_if(const std::string& stage) const {
    auto& stages = doc_["stages"];
    auto it = stages.find(stage);
    return it == stages.end() ? nullptr : &*it;
}

std::string Manifest::stage_key(const std::string& stage) const {
    const Json* s = stage_data_if(stage);
    return s ? s->value("key", std::string()) : std::string();
}

void Manifest::begin_stage(const std::string& stage, const std::string& key) {
    Json& s = stage_data(stage);
    if (s.value("key", std::string()) != key) {
        s = Json::object();
        s["key"] = key;
        reset_stages_.insert(stage);
        std::erase_if(frame_changes_, [&](const auto& c) { return c.first.first == stage; });
    }
    if (!s.contains("frames")) s["frames"] = Json::object();
}

void Manifest::begin_frame_stage(const std::string& stage) {
    Json& s = stage_data(stage);
    if (!s.contains("frames")) s["frames"] = Json::object();
}

bool Manifest::frame_current(const std::string& stage, int f, const std::string& key) const {
    const auto record = frame(stage, f);
    return record && record->key == key;
}

const Json* Manifest::frame_entry(const std::string& stage, int frame) const {
    const Json* s = stage_data_if(stage);
    if (!s || !s->contains("frames")) return nullptr;
    auto it = (*s)["frames"].find(std::to_string(frame));
    return it == (*s)["frames"].end() ? nullptr : &*it;
}

std::optional<FrameRecord> Manifest::frame(const std::string& stage, int frame) const {
    const Json* f = frame_entry(stage, frame);
    if (!f || f->value("status", "") != "done") return std::nullopt;
    return FrameRecord{f->value("inputs", ""), f->value("output", ""), f->value("wall_s", 0.0),
                       f->value("stats", Json::object()), f->value("key", "")};
}

void Manifest::set_frame(const std::string& stage, int frame, const FrameRecord& r) {
    Json entry = {
        {"status", "done"}, {"inputs", r.inputs}, {"output", r.output}, {"wall_s", r.wall_s}};
    if (!r.stats.empty()) entry["stats"] = r.stats;
    if (!r.key.empty()) entry["key"] = r.key;
    const std::string key = std::to_string(frame);
    doc_["stages"][stage]["frames"][key] = entry;
    frame_changes_[{stage, key}] = entry;
}

void Manifest::set_failed(const std::string& stage, int frame, const std::string& error) {
    const std::string key = std::to_string(frame);
    Json entry = {{"status", "failed"}, {"error", error}};
    doc_["stages"][stage]["frames"][key] = entry;
    frame_changes_[{stage, key}] = entry;
}

void Manifest::drop_frames_after(const std::string& stage, int last) {
    Json& frames = doc_["stages"][stage]["frames"];
    if (!frames.is_object()) return;
    for (auto it = frames.begin(); it != frames.end();) {
        if (std::stoi(it.key()) > last) {
            frame_changes_[{stage, it.key()}] = nullptr;
            it = frames.erase(it);
        } else {
            ++it;
        }
    }
}

int Manifest::frames_done(const std::string& stage) const {
    const Json* s = stage_data_if(stage);
    if (!s || !s->contains("frames")) return 0;
    int n = 0;
    for (const auto& [k, v] : (*s)["frames"].items()) n += v.value("status", "") == "done";
    return n;
}

void Manifest::merge_into(Json& disk) const {
    if (scene_changed_) {
        disk["scene"] = doc_["scene"];
        disk["scene_hash"] = doc_["scene_hash"];
    }
    if (jobs_changed_) disk["jobs"] = doc_["jobs"];
    Json& stages = disk["stages"];
    std::set<std::string> stages_changed = touched_stages_;
    stages_changed.insert(reset_stages_.begin(), reset_stages_.end());
    for (const auto& stage : stages_changed) {
        const Json& mine = doc_["stages"][stage];
        Json& theirs = stages[stage];
        const bool same_key =
            theirs.is_object() && theirs.value("key", "") == mine.value("key", "");
        // This process started the stage afresh (new parameters): its records replace the
        // old ones, unless another process has just done the same with the same parameters.
        if (!theirs.is_object() || (reset_stages_.count(stage) && !same_key)) {
            theirs = mine;
            continue;
        }
        // Restarted with other parameters by another process since: its values are newer.
        if (!same_key) continue;
        for (const auto& [name, value] : mine.items())
            if (name != "frames") theirs[name] = value;
    }
    for (const auto& [where, entry] : frame_changes_) {
        Json& theirs = stages[where.first];
        if (!theirs.is_object()) continue;
        if (theirs.value("key", "") != doc_["stages"][where.first].value("key", ""))
            continue;  // the stage was restarted with other parameters by another process
        Json& frames = theirs["frames"];
        if (entry.is_null())
            frames.erase(where.second);
        else
            frames[where.second] = entry;
    }
}

void Manifest::save() {
    ensure_directory(dir_);
    FileLock lock(dir_ / ".manifest.lock", FileLock::Mode::wait);
    Json disk = read_manifest(dir_ / "manifest.json");
    merge_into(disk);
    write_text_atomic(dir_ / "manifest.json", disk.dump(2) + "\n");
    doc_ = std::move(disk);
    scene_changed_ = false;
    jobs_changed_ = false;
    reset_stages_.clear();
    touched_stages_.clear();
    frame_changes_.clear();
}

std::string frame_spec(const std::vector<int>& frames) {
    std::string spec;
    for (std::size_t i = 0; i < frames.size();) {
        std::size_t j = i;
        while (j + 1 < frames.size() && frames[j + 1] == frames[j] + 1) ++j;
        spec += (spec.empty() ? "" : ",") + std::to_string(frames[i]);
        if (j > i) spec += "-" + std::to_string(frames[j]);
        i = j + 1;
    }
    return spec;
}

std::vector<int> parse_frame_spec(const std::string& spec) {
    std::vector<int> frames;
    std::istringstream parts(spec.substr(0, spec.find('%')));
    for (std::string part; std::getline(parts, part, ',');) {
        if (part.empty()) continue;
        const auto dash = part.find('-');
        try {
            const int a = std::stoi(part.substr(0, dash));
            const int b = dash == std::string::npos ? a : std::stoi(part.substr(dash + 1));
            if (a < 0 || b < a || b - a > 1000000) throw std::out_of_range(part);
            for (int f = a; f <= b; ++f) frames.push_back(f);
        } catch (const std::exception&) {
            throw IoError("frame list '" + spec + "': expected A-B,C,...");
        }
    }
    return frames;
}

}  // namespace tide::pipelines
