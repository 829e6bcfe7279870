// Mesh animation from files: the walking leg of the `wading` preset (scenes/assets/leg.glb,
// made by tools/blender/make_leg.py) sampled by assimp's reading against the poses the
// script keyed and against Blender's own evaluation; the animated obstacle's refit and
// surface velocity; strict reading of the `animation` block.
#include <gtest/gtest.h>
#include <unistd.h>

#include <cstdlib>
#include <filesystem>
#include <limits>

#include "core/error.h"
#include "core/files.h"
#include "core/json_reader.h"
#include "core/mesh_animation.h"
#include "core/obstacles.h"

namespace tide {
namespace {

namespace fs = std::filesystem;
using V3 = Eigen::Vector3d;

const fs::path kLeg = fs::path(TIDE_SOURCE_DIR) / "scenes/assets/leg.glb";

std::vector<V3> sampled(const MeshAnimation& a, double t) {
    std::vector<V3> x;
    a.sample(0, t, x);
    return x;
}

TEST(MeshAnimation, TheLegFileHoldsOneWalkOfThreeSeconds) {
    const MeshAnimation leg(kLeg);
    ASSERT_EQ(leg.clips(), std::vector<std::string>{"walk"});
    EXPECT_NEAR(leg.duration(0), 3.0, 1e-9);
    EXPECT_EQ(leg.vertex_count(), 986u);  // 41 rings of 24 and two poles
    EXPECT_EQ(leg.triangles().size(), 1968u);
    // At the start the leg hangs straight under the hip at x = -0.45 m: the ankle's pole
    // 6 cm - 4.5 cm up, the hip's 82 cm + 7 cm, the thigh 7 cm round.
    const std::vector<V3> x = sampled(leg, 0);
    V3 lo = V3::Constant(1e9), hi = -lo;
    for (const V3& p : x) lo = lo.cwiseMin(p), hi = hi.cwiseMax(p);
    EXPECT_NEAR(lo.y(), 0.015, 1e-6);
    EXPECT_NEAR(hi.y(), 0.89, 1e-6);
    EXPECT_NEAR(lo.x(), -0.52, 1e-6);
    EXPECT_NEAR(hi.x(), -0.38, 1e-6);
    EXPECT_NEAR(hi.z(), 0.07, 1e-6);
}

TEST(MeshAnimation, OneStrideLaterTheLegIsThePoseMovedOnByThePaceTimesThePeriod) {
    // A stride takes 1.5 s, and the hip moves on at 0.3 m/s in the meantime.
    const MeshAnimation leg(kLeg);
    for (double t : {0.0, 0.25, 0.875}) {
        const std::vector<V3> a = sampled(leg, t), b = sampled(leg, t + 1.5);
        double worst = 0;
        for (std::size_t i = 0; i < a.size(); ++i)
            worst = std::max(worst, (b[i] - a[i] - V3(0.45, 0, 0)).norm());
        EXPECT_LT(worst, 1e-6) << "t = " << t;
    }
    // Before the clip and after it, the first and last poses hold.
    EXPECT_EQ(sampled(leg, -1.0), sampled(leg, 0.0));
    EXPECT_EQ(sampled(leg, 5.0), sampled(leg, 3.0));
}

bool have_blender() { return std::system("command -v blender >/dev/null 2>&1") == 0; }

/// Blender's evaluation of `file` (tools/blender/sample_animation.py, into `dir`) against
/// tide's sampling of its first clip, at each of `times`: the farthest any of Blender's
/// vertices lies from the nearest of ours (Blender may order them its own way), and the
/// diagonal of our vertices' bounds [file units].
struct BlenderDifference {
    double farthest = 0, size = 0;
};
std::vector<BlenderDifference> blender_differences(const fs::path& file,
                                                   const std::vector<double>& times,
                                                   const fs::path& dir) {
    std::string cmd = "blender -b --factory-startup -P " + std::string(TIDE_SOURCE_DIR) +
                      "/tools/blender/sample_animation.py -- " + file.string() + " " +
                      (dir / "blender.json").string();
    for (double t : times) cmd += " " + std::to_string(t);
    cmd += " >" + (dir / "log.txt").string() + " 2>&1";
    EXPECT_EQ(std::system(cmd.c_str()), 0) << read_text_file(dir / "log.txt");
    const Json blender = load_json_file((dir / "blender.json").string());
    const MeshAnimation anim(file);
    std::vector<BlenderDifference> out;
    for (std::size_t k = 0; k < times.size(); ++k) {
        const std::vector<V3> ours = sampled(anim, times[k]);
        const Json& theirs = blender["positions"][k];
        EXPECT_EQ(theirs.size(), ours.size()) << "t = " << times[k];
        BlenderDifference d;
        V3 lo = V3::Constant(1e9), hi = -lo;
        for (const V3& p : ours) lo = lo.cwiseMin(p), hi = hi.cwiseMax(p);
        d.size = (hi - lo).norm();
        for (const Json& q : theirs) {
            const V3 p(q[0].get<double>(), q[1].get<double>(), q[2].get<double>());
            double best = std::numeric_limits<double>::infinity();
            for (const V3& o : ours) best = std::min(best, (o - p).norm());
            d.farthest = std::max(d.farthest, best);
        }
        out.push_back(d);
    }
    return out;
}

TEST(MeshAnimation, TheLegAsSampledEqualsBlendersEvaluationOfTheSameFile) {
    if (!have_blender()) GTEST_SKIP() << "blender is not installed (apt-get install blender)";
    const fs::path dir = fs::temp_directory_path() / ("tide_anim_" + std::to_string(getpid()));
    fs::create_directories(dir);
    const std::vector<double> times = {0.25, 1.0, 1.75, 2.5};  // on the file's 24 fps keys
    const auto differences = blender_differences(kLeg, times, dir);
    for (std::size_t k = 0; k < differences.size(); ++k)
        EXPECT_LT(differences[k].farthest, 1e-5 * differences[k].size) << "t = " << times[k];
    fs::remove_all(dir);
}

TEST(MeshAnimation, AMorphedTurningBoxAsSampledEqualsBlendersEvaluation) {
    // A cube whose top face rises 0.5 and widens 1.5 times (a shape key keyed 0 to 1 over a
    // second) while it moves 1 along x and turns 90 degrees about the vertical, all in one
    // clip (tests/data/make_morph_box.py).
    if (!have_blender()) GTEST_SKIP() << "blender is not installed (apt-get install blender)";
    const fs::path dir = fs::temp_directory_path() / ("tide_morph_" + std::to_string(getpid()));
    fs::create_directories(dir);
    const fs::path box = dir / "box.glb";
    const std::string make = "blender -b --factory-startup -P " + std::string(TIDE_TEST_DATA) +
                             "/make_morph_box.py -- " + box.string() + " >" +
                             (dir / "make.txt").string() + " 2>&1";
    ASSERT_EQ(std::system(make.c_str()), 0) << read_text_file(dir / "make.txt");
    const MeshAnimation anim(box);
    ASSERT_EQ(anim.clips().size(), 1u);
    const std::vector<double> times = {0.25, 0.5, 1.0};
    const auto differences = blender_differences(box, times, dir);
    for (std::size_t k = 0; k < differences.size(); ++k)
        EXPECT_LT(differences[k].farthest, 1e-5) << "t = " << times[k];
    // At the end the top face (glTF's y up) is at 0.5 + 0.5 and 1.5 times as wide, its
    // centre moved to x = 1.
    std::vector<V3> end;
    anim.sample(0, 1.0, end);
    double top = -1e9;
    V3 centre = V3::Zero();
    for (const V3& p : end) top = std::max(top, p.y());
    int on_top = 0;
    for (const V3& p : end)
        if (std::abs(p.y() - top) < 1e-9) {
            EXPECT_NEAR(std::abs(p.z()), 0.75, 1e-6);
            centre += p, ++on_top;
        }
    EXPECT_EQ(on_top, 4);
    EXPECT_NEAR(top, 1.0, 1e-6);
    EXPECT_NEAR(centre.x() / on_top, 1.0, 1e-6);
    fs::remove_all(dir);
}

AnimatedMeshObstacle walking_leg(Real time_offset = 0, Real time_scale = 1) {
    AnimatedMeshObstacle::Placement place;
    place.time_offset = time_offset;
    place.time_scale = time_scale;
    return AnimatedMeshObstacle("leg", std::make_shared<const MeshAnimation>(kLeg), place,
                                kLeg.string());
}

TEST(AnimatedMesh, ARefittedLegMeasuresDistancesAsALegBuiltInThatPose) {
    AnimatedMeshObstacle leg = walking_leg();
    leg.set_time(Real(1.1));
    const MeshAnimation anim(kLeg);
    const MeshObstacle built("built", sampled(anim, 1.1), anim.triangles(), "built");
    const Aabb b = built.bounds().padded(Real(0.05));
    EXPECT_LT((leg.bounds().min - built.bounds().min).norm(), Real(1e-6));
    EXPECT_LT((leg.bounds().max - built.bounds().max).norm(), Real(1e-6));
    for (int i = 0; i < 2000; ++i) {
        const Vec3 f = Vec3::Random().cwiseAbs();
        const Vec3 p = b.min + f.cwiseProduct(b.size());
        EXPECT_NEAR(leg.distance(p), built.distance(p), 1e-5) << p.transpose();
        EXPECT_LT((leg.normal(p) - built.normal(p)).norm(), 1e-4) << p.transpose();
    }
}

TEST(AnimatedMesh, TheSurfaceVelocityCarriesTheSurfaceToItsNextPose) {
    // Points on the surface at t, moved on at the obstacle's velocity for a short dt, lie on
    // the surface at t + dt (to second order in dt), wherever the leg swings or bends.
    AnimatedMeshObstacle leg = walking_leg();
    const MeshAnimation anim(kLeg);
    const double t = 0.61, dt = 1e-3;  // within one key interval (frames 14 and 15)
    leg.set_time(Real(t));
    const std::vector<V3> x0 = sampled(anim, t), x1 = sampled(anim, t + dt);
    double worst = 0, fastest = 0;
    for (std::size_t i = 0; i < x0.size(); i += 7) {
        const Vec3 v = leg.velocity(x0[i].cast<Real>());
        worst = std::max(worst, (x0[i] + dt * v.cast<double>() - x1[i]).norm());
        fastest = std::max(fastest, double(v.norm()));
    }
    // Moves of up to a millimetre, off by the curvature term a dt^2 / 2 only (a = omega^2 r,
    // about 2 m/s^2 where the thigh swings fastest: 1e-6 m).
    EXPECT_LT(worst, 3e-6);
    EXPECT_GT(fastest, 0.3);  // at least the hip's pace
    EXPECT_NEAR(leg.max_surface_speed(), fastest, 0.05 * fastest);
    // Twice as fast through the clip: twice the speed at the same pose.
    AnimatedMeshObstacle fast = walking_leg(0, 2);
    fast.set_time(Real(t / 2));
    EXPECT_NEAR(fast.max_surface_speed(), 2 * leg.max_surface_speed(), 1e-6);
    // After the clip the leg stands still.
    leg.set_time(4);
    EXPECT_EQ(leg.max_surface_speed(), 0);
    EXPECT_EQ(leg.velocity(x1[0].cast<Real>()), Vec3::Zero());
}

std::unique_ptr<Obstacle> read(const std::string& animation, const std::string& extra = "") {
    const Json j = Json::parse(R"({"obstacles": [{"type": "mesh", "file": ")" + kLeg.string() +
                               R"(", "animation": )" + animation + extra + "}]}");
    JsonReader root(j, "scene.json");
    auto obstacles = root.objects("obstacles", "");
    return read_obstacle(obstacles[0], ".");
}

TEST(AnimatedMesh, TheAnimationBlockIsReadStrictly) {
    const auto leg = read(R"({"clip": "walk", "time_offset": 0.5, "time_scale": 2})");
    EXPECT_TRUE(leg->moves());
    EXPECT_NE(dynamic_cast<const AnimatedMeshObstacle*>(leg.get()), nullptr);
    auto message = [](const std::string& animation, const std::string& extra = "") {
        try {
            read(animation, extra);
        } catch (const ConfigError& e) {
            return std::string(e.what());
        }
        return std::string("no error");
    };
    EXPECT_EQ(message(R"({"clip": "run"})"),
              "scene.json: /obstacles/0/animation/clip: no clip \"run\" in 'leg.glb'; its "
              "clips: walk");
    EXPECT_NE(message(R"({"time_scale": 0})").find("/obstacles/0/animation/time_scale"),
              std::string::npos);
    EXPECT_NE(message(R"({"speed": 2})").find("/obstacles/0/animation/speed"), std::string::npos);
    EXPECT_NE(message("{}", R"(, "motion": {"keyframes": [{"time": 0}]})")
                  .find("/obstacles/0/animation: a mesh plays its file's animation or a "
                        "keyframed motion, not both"),
              std::string::npos);
}

TEST(AnimatedMesh, AFileWithoutAnimationIsOneLineNamingIt) {
    const fs::path spoon = fs::path(TIDE_SOURCE_DIR) / "scenes/assets/spoon.obj";
    try {
        MeshAnimation a(spoon);
        FAIL() << "no error";
    } catch (const IoError& e) {
        EXPECT_EQ(std::string(e.what()), "'" + spoon.string() + "' has no animation clip");
    }
}

}  // namespace
}  // namespace tide
