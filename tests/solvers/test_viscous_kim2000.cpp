// The viscous particle system of Kim 2000: the pair force's shape, momentum conservation of
// the free system, stickiness that holds exactly until the pull exceeds it, the collision
// history, stability at the advertised step, and exact resume from a checkpoint.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <random>
#include <sstream>

#include "solvers/viscous/viscous_kim2000.h"

namespace tide::solvers {
namespace {

constexpr double kEps = std::numeric_limits<Real>::epsilon();

struct World {
    ObstacleSet obstacles;
    SceneContext context;
    explicit World(Vec3 gravity) {
        context.domain = {Vec3::Constant(-10), Vec3::Constant(10)};
        context.gravity = gravity;
        context.obstacles = &obstacles;
    }
};

ViscousSource blob(Vec3 center, Real radius, Vec3 v = Vec3::Zero()) {
    ViscousSource s;
    s.region.shape = "sphere";
    s.region.center = center;
    s.region.radius = radius;
    s.region.velocity = v;
    return s;
}

ViscousSource single(Vec3 at) {
    ViscousSource s;
    s.region.shape = "box";
    s.region.min = at.array() - 0.005;
    s.region.max = at.array() + 0.005;
    return s;
}

TEST(ViscousKim2000, PairForceRestsAtTheSpacingHasSlopeKappaAtD0AndVanishesAtTheCutoff) {
    World w(Vec3::Zero());
    ViscousParams p;
    p.sources = {single(Vec3::Zero())};
    const ViscousKim2000 solver(p, w.context);
    // Forces here are ~0.05 N: round-off allows a few thousand ulps of that.
    const Real d0 = p.spacing / solver.rest_ratio(), h = d0 * Real(std::cbrt(kEps));
    const double tol = 0.05 * 1e3 * kEps;
    EXPECT_NEAR(solver.rest_ratio(), 2 / std::sqrt(Real(3)), 1e2 * kEps);  // u^2 - u + 3/16 = 0
    EXPECT_NEAR(solver.pair_force(p.spacing), 0, tol);                     // the lattice is at rest
    EXPECT_NEAR(solver.pair_force(p.cutoff * d0), 0, tol);
    EXPECT_EQ(solver.pair_force(1.01 * p.cutoff * d0), 0);
    const Real slope = (solver.pair_force(d0 + h) - solver.pair_force(d0 - h)) / (2 * h);
    EXPECT_NEAR(slope, -p.pair_stiffness, 2e-3 * p.pair_stiffness);
    EXPECT_GT(solver.pair_force(0.9 * p.spacing), 0);  // repulsive inside the rest distance
    EXPECT_LT(solver.pair_force(1.3 * p.spacing), 0);  // attractive outside
    // Clamped below spacing / 2: finite however close two particles come.
    EXPECT_EQ(solver.pair_force(0.1 * p.spacing), solver.pair_force(0.5 * p.spacing));
}

TEST(ViscousKim2000, FreeParticleSystemConservesMomentum) {
    World w(Vec3::Zero());
    ViscousParams p;
    p.sources = {blob(Vec3::Zero(), 0.04, Vec3(0.1, 0, 0)),
                 blob(Vec3(0.07, 0.01, 0), 0.03, Vec3(-0.3, 0, 0.05))};
    ViscousKim2000 solver(p, w.context);
    ViscousKim2000::State s;
    solver.init(s);
    auto momentum = [&] {
        Vec3 m = Vec3::Zero();
        for (const auto& v : s.particles.vector("v")) m += v;
        return Vec3(m * solver.particle_mass());
    };
    const Vec3 before = momentum();
    const Real dt = solver.max_stable_dt(s);
    for (int i = 0; i < 300; ++i) solver.step(s, dt);
    const Real scale = solver.particle_mass() * Real(s.particles.size()) * 0.3;
    EXPECT_LE((momentum() - before).norm(), 1e4 * kEps * scale);
    // The blobs met: pair forces and friction did act.
    Real spread = 0;
    for (const auto& v : s.particles.vector("v"))
        spread = std::max(spread, (v - Vec3(0.1, 0, 0)).norm());
    EXPECT_GT(spread, 0.01);
}

/// One particle under a ceiling with gravity g pulling it off: does it hold after 1 s?
bool holds_to_ceiling(Real stickiness, Real g) {
    World w(Vec3(0, -g, 0));
    w.obstacles.add(std::make_unique<PlaneObstacle>("ceiling", Vec3(0, 0.1, 0), Vec3(0, -1, 0)));
    ViscousParams p;
    p.stickiness = stickiness;
    p.sources = {single(Vec3(0, 0.1 - 0.006, 0))};  // touching: 0.6 d0 below the ceiling
    ViscousKim2000 solver(p, w.context);
    ViscousKim2000::State s;
    solver.init(s);
    const Real dt = solver.max_stable_dt(s);
    for (Real t = 0; t < 1; t += dt) solver.step(s, dt);
    return s.particles.position[0].y() > 0.09;
}

TEST(ViscousKim2000, StuckParticleLetsGoExactlyWhenThePullExceedsTheStickiness) {
    EXPECT_TRUE(holds_to_ceiling(12, 11.8));
    EXPECT_FALSE(holds_to_ceiling(12, 12.2));
    EXPECT_FALSE(holds_to_ceiling(0, 1));  // no glue: it falls at any gravity
}

TEST(ViscousKim2000, HoneyStuckToAMovingCeilingGoesWithIt) {
    // The contact, the friction and the glue act relative to the moving surface: a particle
    // stuck under a ceiling that slides along x at 0.1 m/s while descending at 0.05 m/s keeps
    // its place under it (the friction's spin-up, m / mu_t = 28 ms, lags it 3 mm), and one
    // without glue is left to fall.
    for (Real stickiness : {Real(12), Real(0)}) {
        World w(Vec3(0, -9.81, 0));
        w.obstacles.add(std::make_unique<MovingObstacle>(
            std::make_unique<PlaneObstacle>("ceiling", Vec3(0, 0.1, 0), Vec3(0, -1, 0)),
            Motion({{0, Vec3::Zero(), Vec3::Zero(), 1}, {1, Vec3(0.1, -0.05, 0), Vec3::Zero(), 1}},
                   Motion::Interpolation::linear, Motion::Extrapolation::hold, Vec3::Zero())));
        ViscousParams p;
        p.stickiness = stickiness;
        p.sources = {single(Vec3(0, 0.1 - 0.006, 0))};
        ViscousKim2000 solver(p, w.context);
        ViscousKim2000::State s;
        solver.init(s);
        Real deepest = 0;  // inside the ceiling [m]
        while (s.time < 1) {
            w.obstacles.set_time(s.time);
            const Real dt = std::min(solver.max_stable_dt(s), Real(1) - s.time);
            solver.step(s, dt);
            w.obstacles.set_time(s.time);
            deepest = std::max(deepest, -w.obstacles.distance(s.particles.position[0]));
        }
        const Vec3 x = s.particles.position[0];
        if (stickiness > 0) {
            EXPECT_NEAR(x.x(), 0.1, 0.005);
            EXPECT_NEAR(x.y(), 0.1 - 0.05 - 0.006, 0.002);
            EXPECT_LT(deepest, 0.5 * p.spacing);
        } else {
            EXPECT_LT(x.y(), 0.0);  // fell
        }
    }
}

TEST(ViscousKim2000, FirstContactIsRecordedInTheHistory) {
    World w(Vec3(0, -9.81, 0));
    w.obstacles.add(std::make_unique<PlaneObstacle>("floor", Vec3::Zero(), Vec3::UnitY()));
    ViscousParams p;
    p.sources = {single(Vec3(0.02, 0.1, 0.03))};
    ViscousKim2000 solver(p, w.context);
    ViscousKim2000::State s;
    solver.init(s);
    const Real dt = 1e-4;
    for (int i = 0; i < 3000; ++i) solver.step(s, dt);
    ASSERT_EQ(s.history.size(), 1u);
    const ContactEvent& e = s.history[0];
    // It touches when its centre is 0.6 d0 + 0.1 d0 (the reach) above the floor.
    const Real fall = 0.1 - 0.7 * p.spacing;
    EXPECT_NEAR(e.time, std::sqrt(2 * fall / 9.81), 2 * dt);
    EXPECT_NEAR(e.point.y(), 0, 1e-9);
    EXPECT_NEAR(e.point.x(), 0.02, 1e-6);
    EXPECT_EQ(s.particles.scalar("contacts")[0], 1);
    const ParticleSet frame = solver.frame(s);
    EXPECT_NEAR(frame.scalar("contact_time")[0], e.time, 1e-12);
}

TEST(ViscousKim2000, BlobIsStableAtTheAdvertisedStep) {
    World w(Vec3(0, -9.81, 0));
    w.obstacles.add(std::make_unique<PlaneObstacle>("floor", Vec3::Zero(), Vec3::UnitY()));
    ViscousParams p;
    p.sources = {blob(Vec3(0, 0.08, 0), 0.04)};
    ViscousKim2000 solver(p, w.context);
    ViscousKim2000::State s;
    solver.init(s);
    // Settling on the floor: the rms speed falls from 1.5 s to 2.5 s (a blob that kept
    // ringing or crept apart would not), and at 2.5 s it is slow, above the floor and not
    // spread sideways. (At 1.5 s a particle still creeps at up to 6 cm/s, and how fast the
    // rms falls depends on rounding: it halves in 1 s in double precision, nearly so in
    // float.)
    auto rms_speed = [&] {
        Real squares = 0;
        for (const Vec3& v : s.particles.vector("v")) squares += v.squaredNorm();
        return std::sqrt(squares / Real(s.particles.size()));
    };
    while (s.time < 1.5) solver.step(s, solver.max_stable_dt(s));
    const Real rms_early = rms_speed();
    while (s.time < 2.5) solver.step(s, solver.max_stable_dt(s));
    const Real rms_late = rms_speed();
    Real v_max = 0, y_min = 1, r_max = 0;
    for (std::size_t i = 0; i < s.particles.size(); ++i) {
        v_max = std::max(v_max, s.particles.vector("v")[i].norm());
        y_min = std::min(y_min, s.particles.position[i].y());
        r_max = std::max(r_max,
                         Vec3(s.particles.position[i].x(), 0, s.particles.position[i].z()).norm());
    }
    std::printf(
        "[ info ] settling blob: rms speed %.4f m/s at 1.5 s, %.4f m/s at 2.5 s; largest "
        "%.3f m/s\n",
        double(rms_early), double(rms_late), double(v_max));
    EXPECT_LT(rms_late, rms_early);
    EXPECT_LT(rms_late, 0.005);
    EXPECT_LT(v_max, 0.05);
    EXPECT_GT(y_min, 0);
    EXPECT_LT(r_max, 0.2);
}

TEST(ViscousKim2000, CheckpointResumesBitForBit) {
    World w(Vec3(0, -9.81, 0));
    w.obstacles.add(std::make_unique<PlaneObstacle>("floor", Vec3::Zero(), Vec3::UnitY()));
    ViscousParams p;
    p.sources = {blob(Vec3(0, 0.05, 0), 0.03)};
    ViscousKim2000 solver(p, w.context);
    ViscousKim2000::State a;
    solver.init(a);
    const Real dt = 5e-4;
    for (int i = 0; i < 200; ++i) solver.step(a, dt);
    std::stringstream buf;
    solver.save(a, buf);
    ViscousKim2000::State b = solver.load(buf);
    for (int i = 0; i < 200; ++i) {
        solver.step(a, dt);
        solver.step(b, dt);
    }
    EXPECT_EQ(a.particles.position, b.particles.position);
    EXPECT_EQ(a.particles.vector("v"), b.particles.vector("v"));
    EXPECT_EQ(a.history.size(), b.history.size());
}

}  // namespace
}  // namespace tide::solvers
