#pragma once
/// Particle caches as VTK XML unstructured grids (.vtu, one VTK_VERTEX cell per particle) with
/// every named attribute as point data, so ParaView keeps what its PLY reader drops; obstacle
/// meshes as triangle cells; and the .pvd collection that maps each file to its time, so
/// ParaView opens a shot as one series.
#include <filesystem>
#include <string>
#include <utility>
#include <vector>

#include "core/mesh.h"
#include "core/particles.h"

namespace tide {

/// Float32 points and attributes, base64-encoded inline ("binary" format, UInt32 headers).
/// `field_names` go in as XML comments "name index value" (e.g. fluid 0 white).
void write_particles_vtu(const std::filesystem::path& path, const ParticleSet& particles,
                         const std::vector<std::pair<std::string, std::string>>& comments = {});
/// A triangle mesh (an obstacle at a frame's pose) as VTK_TRIANGLE cells.
void write_mesh_vtu(const std::filesystem::path& path, const TriangleMesh& mesh);
/// Reads a file written by write_particles_vtu (or any VTU with inline binary or ascii
/// Float32/Float64 point data): positions, 1-component arrays as scalars, 3-component arrays
/// as vectors. IoError naming the file on anything else.
ParticleSet read_particles_vtu(const std::filesystem::path& path);

/// ParaView's collection of (time [s], file relative to the .pvd) datasets.
void write_pvd(const std::filesystem::path& path,
               const std::vector<std::pair<double, std::string>>& datasets);

}  // namespace tide
