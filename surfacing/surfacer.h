#pragma once
/// Particle surfacing by method name: the entry point pipelines call. A method rasterises the
/// particles to a field (particle_field.h) and extracts its iso-surface with marching cubes.
#include <string>
#include <vector>

#include "core/json_reader.h"
#include "core/mesh.h"
#include "core/particles.h"

namespace tide::surfacing {

struct SurfaceParams {
    std::string method = "metaball";  ///< one of surfacer_names()
    Real voxel_size = 0;              ///< marching-cubes voxel edge [m]; 0 = mean particle radius
    Real kernel_scale = 2.5;          ///< kernel support R / particle radius [-], > 1
    int smoothing_passes = 1;         ///< Laplacian smoothing passes (zhu_bridson2005 only)
    Real iso = 1;  ///< surface radius of an isolated particle / particle radius [-]
};

/// Reads a "surface" block strictly; does not call finish() (the caller does).
SurfaceParams read_surface_params(JsonReader& block);

/// "metaball" (Blinn 1982 blobby sum), "zhu_bridson2005" (averaged-centre level set).
std::vector<std::string> surfacer_names();

/// Closed, outward-oriented mesh of the particles with vertex normals. Particle radii come
/// from the scalar attribute "radius" when present, else `default_radius` [m]. An empty
/// particle set gives an empty mesh.
TriangleMesh surface_particles(const ParticleSet& particles, Real default_radius,
                               const SurfaceParams& params);

}  // namespace tide::surfacing
