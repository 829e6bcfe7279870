#pragma once
/// `tide status`: what a shot folder holds and what is being made, from its manifest and,
/// for farm jobs, from Slurm.
#include <filesystem>
#include <string>

namespace tide::pipelines {

/// Per stage: frames done, running, pending, failed and missing of the scene's total, with
/// the farm jobs and why frames failed; wall time; the movie; whether a local run holds the
/// shot.
std::string describe_shot(const std::filesystem::path& shot_dir);

/// Who is writing the shot now, from its lock ("" when nobody): a `tide run`, or farm tasks
/// and stage processes.
std::string shot_writer(const std::filesystem::path& shot_dir);

}  // namespace tide::pipelines
