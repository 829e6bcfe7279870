#pragma once
/// manifest.json of a shot: the resolved scene (every default filled in), its hash, the tool
/// version, and per stage and frame: status, wall time, the hash of the inputs the frame was
/// made from and of what it wrote. It is rewritten atomically after every frame, so it always
/// describes files that are complete on disk.
#include <filesystem>
#include <optional>
#include <string>

#include "core/json_reader.h"

namespace tide::pipelines {

struct FrameRecord {
    std::string inputs;  ///< hash of everything the frame was computed from
    std::string output;  ///< hash of the files it wrote
    double wall_s = 0;
};

class Manifest {
  public:
    /// Loads `shot_dir/manifest.json`, or starts an empty one. A corrupt manifest is an
    /// IoError (nothing is overwritten).
    explicit Manifest(std::filesystem::path shot_dir);

    const std::filesystem::path& shot_dir() const { return dir_; }
    void set_scene(const Json& resolved_scene);

    /// Makes `stage` belong to parameters `key`; a different key than recorded drops the
    /// stage's frame records (they were made from other parameters).
    void begin_stage(const std::string& stage, const std::string& key);
    std::optional<FrameRecord> frame(const std::string& stage, int frame) const;
    void set_frame(const std::string& stage, int frame, const FrameRecord& record);
    /// Removes frame records > last (e.g. the sim restarted before them).
    void drop_frames_after(const std::string& stage, int last);
    int frames_done(const std::string& stage) const;

    /// Free-form per-stage values (fluid names, job figures, ...).
    Json& stage_data(const std::string& stage);
    const Json* stage_data_if(const std::string& stage) const;

    void save() const;
    const Json& json() const { return doc_; }

  private:
    std::filesystem::path dir_;
    Json doc_;
};

}  // namespace tide::pipelines
