// DEM validation against analytic answers: free fall, restitution of a bounce and of a pair
// collision, momentum conservation, exact resume from a checkpoint.
#include <gtest/gtest.h>

#include <sstream>

#include "solvers/dem/dem_spheres.h"

namespace tide::solvers {
namespace {

/// Round-off of the build's Real: exact-arithmetic checks allow a few ulps per step.
constexpr double kEps = std::numeric_limits<Real>::epsilon();

struct World {
    ObstacleSet obstacles;
    SceneContext context;
    World(bool floor, Vec3 gravity) {
        if (floor)
            obstacles.add(std::make_unique<PlaneObstacle>("floor", Vec3::Zero(), Vec3::UnitY()));
        context.domain = {Vec3::Constant(-10), Vec3::Constant(10)};
        context.gravity = gravity;
        context.obstacles = &obstacles;
    }
};

DemParams params_with(std::vector<DemSource> sources, Real restitution = 0.5) {
    DemParams p;
    p.particle_radius = 0.01;
    p.jitter = 0;
    p.restitution = restitution;
    p.friction = 0;
    p.sources = std::move(sources);
    return p;
}

DemSource single(Vec3 at, Vec3 v) {
    DemSource s;
    s.region.shape = "box";
    s.region.min = at.array() - 0.01;
    s.region.max = at.array() + 0.01;
    s.region.velocity = v;
    return s;
}

TEST(DemSpheres, FreeFallMatchesTheAnalyticParabola) {
    World w(false, Vec3(0, -9.81, 0));
    DemSpheres solver(params_with({single(Vec3(0, 5, 0), Vec3(1, 0, 0))}), w.context);
    DemSpheres::State s;
    solver.init(s);
    ASSERT_EQ(s.particles.size(), 1u);
    const Real dt = 1e-3;
    for (int i = 0; i < 500; ++i) solver.step(s, dt);
    const Real t = s.time;
    EXPECT_NEAR(t, 0.5, 500 * kEps);
    Vec3 x = s.particles.position[0];
    // Symplectic Euler is first order: the error is bounded by g t dt.
    EXPECT_NEAR(x.y(), 5 - 0.5 * 9.81 * t * t, 9.81 * t * dt);
    EXPECT_NEAR(x.x(), t, 1000 * kEps);
    EXPECT_NEAR(s.particles.vector("v")[0].y(), -9.81 * t, 500 * 10 * kEps);
}

TEST(DemSpheres, BounceOnTheFloorHasTheWallRestitution) {
    for (Real e : {0.3, 0.8}) {
        World w(false, Vec3::Zero());  // no gravity: the rebound speed is e times the impact
        auto floor = std::make_unique<PlaneObstacle>("floor", Vec3::Zero(), Vec3::UnitY());
        floor->contact.restitution = e;
        w.obstacles.add(std::move(floor));
        DemSpheres solver(params_with({single(Vec3(0, 0.05, 0), Vec3(0, -1, 0))}), w.context);
        DemSpheres::State s;
        solver.init(s);
        // The step's first-order error shows in e (about 5 % at the default step for
        // e = 0.3); at an eighth of it the rebound must be within 1.5 % of the analytic e.
        for (int i = 0; i < 400000 && s.time < 0.2; ++i)
            solver.step(s, solver.max_stable_dt(s) / 8);
        EXPECT_NEAR(s.particles.vector("v")[0].y(), e, 0.015 * e) << "e = " << e;
    }
}

TEST(DemSpheres, AFloorMovingUpThrowsASphereAtOnePlusETimesItsSpeed) {
    // A moving obstacle: the contact sees the velocity relative to the surface. In the
    // floor's frame the sphere arrives at V and leaves at e V, so it flies off at (1 + e) V.
    const Real e = 0.5, V = 1;
    World w(false, Vec3::Zero());
    auto floor = std::make_unique<PlaneObstacle>("floor", Vec3::Zero(), Vec3::UnitY());
    floor->contact.restitution = e;
    w.obstacles.add(std::make_unique<MovingObstacle>(
        std::move(floor),
        Motion({{0, Vec3::Zero(), Vec3::Zero(), 1}, {1, Vec3(0, V, 0), Vec3::Zero(), 1}},
               Motion::Interpolation::linear, Motion::Extrapolation::hold, Vec3::Zero())));
    DemSpheres solver(params_with({single(Vec3(0, 0.05, 0), Vec3::Zero())}), w.context);
    DemSpheres::State s;
    solver.init(s);
    for (int i = 0; i < 400000 && s.time < 0.2; ++i) {
        w.obstacles.set_time(s.time);
        solver.step(s, solver.max_stable_dt(s) / 8);
    }
    EXPECT_NEAR(s.particles.vector("v")[0].y(), (1 + e) * V, 0.015 * (1 + e) * V);
}

TEST(DemSpheres, PairCollisionConservesMomentumAndHasThePairRestitution) {
    World w(false, Vec3::Zero());
    const Real e = 0.6;
    DemSpheres solver(params_with({single(Vec3(-0.03, 0, 0), Vec3(1, 0, 0)),
                                   single(Vec3(0.03, 0, 0), Vec3(-0.5, 0, 0))},
                                  e),
                      w.context);
    DemSpheres::State s;
    solver.init(s);
    ASSERT_EQ(s.particles.size(), 2u);
    auto momentum = [&] {
        const auto& v = s.particles.vector("v");
        return Vec3(v[0] + v[1]);
    };
    const Vec3 p0 = momentum();
    int steps = 0;
    for (; steps < 200000 && s.time < 0.1; ++steps) solver.step(s, solver.max_stable_dt(s));
    // Pair forces are exact negatives; only the velocity updates round (a few ulps a step).
    EXPECT_NEAR((momentum() - p0).norm(), 0, steps * 4 * kEps * 1.5);
    const auto& v = s.particles.vector("v");
    EXPECT_NEAR(v[1].x() - v[0].x(), e * 1.5, 0.03 * e * 1.5);
}

TEST(DemSpheres, ResumeFromACheckpointIsBitIdentical) {
    World w(true, Vec3(0, -9.81, 0));
    DemSource ball;
    ball.region.shape = "sphere";
    ball.region.center = Vec3(0, 0.2, 0);
    ball.region.radius = 0.06;
    DemParams p = params_with({ball});
    p.jitter = 0.1;
    DemSpheres a(p, w.context), b(p, w.context);
    DemSpheres::State sa, sb;
    a.init(sa);
    const Real dt = 2e-4;
    for (int i = 0; i < 400; ++i) a.step(sa, dt);
    std::stringstream checkpoint;
    a.save(sa, checkpoint);
    for (int i = 0; i < 400; ++i) a.step(sa, dt);
    sb = b.load(checkpoint);
    for (int i = 0; i < 400; ++i) b.step(sb, dt);
    EXPECT_EQ(sa.time, sb.time);
    EXPECT_EQ(sa.particles.position, sb.particles.position);
    EXPECT_EQ(sa.particles.vector("v"), sb.particles.vector("v"));
}

TEST(DemSpheres, LeavingTheDomainIsANumericalErrorNamingTheParticle) {
    World w(false, Vec3::Zero());
    w.context.domain = {Vec3::Constant(-0.1), Vec3::Constant(0.1)};
    DemSpheres solver(params_with({single(Vec3(0, 0, 0), Vec3(100, 0, 0))}), w.context);
    DemSpheres::State s;
    solver.init(s);
    try {
        for (int i = 0; i < 100; ++i) solver.step(s, 1e-3);
        FAIL() << "no error";
    } catch (const NumericalError& e) {
        EXPECT_NE(std::string(e.what()).find("particle 0"), std::string::npos) << e.what();
    }
}

TEST(DemSpheres, ReadParamsIsStrict) {
    Json doc =
        Json::parse(R"({"particle_radius": 0.01, "sources": [{"shape": "sphere", "radus": 1}]})");
    JsonReader r(doc, "s.json", "/simulate");
    try {
        DemSpheres::read_params(r);
        FAIL() << "no error";
    } catch (const ConfigError& e) {
        EXPECT_NE(std::string(e.what()).find("/simulate/sources/0/radus"), std::string::npos)
            << e.what();
    }
    Json empty = Json::object();
    JsonReader r2(empty, "s.json", "/simulate");
    EXPECT_THROW(DemSpheres::read_params(r2), ConfigError);
}

}  // namespace
}  // namespace tide::solvers
