#pragma once
/// Where material starts, for every solver's sources: a box, a sphere or a closed mesh, with
/// a velocity.
#include <filesystem>
#include <memory>
#include <string>

#include "core/json_reader.h"
#include "core/obstacles.h"
#include "core/types.h"

namespace tide {

struct Region {
    /// "box" (min, max), "sphere" (center, radius), "ellipsoid" (center, radii), "cylinder"
    /// (center, axis, radius, length) or "mesh"
    std::string shape = "box";
    Vec3 min{0.4, 0.4, 0.4};
    Vec3 max{0.6, 0.6, 0.6};
    Vec3 center{0.5, 0.5, 0.5};
    Real radius = 0.1;
    Vec3 radii{0.1, 0.1, 0.1};                 ///< ellipsoid semi-axes along x, y, z
    Vec3 axis = Vec3::UnitY();                 ///< cylinder axis (unit)
    Real length = 0.1;                         ///< cylinder length along its axis
    std::shared_ptr<const MeshObstacle> mesh;  ///< shape "mesh": inside = its signed distance < 0
    Vec3 velocity = Vec3::Zero();              ///< initial velocity [m/s]

    Aabb bounds() const {
        if (shape == "sphere") return {center.array() - radius, center.array() + radius};
        if (shape == "ellipsoid") return {center - radii, center + radii};
        if (shape == "cylinder") {
            // Per axis: the half-length's projection plus the disk's extent.
            const Vec3 disk =
                radius * (Vec3::Ones() - axis.cwiseProduct(axis)).cwiseMax(0).cwiseSqrt();
            const Vec3 half = (length / 2) * axis.cwiseAbs() + disk;
            return {center - half, center + half};
        }
        if (shape == "mesh") return mesh->bounds();
        return {min, max};
    }
    bool contains(const Vec3& p) const {
        if (shape == "sphere") return (p - center).squaredNorm() <= radius * radius;
        if (shape == "ellipsoid") return (p - center).cwiseQuotient(radii).squaredNorm() <= 1;
        if (shape == "cylinder") {
            const Vec3 d = p - center;
            const Real along = d.dot(axis);
            return std::abs(along) <= length / 2 &&
                   (d - along * axis).squaredNorm() <= radius * radius;
        }
        if (shape == "mesh") return mesh->bounds().contains(p) && mesh->distance(p) < 0;
        return bounds().contains(p);
    }
};

/// Reads shape, its geometry and velocity; does not finish `r`, so callers can read keys of
/// their own (a fluid name, a material) from the same object. A mesh file is relative to the
/// folder of the scene file that names it.
inline Region read_region(JsonReader& r) {
    Region g;
    r.read_choice("shape", g.shape, {"box", "sphere", "ellipsoid", "cylinder", "mesh"},
                  "shape of the region");
    if (g.shape == "sphere") {
        r.read("center", g.center, Range{}, "sphere centre [m]");
        r.read("radius", g.radius, Range::positive(), "sphere radius [m]");
    } else if (g.shape == "ellipsoid") {
        r.read("center", g.center, Range{}, "ellipsoid centre [m]");
        r.read("radii", g.radii, Range::positive(), "ellipsoid semi-axes along x, y, z [m]");
    } else if (g.shape == "cylinder") {
        r.read("center", g.center, Range{}, "centre of the cylinder's axis [m]");
        r.read("axis", g.axis, Range{}, "direction of the axis (normalised) [-]");
        if (!(g.axis.norm() > 0)) r.fail("axis", "must not be zero");
        g.axis.normalize();
        r.read("radius", g.radius, Range::positive(), "cylinder radius [m]");
        r.read("length", g.length, Range::positive(), "cylinder length along its axis [m]");
    } else if (g.shape == "mesh") {
        std::string file;
        Real scale = 1;
        Vec3 translate = Vec3::Zero();
        if (!r.has("file")) r.fail("file", "missing; required for a region of shape \"mesh\"");
        r.read("file", file, "closed triangle mesh (OBJ, PLY, STL), relative to the scene file");
        r.read("scale", scale, Range::positive(),
               "uniform scale applied to the file's coordinates, before translate [m per unit]");
        r.read("translate", translate, Range{}, "offset added after scaling [m]");
        std::filesystem::path path(file);
        if (path.is_relative()) path = std::filesystem::path(r.file()).parent_path() / path;
        try {
            g.mesh = load_mesh_obstacle("region", path, scale, translate);
        } catch (const IoError& e) {
            throw IoError(r.file() + ": " + r.key_path("file") + ": " + e.what());
        }
    } else {
        r.read("min", g.min, Range{}, "box minimum corner [m]");
        r.read("max", g.max, Range{}, "box maximum corner [m]");
        if ((g.max.array() <= g.min.array()).any()) r.fail("max", "must exceed min on every axis");
    }
    r.read("velocity", g.velocity, Range{}, "initial velocity [m/s]");
    return g;
}

}  // namespace tide
