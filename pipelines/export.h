#pragma once
/// `tide export SHOT`: the simulation's particle caches in formats other tools open as they
/// are: VTU with every attribute (ParaView) and a .pvd time series, and OpenVDB level sets
/// of each liquid (Houdini, Blender).
#include <filesystem>
#include <string>
#include <vector>

namespace tide::pipelines {

struct ExportOptions {
    bool vtu = true;
    bool vdb = true;
    int first = 1, last = 0;  ///< frames; last 0 = every simulated frame
    double voxel_size = 0;    ///< VDB voxel [m]; 0 = half the mean particle radius
};

/// Writes SHOT/export/particles_NNNN.vtu, particles.pvd and fluids_NNNN.vdb (one level set
/// grid per fluid, named after it) for the simulated frames; returns how many frames it
/// exported. IoError when the shot has no simulated frames.
int export_shot(const std::filesystem::path& shot_dir, const ExportOptions& options);

}  // namespace tide::pipelines
