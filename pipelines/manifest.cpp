#include "pipelines/manifest.h"

#include "core/error.h"
#include "core/files.h"

namespace tide::pipelines {

Manifest::Manifest(std::filesystem::path shot_dir) : dir_(std::move(shot_dir)) {
    auto file = dir_ / "manifest.json";
    doc_ = Json::object();
    if (std::filesystem::exists(file)) {
        try {
            doc_ = Json::parse(read_text_file(file));
        } catch (const Json::parse_error& e) {
            throw IoError(file.string() + ": corrupt manifest (" + e.what() +
                          "); move it away to start the shot afresh");
        }
        if (!doc_.is_object() || (doc_.contains("stages") && !doc_["stages"].is_object()))
            throw IoError(file.string() + ": manifest is not a tide manifest");
    }
    doc_["tool"] = std::string("tide ") + TIDE_VERSION;
    if (!doc_.contains("stages")) doc_["stages"] = Json::object();
}

void Manifest::set_scene(const Json& resolved_scene) {
    doc_["scene"] = resolved_scene;
    doc_["scene_hash"] = hash_string(resolved_scene.dump());
}

Json& Manifest::stage_data(const std::string& stage) {
    Json& s = doc_["stages"][stage];
    if (!s.is_object()) s = Json::object();
    return s;
}

const Json* Manifest::stage_data_if(const std::string& stage) const {
    auto& stages = doc_["stages"];
    auto it = stages.find(stage);
    return it == stages.end() ? nullptr : &*it;
}

void Manifest::begin_stage(const std::string& stage, const std::string& key) {
    Json& s = stage_data(stage);
    if (s.value("key", std::string()) != key) {
        s = Json::object();
        s["key"] = key;
    }
    if (!s.contains("frames")) s["frames"] = Json::object();
}

std::optional<FrameRecord> Manifest::frame(const std::string& stage, int frame) const {
    const Json* s = stage_data_if(stage);
    if (!s || !s->contains("frames")) return std::nullopt;
    auto it = (*s)["frames"].find(std::to_string(frame));
    if (it == (*s)["frames"].end() || it->value("status", "") != "done") return std::nullopt;
    return FrameRecord{it->value("inputs", ""), it->value("output", ""), it->value("wall_s", 0.0)};
}

void Manifest::set_frame(const std::string& stage, int frame, const FrameRecord& r) {
    stage_data(stage)["frames"][std::to_string(frame)] = {
        {"status", "done"}, {"inputs", r.inputs}, {"output", r.output}, {"wall_s", r.wall_s}};
}

void Manifest::drop_frames_after(const std::string& stage, int last) {
    Json& frames = stage_data(stage)["frames"];
    if (!frames.is_object()) return;
    for (auto it = frames.begin(); it != frames.end();) {
        if (std::stoi(it.key()) > last)
            it = frames.erase(it);
        else
            ++it;
    }
}

int Manifest::frames_done(const std::string& stage) const {
    const Json* s = stage_data_if(stage);
    if (!s || !s->contains("frames")) return 0;
    int n = 0;
    for (const auto& [k, v] : (*s)["frames"].items()) n += v.value("status", "") == "done";
    return n;
}

void Manifest::save() const {
    ensure_directory(dir_);
    write_text_atomic(dir_ / "manifest.json", doc_.dump(2) + "\n");
}

}  // namespace tide::pipelines
