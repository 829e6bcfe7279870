// The implicit layer of Kim 2000 (PHYSICS.md T18): the field profile's conditions, the
// attenuation function, a single particle's surface at its thickness, stepping plus
// bisection against dense sampling, and no liquid inside a rigid obstacle.
#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include "core/implicit_field.h"

namespace tide {
namespace {

constexpr double kEps = std::numeric_limits<Real>::epsilon();

FieldProfile profile(Real nonlinear = 0) {
    FieldProfile f;
    f.thickness = 0.6;
    f.scope = 2.0;
    f.nonlinear = nonlinear;
    return f;
}

TEST(FieldProfile, MeetsItsConditionsAtTheThicknessAndTheScope) {
    for (Real a : {0.0, 0.3}) {
        const FieldProfile f = profile(a);
        EXPECT_NEAR(f.value(f.thickness), f.iso, 100 * kEps);
        EXPECT_NEAR(f.derivative(f.thickness), -f.k(), 100 * kEps);
        EXPECT_NEAR(f.value(f.scope), 0, 100 * kEps);
        EXPECT_NEAR(f.derivative(f.scope), 0, 100 * kEps);
        // C1 at e: the two pieces' one-sided finite differences agree.
        const Real h = std::sqrt(kEps);
        const Real left = (f.value(f.thickness) - f.value(f.thickness - h)) / h;
        const Real right = (f.value(f.thickness + h) - f.value(f.thickness)) / h;
        EXPECT_NEAR(left, right, 1e3 * h);
        // The analytic derivative matches the field's slope everywhere.
        for (Real r = 0.05; r < 2.2; r += 0.05)
            EXPECT_NEAR(f.derivative(r), (f.value(r + h) - f.value(r - h)) / (2 * h), 1e3 * h) << r;
    }
}

TEST(FieldProfile, IsMonotoneAndNonNegativeWhenAdmissible) {
    for (Real k : {0.5, 1.0, 2.0, 3.0 / 1.4}) {
        FieldProfile f = profile();
        f.stiffness = k;
        ASSERT_TRUE(f.admissible()) << k;
        Real last = f.value(0);
        for (Real r = 0.01; r <= 2.1; r += 0.01) {
            EXPECT_LE(f.value(r), last + 100 * kEps) << r;
            EXPECT_GE(f.value(r), -100 * kEps) << r;
            last = f.value(r);
        }
    }
    FieldProfile steep = profile();
    steep.stiffness = 3.0;  // k L = 4.2 > 3 c
    EXPECT_FALSE(steep.admissible());
}

TEST(Attenuation, RisesWithSlopeKToItsPeakAndVanishesSmoothlyAtW) {
    for (Real peak : {0.05, 0.2, 5.0}) {  // the last is capped at k w / 4
        const Attenuation h{2.0, 0.5, peak};
        const Real a0 = std::min(peak, h.k * h.width / 4);
        EXPECT_NEAR(h.value(0), 0, 100 * kEps);
        EXPECT_NEAR(h.derivative(0), h.k, 100 * kEps);
        EXPECT_NEAR(h.value(h.width), 0, 100 * kEps);
        EXPECT_NEAR(h.derivative(h.width - 100 * kEps), 0, 1e4 * kEps);
        Real top = 0;
        for (Real x = 0; x <= h.width; x += 1e-4) {
            EXPECT_GE(h.value(x), -100 * kEps);
            top = std::max(top, h.value(x));
        }
        EXPECT_NEAR(top, a0, 1e-6 + 1e3 * kEps) << peak;
        EXPECT_NEAR(h.value(h.rise_end()), a0, 100 * kEps);
    }
}

TEST(ImplicitLiquid, SingleParticleIsHitAtDistanceMinusThickness) {
    const Real r = 0.005;
    const ImplicitLiquid liquid({Vec3(0.1, 0.2, 0.3)}, r, ImplicitParams{}, nullptr);
    const Real e = liquid.profile().thickness;
    for (Real D : {0.05, 0.2}) {
        const Vec3 o = Vec3(0.1, 0.2, 0.3) + Vec3(D, 0, 0);
        Real t;
        ASSERT_TRUE(liquid.first_crossing(o, Vec3(-1, 0, 0), 0, 2 * D, t));
        EXPECT_NEAR(t, D - e, liquid.tolerance() + 1e-9) << D;
    }
}

TEST(ImplicitLiquid, SteppingAndBisectionFindTheFirstHitOfDenseSampling) {
    std::mt19937 rng(7);
    std::uniform_real_distribution<Real> u(-1, 1);
    std::vector<Vec3> particles;
    const Real d0 = 0.01;
    for (int i = 0; i < 60; ++i) particles.push_back(Vec3(u(rng), u(rng), u(rng)) * 0.03);
    const ImplicitLiquid liquid(particles, d0 / 2, ImplicitParams{}, nullptr);
    int hits = 0;
    for (int ray = 0; ray < 40; ++ray) {
        const Vec3 o = Vec3(u(rng), u(rng), u(rng)).normalized() * 0.1;
        const Vec3 d = (Vec3(u(rng), u(rng), u(rng)) * 0.02 - o).normalized();
        // Brute force: samples 100x denser than the march.
        Real dense = -1;
        const Real h = liquid.step() / 100;
        for (Real t = 0; t < 0.2; t += h)
            if (liquid.field(o + d * t) > 0) {
                dense = t;
                break;
            }
        Real t;
        const bool found = liquid.first_crossing(o, d, 0, 0.2, t);
        EXPECT_EQ(found, dense >= 0) << ray;
        if (found && dense >= 0) {
            EXPECT_NEAR(t, dense, h + liquid.tolerance()) << ray;
            ++hits;
        }
    }
    EXPECT_GT(hits, 10);
}

TEST(ImplicitLiquid, NoLiquidInsideARigidObstacleAndTheContactLiesInItsSurface) {
    ObstacleSet floor;
    floor.add(std::make_unique<PlaneObstacle>("floor", Vec3::Zero(), Vec3::UnitY()));
    std::vector<Vec3> blob;
    const Real d0 = 0.01;
    for (int i = -2; i <= 2; ++i)
        for (int j = 0; j < 3; ++j)
            for (int k = -2; k <= 2; ++k) blob.push_back(d0 * Vec3(i, j + 0.3, k));
    const ImplicitLiquid liquid(blob, d0 / 2, ImplicitParams{}, &floor);
    for (Real x = -0.03; x <= 0.03; x += 0.005) {
        EXPECT_TRUE(std::isinf(liquid.field(Vec3(x, -1e-4, 0))));  // below the plane
        EXPECT_GT(liquid.field(Vec3(x * 0.5, 1e-4, 0)), 0);        // liquid right above it
        // A ray straight down meets the top surface, and no liquid surface at the floor: the
        // boundary there is the floor's own.
        Real t;
        const Vec3 o(x * 0.5, 0.1, 0);
        ASSERT_TRUE(liquid.first_crossing(o, Vec3(0, -1, 0), 0, 0.2, t));
        Real t2;
        EXPECT_FALSE(liquid.first_crossing(o, Vec3(0, -1, 0), t + 2 * liquid.tolerance(), 0.2, t2));
    }
}

TEST(ImplicitLiquid, BulgesBesideTheObstacleItPressesInto) {
    ObstacleSet floor;
    floor.add(std::make_unique<PlaneObstacle>("floor", Vec3::Zero(), Vec3::UnitY()));
    const Real d0 = 0.01;
    const std::vector<Vec3> one{Vec3(0, 0.3 * d0, 0)};  // closer than e = 0.6 d0: pressed in
    ImplicitParams flat;
    flat.bulge_width_scale = 0;
    const ImplicitLiquid bulged(one, d0 / 2, ImplicitParams{}, &floor);
    const ImplicitLiquid plain(one, d0 / 2, flat, &floor);
    // Beside the contact, the bulged field is larger (the liquid widens there) and equal far up.
    EXPECT_GT(bulged.field(Vec3(0.006, 0.001, 0)), plain.field(Vec3(0.006, 0.001, 0)));
    EXPECT_NEAR(bulged.field(Vec3(0, 0.02, 0)), plain.field(Vec3(0, 0.02, 0)), 100 * kEps);
}

}  // namespace
}  // namespace tide
