#pragma once
/// Keyframed rigid motion of an obstacle: translation, rotation about a pivot and uniform
/// scale, each channel interpolated between keys as an animation package does (every
/// component of translate, rotate_deg and scale is its own curve, as Blender's F-curves).
///
/// A body point p (the obstacle as written in the scene) is at
///     x = c(t) + s(t) R(t) (p - pivot),   c(t) = pivot + translate(t),
/// with R = Rz(rz) Ry(ry) Rx(rx) (Euler XYZ, the x rotation applied first, Blender's
/// default). The surface velocity is the exact time derivative of that map,
///     v(x) = dc/dt + omega x (x - c) + (ds/dt / s) (x - c),   [omega]_x = dR/dt R^T,
/// from the interpolating curves' own derivatives, not a difference of poses.
#include <string>
#include <vector>

#include "core/types.h"

namespace tide {

class JsonReader;

struct Keyframe {
    Real time = 0;                   ///< [s]
    Vec3 translate = Vec3::Zero();   ///< [m]
    Vec3 rotate_deg = Vec3::Zero();  ///< Euler XYZ [degrees]
    Real scale = 1;                  ///< uniform [-]
};

/// Where a motion puts its body at one time, and how fast it moves there.
struct Pose {
    Mat3 rotation = Mat3::Identity();
    Vec3 center = Vec3::Zero();  ///< where the pivot is [m]
    Vec3 pivot = Vec3::Zero();   ///< the pivot in the body's own frame [m]
    Real scale = 1;
    Vec3 velocity = Vec3::Zero();  ///< of the pivot [m/s]
    Vec3 omega = Vec3::Zero();     ///< angular velocity [rad/s]
    Real scale_rate = 0;           ///< ds/dt [1/s]

    Vec3 to_world(const Vec3& body) const { return center + scale * (rotation * (body - pivot)); }
    Vec3 to_body(const Vec3& world) const {
        return pivot + rotation.transpose() * (world - center) / scale;
    }
    /// Velocity of the body material at the world point x [m/s].
    Vec3 velocity_at(const Vec3& x) const {
        const Vec3 r = x - center;
        return velocity + omega.cross(r) + (scale_rate / scale) * r;
    }
    bool moves() const {
        return velocity != Vec3::Zero() || omega != Vec3::Zero() || scale_rate != 0;
    }
};

class Motion {
  public:
    enum class Interpolation { linear, smooth };
    enum class Extrapolation { hold, cycle };

    /// Keys in strictly increasing time, at least one; scale > 0. Throws ConfigError.
    Motion(std::vector<Keyframe> keys, Interpolation interpolation, Extrapolation extrapolation,
           const Vec3& pivot);

    /// The pose at time t [s]. Before the first key and after the last, `hold` keeps the end
    /// pose at rest; `cycle` repeats the keys' span (a seamless loop wants the last key equal
    /// to the first). `smooth` is a cubic Hermite curve per channel through the keys with
    /// Catmull-Rom tangents inside and flat tangents at the ends (a move eases in and out);
    /// cycled, the ends take the tangent across the seam, each channel shifted by its change
    /// over the cycle (a spin keyed 0 to 360 degrees turns on at the same rate).
    Pose at(Real t) const;

    const std::vector<Keyframe>& keys() const { return keys_; }
    const Vec3& pivot() const { return pivot_; }
    /// True when some channel changes between keys.
    bool moves() const { return moves_; }

  private:
    bool changes() const;
    std::vector<Keyframe> keys_;
    Interpolation interpolation_;
    Extrapolation extrapolation_;
    Vec3 pivot_;
    bool moves_ = false;
};

/// Reads a `motion` block: {"keyframes": [{"time", "translate", "rotate_deg", "scale"}, ...],
/// "interpolation", "extrapolate"} about `pivot`. Calls r.finish(). Keys out of order or a
/// scale <= 0 are one ConfigError naming the JSON path.
Motion read_motion(JsonReader& r, const Vec3& pivot);

}  // namespace tide
