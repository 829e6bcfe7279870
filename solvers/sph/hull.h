#pragma once
/// A fixed-capacity, allocation-free 3-D convex hull for the small neighbourhoods of the
/// Mao & Yang 2006 collision test (PHYSICS.md §2.4, §2.10): incremental insertion (each point
/// outside the current hull replaces the faces it sees by a fan over their horizon), from an
/// initial tetrahedron of extreme points. Degenerate (flat) point sets give no hull.
#include <array>
#include <cstdint>

#include "core/types.h"

namespace tide::solvers {

class SmallHull {
  public:
    static constexpr int kMaxPoints = 64;
    static constexpr int kMaxFaces = 2 * kMaxPoints;

    struct Face {
        std::array<std::uint8_t, 3> v;  ///< counter-clockwise seen from outside
        Vec3 normal;                    ///< outward unit normal
        Real offset;                    ///< normal . x for x on the face
    };

    /// Builds the hull of `count` points (at most kMaxPoints; extra points are ignored).
    /// Returns false for fewer than 4 points or a flat set (relative tolerance `eps` of the
    /// set's extent).
    bool build(const Vec3* points, int count, Real eps = Real(1e-9));

    /// Takes a hull built elsewhere: triangles of point indices, counter-clockwise seen from
    /// outside. Returns false (and holds no hull) for a degenerate face or too many faces.
    bool assign(const Vec3* points, int count, const std::array<int, 3>* faces, int face_count);

    int face_count() const { return faces_; }
    const Face& face(int f) const { return face_[std::size_t(f)]; }
    /// Strictly inside: n_f . x - offset_f < -margin for every face.
    bool contains(const Vec3& x, Real margin) const;
    /// Distance t >= 0 along unit direction d from x (inside) to where the ray leaves the
    /// hull; +infinity if it does not (x outside, d degenerate).
    Real exit_distance(const Vec3& x, const Vec3& d) const;
    /// Outward normal of the face nearest to x.
    Vec3 nearest_face_normal(const Vec3& x) const;

  private:
    bool add_face(int a, int b, int c, const Vec3& inside);

    std::array<Vec3, kMaxPoints> p_{};
    std::array<Face, kMaxFaces> face_{};
    int faces_ = 0;
};

/// The reference: CGAL's convex_hull_3 (exact predicates) of the first min(count,
/// SmallHull::kMaxPoints) points, into `hull`. False for fewer than 4 points or a flat set.
/// About 15 times slower than SmallHull::build; CGAL stays in its own translation unit.
bool cgal_hull(const Vec3* points, int count, SmallHull& hull);

}  // namespace tide::solvers
