#pragma once
/// Smoothing of closed liquid meshes that keeps each body's volume, and the measure of
/// roughness it is judged by.
#include <map>
#include <optional>
#include <utility>
#include <vector>

#include "core/mesh.h"

namespace tide::surfacing {

/// `iterations` umbrella-Laplacian steps x += lambda L(x), each followed by x += mu L(x):
/// with mu < -lambda < 0 (0.5, -0.53) the filter of Taubin 1995 ("A Signal Processing
/// Approach to Fair Surface Design", SIGGRAPH 1995), which removes bumps a few edges wide
/// without shrinking the mesh but passes longer ones; with mu = 0 plain Laplacian smoothing,
/// a diffusion that also flattens bumps tens of edges wide and shrinks curved parts (pair it
/// with correct_volumes). Normals are recomputed.
void smooth_mesh(TriangleMesh& mesh, int iterations, float lambda, float mu);

/// Enclosed volume [m^3] of each of `count` groups of vertices (component[v] its group, < 0
/// none; divergence theorem, so a cavity's inner surface counts negatively).
std::vector<double> component_volumes(const TriangleMesh& mesh, const std::vector<int>& component,
                                      int count);

/// Moves each group's vertices along their normals by one common distance so that the
/// group's enclosed volume becomes target[g] (Newton steps on volume(offset), its derivative
/// being the area; each step at most max_step [m], `steps` of them). group[v] < 0 or a
/// target <= 0 leaves a vertex where it is. Needs vertex normals; recomputes them.
void correct_volumes(TriangleMesh& mesh, const std::vector<int>& group,
                     const std::vector<double>& target, double max_step, int steps = 4);

/// The local roughness of the up-facing surface (+y): the vertices whose normal has
/// n_y >= 0.9 (and that lie in `window`, if given) are binned into squares of `patch` [m] in
/// x-z, a plane y = a x + b z + c fitted to each square holding at least 8 of them, and the RMS
/// of all their distances from their planes returned [m], with how many vertices it counts.
/// Waves longer than the square hardly count; pits and bumps do.
struct Roughness {
    double rms = 0;
    std::size_t vertices = 0;
};
Roughness surface_roughness(const TriangleMesh& mesh, double patch,
                            const std::optional<Aabb>& window = std::nullopt);

/// The height [m] of the mesh's top above each node (i step, k step) of a square lattice in
/// x-z: the highest triangle over it (linear in the triangle), for triangles whose first vertex
/// lies in `window`; keyed by (i, k). Two frames' maps compare a surface's motion.
std::map<std::pair<long, long>, double> top_heights(const TriangleMesh& mesh, const Aabb& window,
                                                    Real step);

}  // namespace tide::surfacing
