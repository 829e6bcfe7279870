#pragma once
/// Marching cubes with a case table generated from a face rule, so that every mesh is closed.
/// @see W. E. Lorensen, H. E. Cline, Marching Cubes: A High Resolution 3D Surface Construction
///      Algorithm, SIGGRAPH 1987.
/// @see C. Montani, R. Scateni, R. Scopigno, A modified look-up table for implicit
///      disambiguation of Marching Cubes, The Visual Computer 1994 (a fixed per-face rule
///      instead of a decider, which is what keeps neighbouring cubes consistent).
#include <array>
#include <cstdint>
#include <vector>

#include "core/grid.h"
#include "core/mesh.h"

namespace tide::surfacing {

/// Triangulates the surface {value == iso} of `field`. Inside is value > iso (NaN counts as
/// outside); every node beyond the grid counts as outside, as if the grid were padded by one
/// layer of outside nodes, so the mesh is always closed, and an edge to such a virtual node
/// gets its vertex halfway (half a voxel outside the grid). Triangles are counter-clockwise
/// seen from outside; normals are the normalised negative field gradient (central
/// differences, interpolated along the edge). One vertex per crossed grid edge; the output is
/// the same for any number of threads.
TriangleMesh marching_cubes(const ScalarGrid<float>& field, float iso);

/// Cube corner c sits at offset (c & 1, (c >> 1) & 1, (c >> 2) & 1); a configuration has bit c
/// set when corner c is inside. Cube edges are numbered by axis (x edges 0-3, y edges 4-7,
/// z edges 8-11) and, within an axis, by their lower corner in increasing order.
struct CubeEdge {
    int corner;  ///< lower corner
    int axis;    ///< 0, 1, 2: the edge runs from `corner` to corner + (1 << axis)
};
const std::array<CubeEdge, 12>& cube_edges();

/// The generated case table entry for one configuration (0-255): triangles as cube-edge
/// triples, counter-clockwise seen from outside. Exposed for tests.
std::vector<std::array<std::uint8_t, 3>> marching_cubes_case(int configuration);

}  // namespace tide::surfacing
