#pragma once
/// `tide sweep`: one shot per combination of varied scene values, and a contact sheet that
/// compares them (a row per variant, frames spread over the shot).
#include <filesystem>
#include <string>
#include <vector>

#include "pipelines/cli.h"

namespace tide::pipelines {

struct SweepAxis {
    std::string path;                 ///< a --set path, e.g. simulate.viscosity
    std::vector<std::string> values;  ///< as --set takes them
};

struct Variant {
    std::string name;               ///< its folder: "01_viscosity-0.1_samples-8"
    std::vector<std::string> sets;  ///< path=value for each axis
};

struct Sweep {
    CommonOptions common;  ///< the scene and the options every variant shares
    std::vector<SweepAxis> axes;
    std::filesystem::path dir;  ///< the variants' shots are dir/<variant>
    std::vector<Variant> variants() const;
};

/// Parses --vary "path=v1,v2,..." (commas inside [] or {} belong to the value); ConfigError
/// names a malformed one. `dir` defaults to shots/<scene>-sweep.
Sweep make_sweep(const CommonOptions& common, const std::vector<std::string>& vary);

/// Runs every variant here, one after another (each resumes and skips what is done), then
/// writes the sheet.
void run_sweep(const Sweep& sweep);

/// Writes dir/sweep.png (and dir/sweep.json, the variants and their settings) from what the
/// variants have rendered so far; returns the sheet's path.
std::filesystem::path write_sweep_sheet(const Sweep& sweep);

}  // namespace tide::pipelines
