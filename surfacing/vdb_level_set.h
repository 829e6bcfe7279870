#pragma once
/// Liquids as OpenVDB narrow-band level sets (.vdb), one grid per fluid named after it, for
/// Houdini, Blender and other tools that re-surface and render particle liquids themselves.
#include <filesystem>
#include <map>
#include <string>
#include <vector>

#include "core/particles.h"

namespace tide::surfacing {

struct VdbGridInfo {
    std::string name;
    double voxel_size = 0;
    std::size_t active_voxels = 0;
    bool level_set = false;
};

/// Writes one level set per fluid: the union of spheres of each particle's radius times
/// `radius_scale` (openvdb::tools::particlesToSdf), smoothed by `smoothing` passes of
/// LevelSetFilter::mean, on voxels of `voxel_size` [m] with a band of 3 voxels either side.
/// `fluids[p]` names the particles whose `phase` is p; a fluid without particles gets an
/// empty grid. Written atomically (temporary file, fsync, rename), so a reader never sees
/// half a file. `metadata` goes into the file's own metadata (string values), e.g. an
/// obstacle's pose at the frame.
void write_fluid_level_sets(const std::filesystem::path& path, const ParticleSet& particles,
                            const std::vector<std::string>& fluids, double voxel_size,
                            double radius_scale = 1.5, int smoothing = 1,
                            const std::map<std::string, std::string>& metadata = {});

/// The grids of a .vdb file, in the order the file keeps them (not necessarily written order).
std::vector<VdbGridInfo> read_vdb_grids(const std::filesystem::path& path);
/// The file's own string metadata.
std::map<std::string, std::string> read_vdb_metadata(const std::filesystem::path& path);
/// Signed distance of the grid `name` at `point` (negative inside) [m].
double sample_level_set(const std::filesystem::path& path, const std::string& name,
                        const Vec3& point);

}  // namespace tide::surfacing
