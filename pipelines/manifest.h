#pragma once
/// manifest.json of a shot: the resolved scene (every default filled in), its hash, the tool
/// version, and per stage and frame: status, wall time, the hash of the inputs the frame was
/// made from and of what it wrote. It is rewritten atomically after every frame, so it always
/// describes files that are complete on disk.
///
/// Several processes may fill one shot at once (a farm renders frames in parallel): save()
/// merges this process's changes into the file as it is on disk, under a lock, so no
/// process overwrites another's frames.
#include <filesystem>
#include <map>
#include <optional>
#include <set>
#include <string>
#include <vector>

#include "core/json_reader.h"

namespace tide::pipelines {

struct FrameRecord {
    std::string inputs;  ///< hash of everything the frame was computed from
    std::string output;  ///< hash of the files it wrote
    double wall_s = 0;
    Json stats = Json::object();  ///< per-frame figures of the stage (substeps, ...)
    /// The parameters the frame was made with (a frame stage's key; empty for the simulation,
    /// whose stage key covers every frame).
    std::string key = "";
};

class Manifest {
  public:
    /// Loads `shot_dir/manifest.json`, or starts an empty one. A corrupt manifest is an
    /// IoError (nothing is overwritten).
    explicit Manifest(std::filesystem::path shot_dir);

    const std::filesystem::path& shot_dir() const { return dir_; }
    void set_scene(const Json& resolved_scene);

    /// A sequential stage (the simulation: every frame follows from the one before) belongs
    /// to parameters `key`; a different key than recorded drops the stage's frame records.
    void begin_stage(const std::string& stage, const std::string& key);
    /// A frame stage (surfacing, rendering): each frame's record carries the key it was made
    /// with, so a trial on a frame range with other parameters redoes just those frames and
    /// the others' records stay true to their files.
    void begin_frame_stage(const std::string& stage);
    /// Whether `frame` of a frame stage is done with parameters `key`.
    bool frame_current(const std::string& stage, int frame, const std::string& key) const;
    std::optional<FrameRecord> frame(const std::string& stage, int frame) const;
    void set_frame(const std::string& stage, int frame, const FrameRecord& record);
    /// Records that making `frame` failed, and why (`tide status` shows it).
    void set_failed(const std::string& stage, int frame, const std::string& error);
    /// The frame's record whatever its status ("done", "failed"), or nullptr.
    const Json* frame_entry(const std::string& stage, int frame) const;
    /// Removes frame records > last (e.g. the sim restarted before them).
    void drop_frames_after(const std::string& stage, int last);
    int frames_done(const std::string& stage) const;

    /// Free-form per-stage values (fluid names, job ids, ...); not for frame records.
    Json& stage_data(const std::string& stage);
    const Json* stage_data_if(const std::string& stage) const;
    /// Farm jobs per stage ({"render": [{"id", "frames", "array"}], ...}); kept apart from the
    /// stages' records, which a task restarts when parameters change.
    Json& jobs();
    const Json& jobs() const { return doc_["jobs"]; }
    /// The parameter key the stage's records were made with ("" if none).
    std::string stage_key(const std::string& stage) const;

    /// Merges this process's changes since the last save into manifest.json and reloads it,
    /// so the object also sees what other processes have saved meanwhile.
    void save();
    const Json& json() const { return doc_; }

  private:
    /// Applies this process's pending changes to `disk` (a manifest as read from the file).
    void merge_into(Json& disk) const;

    std::filesystem::path dir_;
    Json doc_;
    bool scene_changed_ = false;
    bool jobs_changed_ = false;
    std::set<std::string> reset_stages_;    ///< stages begun with a new key: replace wholesale
    std::set<std::string> touched_stages_;  ///< stages whose non-frame values may have changed
    /// (stage, frame) -> the new record, or null where it was removed.
    std::map<std::pair<std::string, std::string>, Json> frame_changes_;
};

/// "1-5,8,10-12" from sorted frames, and back (a trailing "%N" throttle is ignored).
std::string frame_spec(const std::vector<int>& frames);
std::vector<int> parse_frame_spec(const std::string& spec);

}  // namespace tide::pipelines
