#include "core/motion.h"

#include <algorithm>
#include <cmath>
#include <numbers>
#include <sstream>
#include <string>

#include "core/error.h"
#include "core/json_reader.h"

namespace tide {

namespace {

constexpr int kChannels = 7;  // translate xyz, rotate xyz [rad], scale

using Channels = Eigen::Matrix<Real, kChannels, 1>;

Channels channels(const Keyframe& k) {
    Channels c;
    c << k.translate, k.rotate_deg * Real(std::numbers::pi / 180), k.scale;
    return c;
}

/// R = Rz Ry Rx and its time derivative from the angles and their rates.
void rotation(const Vec3& a, const Vec3& rate, Mat3& R, Mat3& dR) {
    const Real cx = std::cos(a.x()), sx = std::sin(a.x()), cy = std::cos(a.y()),
               sy = std::sin(a.y()), cz = std::cos(a.z()), sz = std::sin(a.z());
    Mat3 Rx, Ry, Rz, dRx, dRy, dRz;
    Rx << 1, 0, 0, 0, cx, -sx, 0, sx, cx;
    Ry << cy, 0, sy, 0, 1, 0, -sy, 0, cy;
    Rz << cz, -sz, 0, sz, cz, 0, 0, 0, 1;
    dRx << 0, 0, 0, 0, -sx, -cx, 0, cx, -sx;
    dRy << -sy, 0, cy, 0, 0, 0, -cy, 0, -sy;
    dRz << -sz, -cz, 0, cz, -sz, 0, 0, 0, 0;
    R = Rz * Ry * Rx;
    dR = rate.z() * dRz * Ry * Rx + rate.x() * Rz * Ry * dRx + rate.y() * Rz * dRy * Rx;
}

}  // namespace

Motion::Motion(std::vector<Keyframe> keys, Interpolation interpolation, Extrapolation extrapolation,
               const Vec3& pivot)
    : keys_(std::move(keys)),
      interpolation_(interpolation),
      extrapolation_(extrapolation),
      pivot_(pivot) {
    if (keys_.empty()) throw ConfigError("motion: needs at least one keyframe");
    moves_ = changes();
    for (std::size_t k = 0; k < keys_.size(); ++k) {
        if (!(keys_[k].scale > 0))
            throw ConfigError("motion: keyframe " + std::to_string(k) + ": scale must be > 0");
        if (k > 0 && !(keys_[k].time > keys_[k - 1].time))
            throw ConfigError("motion: keyframe " + std::to_string(k) +
                              ": times must increase strictly");
    }
}

bool Motion::changes() const {
    for (const Keyframe& k : keys_)
        if (channels(k) != channels(keys_.front())) return true;
    return false;
}

Pose Motion::at(Real t) const {
    const std::size_t n = keys_.size();
    const Real t0 = keys_.front().time, t1 = keys_.back().time, span = t1 - t0;
    const bool cycle = extrapolation_ == Extrapolation::cycle && n > 1;
    // (clamped: the wrap's rounding can land a hair outside the span)
    if (cycle) t = std::clamp(t0 + (t - t0) - span * std::floor((t - t0) / span), t0, t1);
    Channels value = channels(keys_.front()), rate = Channels::Zero();
    if (n > 1 && t >= t0 && t <= t1) {
        std::size_t k = 0;  // the key interval [k, k+1] holding t
        while (k + 2 < n && t >= keys_[k + 1].time) ++k;
        const Keyframe &a = keys_[k], &b = keys_[k + 1];
        const Real h = b.time - a.time, u = (t - a.time) / h;
        const Channels pa = channels(a), pb = channels(b);
        if (interpolation_ == Interpolation::linear) {
            value = pa + u * (pb - pa);
            rate = (pb - pa) / h;
        } else {
            // Catmull-Rom tangents [per second] inside; flat at the ends, or across the seam
            // when cycling (the keys before and after it: the first key is the last).
            auto tangent = [&](std::size_t i) -> Channels {
                if (i > 0 && i + 1 < n)
                    return (channels(keys_[i + 1]) - channels(keys_[i - 1])) /
                           (keys_[i + 1].time - keys_[i - 1].time);
                if (!cycle || n < 3) return Channels::Zero();
                // The key before the seam, shifted by the cycle's own change of each channel
                // (a spin from 0 to 360 degrees turns on through the seam).
                const Keyframe &before = keys_[n - 2], &after = keys_[1];
                const Channels shift = channels(keys_.back()) - channels(keys_.front());
                return (channels(after) - (channels(before) - shift)) /
                       ((after.time - t0) + (t1 - before.time));
            };
            const Channels ma = h * tangent(k), mb = h * tangent(k + 1);
            const Real u2 = u * u, u3 = u2 * u;
            value = (2 * u3 - 3 * u2 + 1) * pa + (u3 - 2 * u2 + u) * ma + (-2 * u3 + 3 * u2) * pb +
                    (u3 - u2) * mb;
            rate = ((6 * u2 - 6 * u) * pa + (3 * u2 - 4 * u + 1) * ma + (-6 * u2 + 6 * u) * pb +
                    (3 * u2 - 2 * u) * mb) /
                   h;
        }
    } else if (n > 1 && t > t1) {
        value = channels(keys_.back());
    }
    Pose p;
    p.pivot = pivot_;
    p.center = pivot_ + value.head<3>();
    p.velocity = rate.head<3>();
    p.scale = value[6];
    p.scale_rate = rate[6];
    Mat3 dR;
    rotation(value.segment<3>(3), rate.segment<3>(3), p.rotation, dR);
    const Mat3 w = dR * p.rotation.transpose();  // skew-symmetric: [omega]_x
    p.omega << w(2, 1), w(0, 2), w(1, 0);
    return p;
}

Motion read_motion(JsonReader& r, const Vec3& pivot) {
    std::vector<Keyframe> keys;
    auto blocks = r.objects("keyframes", "poses at times, in increasing time");
    if (blocks.empty()) r.fail("keyframes", "missing or empty; a motion needs at least one key");
    for (std::size_t k = 0; k < blocks.size(); ++k) {
        JsonReader& b = blocks[k];
        Keyframe key;
        if (!b.has("time")) b.fail("time", "missing; every keyframe needs one");
        b.read("time", key.time, Range{}, "time of the key [s]");
        b.read("translate", key.translate, Range{},
               "offset of the obstacle from where it is written [m]");
        b.read("rotate_deg", key.rotate_deg, Range{},
               "rotation about the pivot, Euler XYZ (x first) [degrees]");
        b.read("scale", key.scale, Range::positive(), "uniform scale about the pivot [-]");
        if (k > 0 && !(key.time > keys.back().time)) {
            std::ostringstream message;
            message << "must be later than the previous key's " << keys.back().time << " s, got "
                    << key.time;
            b.fail("time", message.str());
        }
        b.finish();
        keys.push_back(key);
    }
    std::string interpolation = "smooth", extrapolation = "hold";
    r.read_choice("interpolation", interpolation, {"linear", "smooth"},
                  "between keys: linear, or smooth (cubic, easing in and out at the end keys)");
    r.read_choice("extrapolate", extrapolation, {"hold", "cycle"},
                  "outside the keys: hold the end pose, or cycle the keys' span");
    r.finish();
    return Motion(
        std::move(keys),
        interpolation == "linear" ? Motion::Interpolation::linear : Motion::Interpolation::smooth,
        extrapolation == "cycle" ? Motion::Extrapolation::cycle : Motion::Extrapolation::hold,
        pivot);
}

}  // namespace tide
