#include "pipelines/manifest.h"

#include "core/error.h"
#include "core/files.h"

namespace tide::pipelines {
namespace {

/// manifest.json as on disk, or an empty manifest; IoError when it is not a tide manifest.
Json read_manifest(const std::filesystem::path& file) {
    Json doc = Json::object();
    if (std::filesystem::exists(file)) {
        try {
            doc = Json::parse(read_text_file(file));
        } catch (const Json::parse_error& e) {
            throw IoError(file.string() + ": corrupt manifest (" + e.what() +
                          "); move it away to start the shot afresh");
        }
        if (!doc.is_object() || (doc.contains("stages") && !doc["stages"].is_object()))
            throw IoError(file.string() + ": manifest is not a tide manifest");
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
                       f->value("stats", Json::object())};
}

void Manifest::set_frame(const std::string& stage, int frame, const FrameRecord& r) {
    Json entry = {
        {"status", "done"}, {"inputs", r.inputs}, {"output", r.output}, {"wall_s", r.wall_s}};
    if (!r.stats.empty()) entry["stats"] = r.stats;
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

}  // namespace tide::pipelines
