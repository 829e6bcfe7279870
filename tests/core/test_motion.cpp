// Keyframed obstacle motion: poses and velocities against hand-computed values, the velocity
// as the exact derivative of the pose, moving signed distances, and strict reading.
#include <gtest/gtest.h>

#include <cmath>
#include <numbers>

#include "core/error.h"
#include "core/json_reader.h"
#include "core/motion.h"
#include "core/obstacles.h"

namespace tide {
namespace {

constexpr bool kDouble = std::is_same_v<Real, double>;
const Real kTight = kDouble ? Real(1e-12) : Real(2e-6);

Keyframe key(Real t, const Vec3& translate, const Vec3& rotate_deg = Vec3::Zero(), Real scale = 1) {
    return {t, translate, rotate_deg, scale};
}

TEST(Motion, LinearKeysGiveHandComputedPosesAndVelocities) {
    const Motion m({key(0, Vec3(0, 0, 0)), key(2, Vec3(1, 0, 0), Vec3(0, 90, 0), 2)},
                   Motion::Interpolation::linear, Motion::Extrapolation::hold, Vec3(0, 1, 0));
    const Pose p = m.at(1);
    EXPECT_NEAR(p.center.x(), 0.5, kTight);  // pivot (0, 1, 0) + translate (0.5, 0, 0)
    EXPECT_NEAR(p.center.y(), 1, kTight);
    EXPECT_NEAR(p.velocity.x(), 0.5, kTight);
    EXPECT_NEAR(p.scale, 1.5, kTight);
    EXPECT_NEAR(p.scale_rate, 0.5, kTight);
    // 45 degrees about y: R (1, 0, 0) = (cos 45, 0, -sin 45); omega = 45 deg/s about +y.
    const Vec3 ex = p.rotation * Vec3::UnitX();
    EXPECT_NEAR(ex.x(), std::sqrt(0.5), kTight);
    EXPECT_NEAR(ex.z(), -std::sqrt(0.5), kTight);
    EXPECT_NEAR(p.omega.y(), std::numbers::pi / 4, kTight);
    EXPECT_NEAR(p.omega.x(), 0, kTight);
    EXPECT_NEAR(p.omega.z(), 0, kTight);
    // A body point one metre along x of the pivot: c + s R (1, 0, 0).
    const Vec3 x = p.to_world(Vec3(1, 1, 0));
    EXPECT_NEAR(x.x(), 0.5 + 1.5 * std::sqrt(0.5), kTight);
    EXPECT_NEAR(x.z(), -1.5 * std::sqrt(0.5), kTight);
    EXPECT_LT((p.to_body(x) - Vec3(1, 1, 0)).norm(), 10 * kTight);
    // Held at rest before the first key and after the last.
    EXPECT_FALSE(m.at(-1).moves());
    EXPECT_NEAR(m.at(5).center.x(), 1, kTight);
    EXPECT_FALSE(m.at(5).moves());
}

TEST(Motion, SmoothKeysEaseInAndOutAndPassThroughEveryKey) {
    const Motion m({key(0, Vec3(0, 0, 0)), key(1, Vec3(1, 0, 0)), key(3, Vec3(1, 2, 0))},
                   Motion::Interpolation::smooth, Motion::Extrapolation::hold, Vec3::Zero());
    EXPECT_NEAR(m.at(1).center.x(), 1, kTight);
    EXPECT_NEAR(m.at(3).center.y(), 2, kTight);
    EXPECT_NEAR(m.at(0).velocity.norm(), 0, kTight);  // flat at the end keys
    EXPECT_NEAR(m.at(3).velocity.norm(), 0, kTight);
    // Catmull-Rom at the middle key: (p2 - p0) / (t2 - t0) = (1, 2, 0) / 3.
    EXPECT_NEAR(m.at(1).velocity.x(), 1.0 / 3, kTight);
    EXPECT_NEAR(m.at(1).velocity.y(), 2.0 / 3, kTight);
    // Two keys: smoothstep, halfway at the middle time with 1.5 times the mean speed.
    const Motion two({key(0, Vec3(0, 0, 0)), key(2, Vec3(0, 4, 0))}, Motion::Interpolation::smooth,
                     Motion::Extrapolation::hold, Vec3::Zero());
    EXPECT_NEAR(two.at(1).center.y(), 2, kTight);
    EXPECT_NEAR(two.at(1).velocity.y(), 3, kTight);
}

TEST(Motion, ACycledSpinTurnsOnThroughTheSeam) {
    // Keys at 0, 180 and 360 degrees about y, smooth and cycled: the pose is the same at
    // both ends and the turn keeps its rate, pi rad/s, through the seam.
    const Motion spin({key(0, Vec3::Zero()), key(1, Vec3::Zero(), Vec3(0, 180, 0)),
                       key(2, Vec3::Zero(), Vec3(0, 360, 0))},
                      Motion::Interpolation::smooth, Motion::Extrapolation::cycle, Vec3::Zero());
    for (Real t : {Real(0), Real(1), Real(2), Real(2.5)})
        EXPECT_NEAR(spin.at(t).omega.y(), std::numbers::pi, 10 * kTight) << "t = " << t;
}

TEST(Motion, TheVelocityIsTheDerivativeOfThePose) {
    // Every channel at once, smooth and cycled: a body point's central difference over a
    // small time step matches velocity_at at that point.
    const Motion m({key(0, Vec3(0, 0, 0), Vec3(0, 0, 0), 1),
                    key(0.7, Vec3(0.3, -0.1, 0.2), Vec3(30, -20, 45), 1.3),
                    key(1.5, Vec3(-0.2, 0.4, 0.1), Vec3(-10, 60, 90), 0.8),
                    key(2, Vec3(0, 0, 0), Vec3(0, 0, 0), 1)},
                   Motion::Interpolation::smooth, Motion::Extrapolation::cycle, Vec3(0.1, 0.2, 0));
    const Vec3 body(0.4, -0.3, 0.25);
    const Real dt = kDouble ? Real(1e-6) : Real(1e-3);
    for (Real t : {Real(0.2), Real(0.9), Real(1.7), Real(3.3)}) {
        const Vec3 x = m.at(t).to_world(body);
        const Vec3 difference =
            (m.at(t + dt).to_world(body) - m.at(t - dt).to_world(body)) / (2 * dt);
        const Vec3 velocity = m.at(t).velocity_at(x);
        EXPECT_LT((difference - velocity).norm(), kDouble ? 1e-7 : 5e-2 * velocity.norm())
            << "t = " << t;
    }
    // Cycled: the span repeats.
    EXPECT_LT((m.at(0.5).center - m.at(2.5).center).norm(), 10 * kTight);
}

TEST(Motion, AMovingSphereHasItsDistanceNormalAndSurfaceVelocityWhereverItIs) {
    auto sphere = std::make_unique<SphereObstacle>("ball", Vec3(0, 0, 0), Real(0.5));
    MovingObstacle moving(
        std::move(sphere),
        Motion({key(0, Vec3(0, 0, 0)), key(1, Vec3(2, 0, 0), Vec3(0, 0, 90))},
               Motion::Interpolation::linear, Motion::Extrapolation::hold, Vec3::Zero()));
    moving.set_time(0.5);
    EXPECT_NEAR(moving.distance(Vec3(1, 0, 0)), -0.5, kTight);  // its centre is at x = 1
    EXPECT_NEAR(moving.distance(Vec3(1, 1, 0)), 0.5, kTight);
    EXPECT_LT((moving.normal(Vec3(1, 1, 0)) - Vec3::UnitY()).norm(), 10 * kTight);
    // v = (2, 0, 0) + omega x r, omega = (0, 0, pi/2): at the top (r = (0, 0.5, 0)).
    const Vec3 v = moving.velocity(Vec3(1, 0.5, 0));
    EXPECT_NEAR(v.x(), 2 - 0.25 * std::numbers::pi, kTight);
    EXPECT_NEAR(v.y(), 0, kTight);
    EXPECT_NEAR(moving.max_surface_speed(), 2 + 0.5 * std::numbers::pi * std::sqrt(3) * 0.5,
                kDouble ? 1e-9 : 1e-5);  // the farthest corner of its bounds turning
    EXPECT_LT(std::abs(moving.bounds().center().x() - 1), kTight);
    // A set poses the moving obstacle and updates its bounds for the distance queries.
    ObstacleSet set;
    set.add(std::make_unique<MovingObstacle>(
        std::make_unique<SphereObstacle>("ball", Vec3(0, 0, 0), Real(0.5)),
        Motion({key(0, Vec3(0, 0, 0)), key(1, Vec3(2, 0, 0))}, Motion::Interpolation::linear,
               Motion::Extrapolation::hold, Vec3::Zero())));
    EXPECT_TRUE(set.moves());
    set.set_time(1);
    EXPECT_NEAR(set.distance(Vec3(2, 0, 0)), -0.5, kTight);
    EXPECT_NEAR(set.closest(Vec3(2, 0.75, 0)).distance, 0.25, kTight);
}

std::unique_ptr<Obstacle> read_one(const std::string& text) {
    const Json j = Json::parse(text);
    JsonReader r(j, "scene.json", "/obstacles/0");
    return read_obstacle(r, ".");
}

TEST(Motion, KeysThatNeverLeaveThePoseAsWrittenAreNoMotion) {
    const auto still = read_one(R"({"type": "sphere", "center": [0, 0, 0], "radius": 0.1,
        "motion": {"keyframes": [{"time": 0}, {"time": 1}]}})");
    EXPECT_EQ(dynamic_cast<const MovingObstacle*>(still.get()), nullptr);
    const auto moving = read_one(R"({"type": "sphere", "center": [0, 0, 0], "radius": 0.1,
        "pivot": [0, 1, 0], "motion": {"keyframes": [{"time": 0},
        {"time": 1, "rotate_deg": [0, 0, 90]}], "interpolation": "linear"}})");
    ASSERT_NE(dynamic_cast<const MovingObstacle*>(moving.get()), nullptr);
    EXPECT_TRUE(moving->moves());
    moving->set_time(1);  // a quarter turn about (0, 1, 0) carries the centre to (1, 1, 0)
    EXPECT_NEAR(moving->distance(Vec3(1, 1, 0)), -0.1, 10 * kTight);
}

TEST(Motion, BadKeysAreOneErrorNamingTheirPath) {
    auto expect_error = [](const std::string& text, const std::string& path) {
        try {
            read_one(text);
            ADD_FAILURE() << "expected ConfigError for " << text;
        } catch (const ConfigError& e) {
            EXPECT_NE(std::string(e.what()).find(path), std::string::npos) << e.what();
        }
    };
    const std::string sphere = R"({"type": "sphere", "center": [0, 0, 0], "radius": 0.1, )";
    expect_error(sphere + R"("motion": {"keyframes": [{"time": 1}, {"time": 0.5}]}})",
                 "/obstacles/0/motion/keyframes/1/time");
    expect_error(sphere + R"("motion": {"keyframes": []}})", "/obstacles/0/motion/keyframes");
    expect_error(sphere + R"("motion": {"keyframes": [{"translate": [1, 0, 0]}]}})",
                 "/obstacles/0/motion/keyframes/0/time");
    expect_error(sphere + R"("motion": {"keyframes": [{"time": 0, "scale": 0}]}})",
                 "/obstacles/0/motion/keyframes/0/scale");
    expect_error(sphere + R"("motion": {"keyframes": [{"time": 0}], "extrapolate": "loop"}})",
                 "/obstacles/0/motion/extrapolate");
    expect_error(sphere + R"("motion": {"keyframes": [{"time": 0, "rotate": [0, 0, 9]}]}})",
                 "/obstacles/0/motion/keyframes/0/rotate");
}

}  // namespace
}  // namespace tide
