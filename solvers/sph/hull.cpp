#include "solvers/sph/hull.h"

#include <cmath>
#include <limits>

namespace tide::solvers {

bool SmallHull::add_face(int a, int b, int c, const Vec3& inside) {
    if (faces_ >= kMaxFaces) return false;
    Face f;
    f.v = {std::uint8_t(a), std::uint8_t(b), std::uint8_t(c)};
    Vec3 n =
        (p_[std::size_t(b)] - p_[std::size_t(a)]).cross(p_[std::size_t(c)] - p_[std::size_t(a)]);
    const Real len = n.norm();
    if (!(len > 0)) return false;
    n /= len;
    // Orient outwards: a point strictly inside the hull (the initial centroid) is below.
    if (n.dot(inside - p_[std::size_t(a)]) > 0) {
        std::swap(f.v[1], f.v[2]);
        n = -n;
    }
    f.normal = n;
    f.offset = n.dot(p_[std::size_t(a)]);
    face_[std::size_t(faces_++)] = f;
    return true;
}

bool SmallHull::build(const Vec3* points, int count, Real eps) {
    faces_ = 0;
    const int n = std::min(count, kMaxPoints);
    if (n < 4) return false;
    for (int i = 0; i < n; ++i) p_[std::size_t(i)] = points[i];
    // Initial tetrahedron: the two extreme points along x (or the widest axis), the point
    // farthest from their line, the point farthest from their plane.
    Aabb box;
    for (int i = 0; i < n; ++i) box.extend(p_[std::size_t(i)]);
    const Vec3 size = box.max - box.min;
    const Real extent = size.maxCoeff();
    if (!(extent > 0)) return false;
    // Relative to the set, but never below the round-off of its coordinates (PHYSICS.md
    // §2.10: 3 (|x| + |y| + |z|) epsilon), which matters in float builds.
    const Real reach = box.min.cwiseAbs().cwiseMax(box.max.cwiseAbs()).sum();
    const Real tol = std::max(eps * extent, 3 * reach * std::numeric_limits<Real>::epsilon());
    int axis = 0;
    size.maxCoeff(&axis);
    int i0 = 0, i1 = 0;
    for (int i = 1; i < n; ++i) {
        if (p_[std::size_t(i)][axis] < p_[std::size_t(i0)][axis]) i0 = i;
        if (p_[std::size_t(i)][axis] > p_[std::size_t(i1)][axis]) i1 = i;
    }
    const Vec3 a = p_[std::size_t(i0)], line = (p_[std::size_t(i1)] - a).normalized();
    int i2 = -1;
    Real best = tol;
    for (int i = 0; i < n; ++i) {
        const Vec3 d = p_[std::size_t(i)] - a;
        const Real dist = (d - d.dot(line) * line).norm();
        if (dist > best) best = dist, i2 = i;
    }
    if (i2 < 0) return false;
    const Vec3 plane = line.cross(p_[std::size_t(i2)] - a).normalized();
    int i3 = -1;
    best = tol;
    for (int i = 0; i < n; ++i) {
        const Real dist = std::abs(plane.dot(p_[std::size_t(i)] - a));
        if (dist > best) best = dist, i3 = i;
    }
    if (i3 < 0) return false;
    const Vec3 centre =
        (p_[std::size_t(i0)] + p_[std::size_t(i1)] + p_[std::size_t(i2)] + p_[std::size_t(i3)]) / 4;
    if (!add_face(i0, i1, i2, centre) || !add_face(i0, i1, i3, centre) ||
        !add_face(i0, i2, i3, centre) || !add_face(i1, i2, i3, centre))
        return false;

    // Insert the other points. A point sees the faces it is above; the edges of the seen
    // region that border an unseen face (the horizon) each make a new face with the point.
    std::array<std::uint8_t, kMaxFaces> seen{};
    std::array<std::array<std::uint8_t, 2>, 3 * kMaxFaces> horizon{};
    for (int q = 0; q < n; ++q) {
        if (q == i0 || q == i1 || q == i2 || q == i3) continue;
        const Vec3& x = p_[std::size_t(q)];
        int visible = 0;
        for (int f = 0; f < faces_; ++f) {
            seen[std::size_t(f)] =
                face_[std::size_t(f)].normal.dot(x) - face_[std::size_t(f)].offset > tol;
            visible += seen[std::size_t(f)];
        }
        if (visible == 0) continue;  // inside or on the hull
        // Every hull edge appears once in each direction, so a seen face's edge (u, w) is on
        // the horizon when its twin (w, u) is not an edge of a seen face: mark the seen
        // edges in a bit table, then keep those whose twin is unmarked.
        std::array<std::uint64_t, kMaxPoints> marked{};
        for (int f = 0; f < faces_; ++f) {
            if (!seen[std::size_t(f)]) continue;
            const auto& v = face_[std::size_t(f)].v;
            for (int e = 0; e < 3; ++e)
                marked[v[std::size_t(e)]] |= 1ull << v[std::size_t((e + 1) % 3)];
        }
        int edges = 0;
        for (int f = 0; f < faces_; ++f) {
            if (!seen[std::size_t(f)]) continue;
            const auto& v = face_[std::size_t(f)].v;
            for (int e = 0; e < 3; ++e) {
                const int u = v[std::size_t(e)], w = v[std::size_t((e + 1) % 3)];
                if (!(marked[std::size_t(w)] >> u & 1))
                    horizon[std::size_t(edges++)] = {std::uint8_t(u), std::uint8_t(w)};
            }
        }
        // Drop the seen faces (compact), then fan the horizon to q.
        int kept = 0;
        for (int f = 0; f < faces_; ++f)
            if (!seen[std::size_t(f)]) face_[std::size_t(kept++)] = face_[std::size_t(f)];
        faces_ = kept;
        for (int e = 0; e < edges; ++e)
            if (!add_face(horizon[std::size_t(e)][0], horizon[std::size_t(e)][1], q, centre))
                return false;
    }
    return true;
}

bool SmallHull::assign(const Vec3* points, int count, const std::array<int, 3>* faces,
                       int face_count) {
    faces_ = 0;
    if (count < 4 || count > kMaxPoints || face_count < 4 || face_count > kMaxFaces) return false;
    for (int i = 0; i < count; ++i) p_[std::size_t(i)] = points[i];
    for (int f = 0; f < face_count; ++f) {
        const auto& t = faces[f];
        Vec3 n = (points[t[1]] - points[t[0]]).cross(points[t[2]] - points[t[0]]);
        const Real len = n.norm();
        if (!(len > 0)) return faces_ = 0, false;
        n /= len;
        face_[std::size_t(faces_++)] = {
            {std::uint8_t(t[0]), std::uint8_t(t[1]), std::uint8_t(t[2])}, n, n.dot(points[t[0]])};
    }
    return true;
}

bool SmallHull::contains(const Vec3& x, Real margin) const {
    if (faces_ == 0) return false;
    for (int f = 0; f < faces_; ++f)
        if (face_[std::size_t(f)].normal.dot(x) - face_[std::size_t(f)].offset >= -margin)
            return false;
    return true;
}

Real SmallHull::exit_distance(const Vec3& x, const Vec3& d) const {
    // PHYSICS.md §2.6: t* = min over faces facing along d of n.(p_f - x) / (n.d).
    Real t = std::numeric_limits<Real>::infinity();
    for (int f = 0; f < faces_; ++f) {
        const Real nd = face_[std::size_t(f)].normal.dot(d);
        if (nd <= 0) continue;
        t = std::min(t, (face_[std::size_t(f)].offset - face_[std::size_t(f)].normal.dot(x)) / nd);
    }
    return std::max(t, Real(0));
}

Vec3 SmallHull::nearest_face_normal(const Vec3& x) const {
    Real best = -std::numeric_limits<Real>::infinity();
    Vec3 n = Vec3::UnitY();
    for (int f = 0; f < faces_; ++f) {
        const Real s = face_[std::size_t(f)].normal.dot(x) - face_[std::size_t(f)].offset;
        if (s > best) best = s, n = face_[std::size_t(f)].normal;
    }
    return n;
}

}  // namespace tide::solvers
