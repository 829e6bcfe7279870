// Contact between spring-mass solids: two balls meeting head-on in air (momentum, depth,
// rebound at the restitution), a ball resting on another, and a folded strip's self contact.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <sstream>

#include "solvers/spring_mass/spring_mass.h"

namespace tide::solvers {
namespace {

constexpr double kEps = std::numeric_limits<Real>::epsilon();

SolidSpec ball(const std::string& name, const Vec3& centre, const Vec3& velocity) {
    SolidSpec s;
    s.name = name;
    s.shape = "ball";
    s.center = centre;
    s.radius = 0.1;
    s.spacing = 0.02;
    s.density = 500;
    s.youngs_modulus = 1e6;
    s.velocity = velocity;
    s.contact.restitution = 0.5;
    s.contact.friction = 0.2;
    return s;
}

SceneContext air(const Vec3& gravity) {
    SceneContext c;
    c.domain = {Vec3::Constant(-2), Vec3::Constant(2)};
    c.gravity = gravity;
    return c;
}

struct Body {
    Vec3 centroid = Vec3::Zero(), velocity = Vec3::Zero();
};

Body body(const SpringMass& solid, const SpringMass::State& s, std::uint32_t b) {
    Body out;
    Real mass = 0;
    for (std::size_t n = 0; n < s.x.size(); ++n)
        if (solid.solid_of()[n] == b) {
            const Real m = solid.masses()[n];
            out.centroid += m * s.x[n], out.velocity += m * s.v[n], mass += m;
        }
    out.centroid /= mass, out.velocity /= mass;
    return out;
}

/// The deepest any node of solid a lies inside solid b's surface as the nodes pose it [m]
/// (negative when none is inside).
Real deepest(const SpringMass& solid, const SpringMass::State& s, std::uint32_t a,
             std::uint32_t b) {
    const MeshObstacle surface("b", solid.solid_meshes(s)[b], "b");
    Real depth = -std::numeric_limits<Real>::infinity();
    for (std::size_t n = 0; n < s.x.size(); ++n)
        if (solid.solid_of()[n] == a) depth = std::max(depth, -surface.distance(s.x[n]));
    return depth;
}

struct HeadOn {
    double momentum_error = 0, deepest = 0, rebound = 0;
};

HeadOn head_on(Real restitution) {
    SolidSpec left = ball("left", Vec3(-0.11, 0, 0), Vec3(1, 0, 0));
    SolidSpec right = ball("right", Vec3(0.11, 0, 0), Vec3(-1, 0, 0));
    left.contact.restitution = right.contact.restitution = restitution;
    SpringMass solid({{left, right}}, air(Vec3::Zero()));
    SpringMass::State s;
    solid.init(s);
    auto momentum = [&] {
        Vec3 p = Vec3::Zero();
        for (std::size_t n = 0; n < s.x.size(); ++n) p += solid.masses()[n] * s.v[n];
        return p;
    };
    double scale = 0;
    for (std::size_t n = 0; n < s.x.size(); ++n) scale += double(solid.masses()[n] * s.v[n].norm());
    HeadOn out;
    out.deepest = -1;
    const Real dt = Real(1e-3);
    while (s.time < Real(0.25)) {
        solid.step(s, dt);
        out.momentum_error = std::max(out.momentum_error, double(momentum().norm()) / scale);
        out.deepest = std::max(out.deepest, double(deepest(solid, s, 0, 1)));
    }
    out.rebound = -double(body(solid, s, 0).velocity.x());
    return out;
}

TEST(SolidContact, TwoBallsMeetingHeadOnConserveMomentumStayOutsideEachOtherAndRebound) {
    // Two 2.1 kg rubber balls (E = 1 MPa) closing at 2 m/s. The nodes are balls of half a
    // spacing, so none may come within s/4 of the inside of the other's surface.
    const Real s = ball("", Vec3::Zero(), Vec3::Zero()).spacing;
    std::vector<double> rebound;
    for (Real e : {Real(0.2), Real(0.5), Real(0.8)}) {
        const HeadOn r = head_on(e);
        std::printf("restitution %.1f: momentum error %.2g, deepest node %.2g m, rebound %.3f\n",
                    double(e), r.momentum_error, r.deepest, r.rebound);
        EXPECT_LT(r.momentum_error, std::max(1e-9, 1e4 * kEps));
        EXPECT_LT(r.deepest, -double(s) / 4);
        // The pair's dashpot takes the share the restitution asks of the centres' approach;
        // the balls' own springs (damping ratio 0.1) give back part of what they stored, so
        // the rebound lies between e and 1 and follows e.
        EXPECT_GT(r.rebound, double(e) - 0.05);
        EXPECT_LT(r.rebound, 1.0);
        if (!rebound.empty()) EXPECT_GT(r.rebound, rebound.back() + 0.03);
        rebound.push_back(r.rebound);
    }
}

TEST(SolidContact, ABallRestingOnAnotherForTwoSecondsHardlySinksIntoIt) {
    SceneContext c = air(Vec3(0, -9.81, 0));
    c.domain = {Vec3(-0.5, 0, -0.5), Vec3(0.5, 1, 0.5)};
    SolidSpec lower = ball("lower", Vec3(0, 0.1, 0), Vec3::Zero());
    SolidSpec upper = ball("upper", Vec3(0, 0.305, 0), Vec3::Zero());
    lower.density = upper.density = 1000;
    SpringMass solid({{lower, upper}}, c);
    SpringMass::State s;
    solid.init(s);
    const Real spacing = lower.spacing;
    double deepest_node = -1, start = 0;
    int steps = 0;
    while (s.time < Real(2)) {
        solid.step(s, Real(2e-3));
        if (s.time > Real(0.5))
            deepest_node = std::max(deepest_node, double(deepest(solid, s, 1, 0)));
        if (s.time < Real(1)) start = double(body(solid, s, 1).centroid.y());
    }
    const Body up = body(solid, s, 1), low = body(solid, s, 0);
    std::printf("deepest node %.3g m; upper ball from %.4f m at 1 s to %.4f m; lower %.4f m\n",
                deepest_node, start, double(up.centroid.y()), double(low.centroid.y()));
    // The surfaces lie half a spacing beyond the nodes: a node a quarter spacing outside
    // the other ball means the surfaces overlap by less than a quarter spacing.
    EXPECT_LT(deepest_node, -double(spacing) / 4);
    // At rest over the second second: no creep into the lower ball.
    EXPECT_LT(std::abs(up.centroid.y() - Real(start)), spacing / 10);
    EXPECT_LT(up.velocity.norm(), Real(0.01));
    EXPECT_GT(up.centroid.y(), low.centroid.y() + Real(0.17));  // on top, not beside
}

TEST(SolidContact, AFoldedStripMeetsItselfOnlyWithSelfContact) {
    // A 20 x 2 x 2 node strip folded in half about z, the upper half thrown down onto the
    // lower at 1 m/s: the halves' nodes come no closer than half a spacing with
    // self_contact, and go through each other without it.
    auto closest = [](bool self_contact) {
        SolidSpec strip;
        strip.name = "strip";
        strip.shape = "box";
        strip.min = Vec3::Zero();
        strip.max = Vec3(0.4, 0.04, 0.04);
        strip.spacing = 0.02;
        strip.density = 1000;
        strip.youngs_modulus = 1e5;
        strip.self_contact = self_contact;
        SpringMass solid({{strip}}, air(Vec3::Zero()));
        SpringMass::State s;
        solid.init(s);
        std::vector<bool> upper(s.x.size());
        for (std::size_t n = 0; n < s.x.size(); ++n) {
            upper[n] = s.x[n].x() > Real(0.2);
            if (!upper[n]) continue;
            s.x[n].x() = Real(0.4) - s.x[n].x();
            s.x[n].y() = Real(0.1) - s.x[n].y();
            s.v[n] = Vec3(0, -1, 0);
        }
        Real nearest = std::numeric_limits<Real>::infinity();
        while (s.time < Real(0.06)) {
            solid.step(s, Real(1e-3));
            for (std::size_t i = 0; i < s.x.size(); ++i)
                for (std::size_t j = 0; j < s.x.size(); ++j)
                    if (upper[i] && !upper[j] && std::abs(s.x[i].x() - Real(0.2)) > Real(0.05))
                        nearest = std::min(nearest, (s.x[i] - s.x[j]).norm());
        }
        return nearest / strip.spacing;
    };
    const Real with = closest(true), without = closest(false);
    std::printf("closest approach of the halves: %.2f spacings with self contact, %.2f without\n",
                double(with), double(without));
    EXPECT_GT(with, Real(0.5));
    EXPECT_LT(without, Real(0.3));
}

TEST(SolidContact, EveryBoxSolidHasAClosedSurfaceToTouch) {
    // Its surface's faces must share their edges' vertices bit for bit: at some sizes and
    // spacings lo + (hi - lo) * 1 did not round to hi, the mesh was open, and a scene of two
    // boxes (the U-tube at preview quality) could not start.
    for (Real spacing : {Real(0.02), Real(0.0267), Real(0.02 / 0.75), Real(0.013)})
        for (Real size : {Real(0.1), Real(0.17), Real(0.23)}) {
            SolidSpec a, b;
            a.name = "a", b.name = "b";
            a.shape = b.shape = "box";
            a.min = Vec3(0.21, 0.75, 0.21), a.max = a.min + Vec3(size, size * 0.9, size * 1.1);
            b.min = Vec3(0.61, 0.33, 0.17), b.max = b.min + Vec3::Constant(size);
            a.spacing = b.spacing = spacing;
            EXPECT_NO_THROW(SpringMass({{a, b}}, air(Vec3::Zero())))
                << "spacing " << spacing << ", size " << size;
        }
}

TEST(SolidContact, AResumedCollisionIsBitIdentical) {
    // Saved mid-contact: the surfaces' last fit is part of the state, so the queries after
    // the resume are the same.
    const std::vector<SolidSpec> balls = {ball("left", Vec3(-0.11, 0, 0), Vec3(1, 0, 0)),
                                          ball("right", Vec3(0.11, 0, 0), Vec3(-1, 0, 0))};
    SpringMass solid({balls}, air(Vec3::Zero()));
    SpringMass::State a;
    solid.init(a);
    for (int n = 0; n < 14; ++n) solid.step(a, Real(1e-3));
    std::stringstream buffer;
    solid.save(a, buffer);
    SpringMass resumed({balls}, air(Vec3::Zero()));
    SpringMass::State b = resumed.load(buffer);
    for (int n = 0; n < 10; ++n) {
        solid.step(a, Real(1e-3));
        resumed.step(b, Real(1e-3));
    }
    EXPECT_GT(std::abs(a.v[0].x() - Real(1)), Real(0.01));  // they did touch
    EXPECT_EQ(a.x, b.x);
    EXPECT_EQ(a.v, b.v);
    EXPECT_EQ(a.fitted, b.fitted);
}

}  // namespace
}  // namespace tide::solvers
