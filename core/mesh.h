#pragma once
/// Indexed triangle mesh with per-vertex normals, the geometry passed from surfacing to
/// rendering and written as PLY. Triangles are counter-clockwise seen from outside.
#include <string>
#include <vector>

#include "core/types.h"

namespace tide {

struct TriangleMesh {
    std::vector<Vec3f> positions;
    std::vector<Vec3f> normals;  ///< empty, or one unit normal per position
    /// empty, or one velocity per position [m/s]: the path tracer's motion blur
    std::vector<Vec3f> velocities;
    /// empty, or the positions at three or more evenly spaced times over the shutter, first
    /// to last: a motion blur that follows a turn (otherwise positions +- velocities)
    std::vector<std::vector<Vec3f>> shutter_positions;
    std::vector<Tri> triangles;

    bool empty() const { return triangles.empty(); }
    Aabb bounds() const {
        Aabb b;
        for (const auto& p : positions) b.extend(p.cast<Real>());
        return b;
    }
};

/// Axis-aligned box as 12 outward triangles (no normals: faces are flat).
TriangleMesh box_mesh(const Vec3f& min, const Vec3f& max);
/// A tank's walls of thickness `wall` around the cavity [inner_min, inner_max], closed and
/// outward-oriented (the cavity's faces look into it); with `open_top` the top is a rim.
TriangleMesh tank_mesh(const Vec3f& inner_min, const Vec3f& inner_max, float wall, bool open_top);
/// Icosahedron subdivided `levels` times onto the sphere (20 * 4^levels triangles), with
/// exact unit normals.
TriangleMesh icosphere_mesh(const Vec3f& center, float radius, int levels);

/// Surface area in m^2.
double mesh_area(const TriangleMesh& mesh);
/// Enclosed volume in m^3 (divergence theorem); positive for an outward-oriented closed mesh.
double mesh_volume(const TriangleMesh& mesh);
/// Number of undirected edges not shared by exactly two triangles with opposite directions
/// (0 for a closed, consistently oriented manifold).
std::size_t mesh_open_or_inconsistent_edges(const TriangleMesh& mesh);
/// Area-weighted vertex normals, replacing any present.
void compute_vertex_normals(TriangleMesh& mesh);

}  // namespace tide
