#pragma once
/// Particle surfacing by method name: the entry point pipelines call. A method rasterises the
/// particles to a field (particle_field.h) and extracts its iso-surface with marching cubes.
#include <functional>
#include <string>
#include <vector>

#include "core/implicit_field.h"
#include "core/json_reader.h"
#include "core/mesh.h"
#include "core/particles.h"

namespace tide::surfacing {

struct SurfaceParams {
    std::string method = "metaball";  ///< one of surfacer_names()
    Real voxel_size = 0;              ///< marching-cubes voxel edge [m]; 0 = mean particle radius
    /// Kernel support R / particle radius [-], > 1. 2.5 rather than 2: at 2 the metaball sum at
    /// the centre of a lattice cube of spacing 2r is 8 k(0.87) = 0.125 < iso = 0.42, so a
    /// liquid at rest would be full of voids; at 2.5 a flat layer's surface sits ~1 r out.
    Real kernel_scale = 2.5;
    int smoothing_passes = 1;  ///< Laplacian smoothing passes (zhu_bridson2005 only)
    // yu_turk2013's kernels (FieldParams):
    Real anisotropy_scale = 8;
    Real max_stretch = 4;
    Real centre_smoothing = 1;
    Real min_neighbours = 25;
    /// Smoothing iterations of the mesh, each body's volume kept [-]; the filter: "taubin"
    /// (lambda|mu, removes bumps a few edges wide) or "laplacian" (a diffusion: flattens longer
    /// bumps too, rounds crests).
    int mesh_smoothing = 0;
    std::string mesh_smoothing_filter = "taubin";
    /// A body of liquid that touches no solid (a drop, a sheet, a jet) is moved along its
    /// normals until it holds its particles' volume, sum (2 r)^3 (particles are 2r apart).
    bool keep_volume = false;
    Real iso = 1;  ///< surface radius of an isolated particle / its radius [-]
    /// Liquid is cut away where it lies deeper than this many voxels inside a solid (or
    /// outside the domain): kernels reach through walls, and a surface outside a glass tank
    /// would render as a skin of water around it. < 0 turns the cut off.
    Real clip_depth_voxels = 0.5;
    /// implicit_kim2000: no mesh; the renderer ray traces this field over the particles.
    ImplicitParams implicit;
};

/// Signed distance to where liquid cannot be (negative inside a solid or outside the
/// domain) [m].
using SolidDistance = std::function<Real(const Vec3&)>;

/// Reads a "surface" block strictly; does not call finish() (the caller does).
SurfaceParams read_surface_params(JsonReader& block);

/// The meshing methods: "metaball" (Blinn 1982 blobby sum), "zhu_bridson2005" (averaged-
/// centre level set), "marker_field", "yu_turk2013" (anisotropic kernels). The surface block also
/// takes "implicit_kim2000", which is not meshed (the renderer ray traces it).
std::vector<std::string> surfacer_names();

/// Closed, outward-oriented mesh of the particles with vertex normals. Particle radii come
/// from the scalar attribute "radius" when present, else `default_radius` [m]. An empty
/// particle set gives an empty mesh.
/// With `solids`, the liquid is cut at clip_depth_voxels inside them (a flat cut face).
TriangleMesh surface_particles(const ParticleSet& particles, Real default_radius,
                               const SurfaceParams& params, const SolidDistance& solids = {});

/// The particles' velocities (vector attribute "v") at the mesh's vertices, for motion blur:
/// a kernel-weighted mean, (1 - d^2 / R^2)^3 over the particles within R = kernel_scale x
/// their radius (as surface_particles takes it); where no kernel reaches a vertex, the
/// nearest particle's within four times the largest R, and beyond that at rest. Leaves the
/// mesh without velocities when the particles have none.
void add_vertex_velocities(TriangleMesh& mesh, const ParticleSet& particles, Real default_radius,
                           const SurfaceParams& params);

}  // namespace tide::surfacing
