#pragma once
/// Binary little-endian PLY, the format between stages: particles with named properties
/// (x y z, vx vy vz, radius, phase, ...) and triangle meshes with normals. Houdini, Blender,
/// ParaView and MeshLab read these files as they are. Writes are atomic.
#include <filesystem>
#include <string>
#include <vector>

#include "core/mesh.h"
#include "core/particles.h"

namespace tide {

/// Extra per-file metadata carried in PLY comments ("comment key value").
struct PlyComments {
    std::vector<std::pair<std::string, std::string>> entries;
    std::string get(const std::string& key, const std::string& fallback = "") const;
};

/// Scalars are written as float properties of the same name; a vector attribute `v` becomes
/// the properties vx, vy, vz. Reading reverses this (a property triple n+x, n+y, n+z after
/// the position becomes the vector attribute n).
void write_particles_ply(const std::filesystem::path& path, const ParticleSet& particles,
                         const PlyComments& comments = {});
ParticleSet read_particles_ply(const std::filesystem::path& path, PlyComments* comments = nullptr);

/// Vertices x y z (and nx ny nz when the mesh has normals), faces as uchar-counted int lists.
void write_mesh_ply(const std::filesystem::path& path, const TriangleMesh& mesh);
/// Reads binary or ASCII PLY meshes; polygons are fan-triangulated.
TriangleMesh read_mesh_ply(const std::filesystem::path& path);

}  // namespace tide
