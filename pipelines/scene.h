#pragma once
/// Scene presets: one JSON file per shot or paper figure, holding every stage's block.
/// Loading resolves `extends` (a preset that changes a few keys of another), applies the
/// command line's `--set path=value` overrides, and reads the top-level keys strictly.
#include <filesystem>
#include <string>
#include <vector>

#include "core/json_reader.h"

namespace tide::pipelines {

namespace fs = std::filesystem;

struct TimeParams {
    Real fps = 24;            ///< frames per second of the output
    int frames = 48;          ///< frame 1 is the initial state; frame f is at t = (f-1)/fps
    Real dt_max = 0.01;       ///< upper bound of a substep [s]
    int max_substeps = 5000;  ///< per frame; more is reported as an unstable setup
};

/// What a run may take before it is stopped or refused.
struct LimitParams {
    Real max_speed = 100;  ///< [m/s]; faster is a blow-up
    Real memory_gb = 0;    ///< [GiB]; 0 = 80 % of the machine's memory
};

struct OutputParams {
    bool movie = true;  ///< encode <shot>/<name>.mp4 with ffmpeg
    int crf = 18;       ///< x264 quality, 0 (lossless) to 51
};

struct Scene {
    fs::path file;  ///< the preset file (the one named on the command line)
    fs::path dir;   ///< its folder: relative asset paths start here
    Json doc;       ///< after extends and overrides; blocks are read from here

    std::string name, description, paper, figure;
    /// The paper's own statistics of the figure, where it gives them (Mao & Yang 2006,
    /// Table 1): particles, and simulation seconds per frame on its hardware; 0 = not given.
    int paper_particles = 0;
    Real paper_seconds_per_frame = 0;
    /// The quality `tide reproduce --quality preview` runs this figure at (1 = as authored).
    Real preview_quality = 1;
    TimeParams time;
    LimitParams limits;
    Aabb domain{Vec3::Zero(), Vec3::Ones()};
    Vec3 gravity{0, -9.81, 0};
    OutputParams output;
    /// Resolution scale: every length that sets how finely the liquid and the solids are
    /// sampled (particle spacing, cell size, voxel size) is divided by it, so particle and
    /// cell counts grow as quality^3 and the motion stays the same shot.
    Real quality = 1;

    Schema schema;  ///< the top-level parameters as read (for the manifest and docs)
};

/// A preset name (searched in the scenes folder) or a path to a JSON file.
fs::path find_preset(const std::string& name_or_file);

/// Loads, resolves `extends` chains (cycles are errors), applies overrides and reads the
/// top-level keys. The stage blocks are only checked for being objects; each stage reads
/// its own block strictly (see validate.h).
Scene load_scene(const std::string& name_or_file, const std::vector<std::string>& overrides = {});

struct PresetInfo {
    std::string name, description;
    fs::path file;
};
/// Every preset in the scenes folder (TIDE_SCENES or the source tree's scenes/), by name.
std::vector<PresetInfo> list_presets();
fs::path scenes_dir();

}  // namespace tide::pipelines
