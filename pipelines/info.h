#pragma once
/// `tide info`: what a shot folder holds, from its manifest.
#include <filesystem>
#include <string>

namespace tide::pipelines {

/// Per stage: frames done of the scene's total, wall time; the movie; the scene hash.
std::string describe_shot(const std::filesystem::path& shot_dir);

}  // namespace tide::pipelines
