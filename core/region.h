#pragma once
/// Where material starts, for every solver's sources: a box or a sphere, with a velocity.
#include <string>

#include "core/json_reader.h"
#include "core/types.h"

namespace tide {

struct Region {
    std::string shape = "box";  ///< "box" (min, max) or "sphere" (center, radius)
    Vec3 min{0.4, 0.4, 0.4};
    Vec3 max{0.6, 0.6, 0.6};
    Vec3 center{0.5, 0.5, 0.5};
    Real radius = 0.1;
    Vec3 velocity = Vec3::Zero();  ///< initial velocity [m/s]

    Aabb bounds() const {
        if (shape == "sphere") return {center.array() - radius, center.array() + radius};
        return {min, max};
    }
    bool contains(const Vec3& p) const {
        if (shape == "sphere") return (p - center).squaredNorm() <= radius * radius;
        return bounds().contains(p);
    }
};

/// Reads shape, its geometry and velocity; does not finish `r`, so callers can read keys of
/// their own (a fluid name, a material) from the same object.
inline Region read_region(JsonReader& r) {
    Region g;
    r.read_choice("shape", g.shape, {"box", "sphere"}, "shape of the region");
    if (g.shape == "sphere") {
        r.read("center", g.center, Range{}, "sphere centre [m]");
        r.read("radius", g.radius, Range::positive(), "sphere radius [m]");
    } else {
        r.read("min", g.min, Range{}, "box minimum corner [m]");
        r.read("max", g.max, Range{}, "box maximum corner [m]");
        if ((g.max.array() <= g.min.array()).any()) r.fail("max", "must exceed min on every axis");
    }
    r.read("velocity", g.velocity, Range{}, "initial velocity [m/s]");
    return g;
}

}  // namespace tide
