#pragma once
/// Scalar and vector types shared by every layer. `Real` is chosen at configure time
/// (TIDE_REAL_DOUBLE); geometry written to files and drawn is single precision.
#include <Eigen/Core>
#include <Eigen/Geometry>
#include <algorithm>
#include <cstdint>
#include <limits>

namespace tide {

#ifdef TIDE_REAL_DOUBLE
using Real = double;
#else
using Real = float;
#endif

using Vec3 = Eigen::Matrix<Real, 3, 1>;
using Mat3 = Eigen::Matrix<Real, 3, 3>;
using Vec3i = Eigen::Vector3i;
using Vec3f = Eigen::Vector3f;
using Vec2f = Eigen::Vector2f;
using Tri = Eigen::Matrix<std::int32_t, 3, 1>;

/// Axis-aligned box; empty when min > max on any axis.
struct Aabb {
    Vec3 min = Vec3::Constant(std::numeric_limits<Real>::max());
    Vec3 max = Vec3::Constant(std::numeric_limits<Real>::lowest());

    void extend(const Vec3& p) {
        min = min.cwiseMin(p);
        max = max.cwiseMax(p);
    }
    void extend(const Aabb& b) {
        min = min.cwiseMin(b.min);
        max = max.cwiseMax(b.max);
    }
    bool empty() const { return (min.array() > max.array()).any(); }
    bool contains(const Vec3& p) const {
        return (p.array() >= min.array()).all() && (p.array() <= max.array()).all();
    }
    bool overlaps(const Aabb& b) const {
        return (min.array() <= b.max.array()).all() && (b.min.array() <= max.array()).all();
    }
    Vec3 size() const { return max - min; }
    Vec3 center() const { return Real(0.5) * (min + max); }
    Aabb padded(Real r) const { return {min.array() - r, max.array() + r}; }
    /// Corner c in [0, 8): bit 0 picks max over min in x, bit 1 in y, bit 2 in z.
    Vec3 corner(int c) const {
        return {(c & 1) ? max.x() : min.x(), (c & 2) ? max.y() : min.y(),
                (c & 4) ? max.z() : min.z()};
    }
};

}  // namespace tide
