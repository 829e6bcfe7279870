// Spring-mass solids and their two-way coupling with the MAC liquid (Genevaux et al. 2003):
// the two-node oscillator (PHYSICS T9), a lattice cube at rest, the embedded surface mesh,
// coupling conservation (T10), floating and sinking balls, exact resume.
#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <cmath>
#include <numbers>
#include <sstream>

#include "solvers/genevaux2003/coupled.h"
#include "solvers/spring_mass/spring_mass.h"

namespace tide::solvers {
namespace {

constexpr double kEps = std::numeric_limits<Real>::epsilon();

// gcc and clang say "built with AddressSanitizer" differently.
#if defined(__SANITIZE_ADDRESS__)
constexpr bool kSanitized = true;
#elif defined(__has_feature)
#if __has_feature(address_sanitizer)
constexpr bool kSanitized = true;
#else
constexpr bool kSanitized = false;
#endif
#else
constexpr bool kSanitized = false;
#endif

SceneContext open_space() {
    SceneContext c;
    c.domain = {Vec3::Constant(-10), Vec3::Constant(10)};
    c.gravity = Vec3::Zero();
    return c;
}

/// Two 1 kg nodes 0.1 m apart joined by one spring of k = 100 N/m: a box of two voxels.
SolidSpec two_nodes(Real damping) {
    SolidSpec s;
    s.name = "pair";
    s.shape = "box";
    s.min = Vec3::Zero();
    s.max = Vec3(0.2, 0.1, 0.1);
    s.spacing = 0.1;
    s.density = 1000;  // 0.002 m^3 over 2 nodes
    s.spring_stiffness = 100;
    s.spring_damping = damping;
    return s;
}

/// Runs the stretched pair with substeps of h; returns the length deviation per substep.
std::vector<double> oscillate(Real damping, Real h, int steps) {
    SpringMass solid({{two_nodes(damping)}}, open_space());
    EXPECT_EQ(solid.node_count(), 2u);
    EXPECT_EQ(solid.springs().size(), 1u);
    SpringMass::State s;
    solid.init(s);
    s.x[1].x() += Real(0.001);
    std::vector<double> stretch;
    for (int n = 0; n < steps; ++n) {
        solid.substep(s, h, nullptr);
        stretch.push_back(double((s.x[1] - s.x[0]).norm()) - 0.1);
    }
    return stretch;
}

/// Times of the upward zero crossings (linear interpolation).
std::vector<double> up_crossings(const std::vector<double>& y, double h) {
    std::vector<double> t;
    for (std::size_t n = 1; n < y.size(); ++n)
        if (y[n - 1] < 0 && y[n] >= 0) t.push_back(h * (double(n) - y[n] / (y[n] - y[n - 1])));
    return t;
}

TEST(SpringMass, TwoNodeOscillatorHasTheAnalyticPeriodAndDamping) {
    // PHYSICS T9: mu = 0.5 kg, omega = sqrt(k / mu) = 14.14 1/s, T = 0.4443 s.
    const double omega = std::sqrt(200.0), h = 0.1 / omega;
    const auto free = oscillate(0, Real(h), int(50 * 0.4443 / h));
    const auto t = up_crossings(free, h);
    ASSERT_GE(t.size(), 40u);
    const double period = (t.back() - t.front()) / double(t.size() - 1);
    EXPECT_NEAR(period, 0.4443, 0.005 * 0.4443);
    // Damped: lambda = 1 N s/m, zeta = 0.0707, amplitude ratio per period 0.6406.
    const auto damped = oscillate(1, Real(h), int(3 * 0.4454 / h));
    const int per = int(std::lround(0.4454 / h));
    double a0 = 0, a1 = 0;
    for (int n = 0; n < per; ++n) a0 = std::max(a0, damped[std::size_t(n)]);
    for (int n = per; n < 2 * per; ++n) a1 = std::max(a1, damped[std::size_t(n)]);
    EXPECT_NEAR(a1 / a0, 0.6406, 0.02 * 0.6406);
    std::printf("[ info ] two-node spring: period %.5f s (0.4443), damped ratio %.4f (0.6406)\n",
                period, a1 / a0);
}

TEST(SpringMass, SymplecticEulerIsStableJustBelowTwoOverOmega) {
    const double omega = std::sqrt(200.0);
    auto peak = [&](double factor) {
        double m = 0;
        for (double y : oscillate(0, Real(factor * 2 / omega), 2000)) m = std::max(m, std::abs(y));
        return m;
    };
    EXPECT_LT(peak(0.98), 0.02);  // bounded (symplectic Euler's ellipse grows near the limit)
    EXPECT_GT(peak(1.02), 1.0);   // blown up
}

TEST(SpringMass, EnergyStaysBoundedOverAThousandPeriods) {
    SpringMass solid({{two_nodes(0)}}, open_space());
    SpringMass::State s;
    solid.init(s);
    s.x[1].x() += Real(0.001);
    const double e0 = solid.energy(s),
                 h = 0.05 / std::sqrt(200.0);  // its shadow energy swings by ~omega h / 2
    double worst = 0;
    Vec3 momentum0 = Vec3::Zero();
    for (int n = 0; n < int(1000 * 0.4443 / h); ++n) {
        solid.substep(s, Real(h), nullptr);
        worst = std::max(worst, std::abs(solid.energy(s) - e0) / e0);
    }
    const Vec3 momentum = s.v[0] + s.v[1];
    EXPECT_LT(worst, 0.05);
    EXPECT_LT((momentum - momentum0).norm(), 1e-12);
}

TEST(SpringMass, CubeOnTheFloorKeepsItsShape) {
    // A 10 x 10 x 10-node rubber cube resting on a floor for 10 s: every node stays within
    // 2 % of the edge of where the rigidly moved rest shape puts it.
    ObstacleSet floor;
    floor.add(std::make_unique<PlaneObstacle>("floor", Vec3::Zero(), Vec3(0, 1, 0)));
    SceneContext c;
    c.domain = {Vec3(-1, -1, -1), Vec3(1, 1, 1)};
    c.obstacles = &floor;
    SolidSpec cube;
    cube.name = "cube";
    cube.shape = "box";
    cube.min = Vec3(-0.1, 0, -0.1);
    cube.max = Vec3(0.1, 0.2, 0.1);
    cube.spacing = 0.02;
    cube.density = 1100;
    cube.youngs_modulus = 3e5;
    cube.damping_ratio = 0.3;
    SpringMass solid({{cube}}, c);
    ASSERT_EQ(solid.node_count(), 1000u);
    SpringMass::State s;
    solid.init(s);
    const auto rest = s.x;
    while (s.time < 10) solid.step(s, Real(1) / 240);
    Vec3 shift = Vec3::Zero();
    for (std::size_t n = 0; n < rest.size(); ++n) shift += s.x[n] - rest[n];
    shift /= Real(rest.size());
    double worst = 0;
    for (std::size_t n = 0; n < rest.size(); ++n)
        worst = std::max(worst, double((s.x[n] - rest[n] - shift).norm()));
    EXPECT_LT(worst, 0.02 * 0.2);
    double lowest = 1;
    for (const Vec3& x : s.x) lowest = std::min(lowest, double(x.y()));
    EXPECT_GT(lowest, -1e-6);
    std::printf(
        "[ info ] cube on the floor after 10 s: largest deformation %.3g of the edge, "
        "%d substeps per 1/240 s\n",
        worst / 0.2, solid.substeps(Real(1) / 240));
}

TEST(SpringMass, EmbeddedSurfaceFollowsARigidMotionExactly) {
    SolidSpec ball;
    ball.name = "ball";
    ball.center = Vec3(0.3, 0.2, 0.1);
    ball.radius = 0.1;
    ball.spacing = 0.025;
    SpringMass solid({{ball}}, open_space());
    SpringMass::State s;
    solid.init(s);
    const TriangleMesh rest = solid.solid_meshes(s)[0];
    EXPECT_EQ(mesh_open_or_inconsistent_edges(rest), 0u);
    EXPECT_NEAR(mesh_volume(rest), double(ball.volume()), 0.02 * double(ball.volume()));
    const Eigen::AngleAxis<Real> rotation(Real(0.7), Vec3(1, 2, 3).normalized());
    const Vec3 move(0.5, -0.2, 0.3);
    for (Vec3& x : s.x) x = rotation * (x - ball.center) + ball.center + move;
    const TriangleMesh moved = solid.solid_meshes(s)[0];
    double worst = 0;
    for (std::size_t v = 0; v < rest.positions.size(); ++v) {
        const Vec3 expected =
            rotation * (rest.positions[v].cast<Real>() - ball.center) + ball.center + move;
        worst = std::max(worst, double((moved.positions[v].cast<Real>() - expected).norm()));
    }
    EXPECT_LT(worst, 1e-5);  // float vertices
}

// --- coupling ---------------------------------------------------------------------------

struct Tank {
    ObstacleSet obstacles;
    SceneContext context;
    explicit Tank(Vec3 size) {
        obstacles.add(
            std::make_unique<BoxContainerObstacle>("tank", Vec3::Zero(), size, Real(0.02), true));
        context.domain = {Vec3::Zero(), Vec3(size.x(), size.y() * 1.3, size.z())};
        context.obstacles = &obstacles;
    }
};

/// Water `depth` deep in a tank `width` wide, cells and node lattice of h, and a ball.
Genevaux2003Params ball_in_water(Real width, Real depth, Real h, Real radius, const Vec3& at,
                                 Real density) {
    Genevaux2003Params p;
    p.liquid.cell_size = h;
    p.liquid.cfl = 2;
    Region water;
    water.min = Vec3::Zero();
    water.max = Vec3(width, depth, width);
    p.liquid.liquid = {water};
    SolidSpec ball;
    ball.name = "ball";
    ball.center = at;
    ball.radius = radius;
    ball.spacing = h;
    ball.density = density;
    ball.youngs_modulus = 1e5;
    ball.damping_ratio = 0.2;
    p.solids.solids = {ball};
    return p;
}

/// A 0.6 m tank, water 0.3 m deep, h = 0.03, and a ball of radius 0.09 m.
Genevaux2003Params pool(Real ball_density, Real ball_y) {
    return ball_in_water(0.6, 0.3, 0.03, 0.09, Vec3(0.3, ball_y, 0.3), ball_density);
}

Vec3 centre(const SpringMass::State& s) {
    Vec3 c = Vec3::Zero();
    for (const Vec3& x : s.x) c += x;
    return c / Real(s.x.size());
}

TEST(Coupling, ForcesOnMarkersAndNodesCancel) {
    // PHYSICS T10: pairwise action and reaction; away from the walls the faces carry exactly
    // the markers' force.
    Tank tank(Vec3(0.6, 0.6, 0.6));
    Genevaux2003 g(pool(500, 0.3), tank.context);
    Genevaux2003::State s;
    g.init(s);
    for (int n = 0; n < 20; ++n) {
        g.step(s, Real(1) / 240);
        const auto& e = g.last_exchange();
        ASSERT_GT(e.pairs, 0u);
        const double scale = e.force_on_nodes.norm() + 1;
        EXPECT_LT((e.force_on_markers + e.force_on_nodes).norm(), 100 * kEps * scale)
            << "step " << n;
        EXPECT_LT((e.face_force - e.force_on_markers).norm(), 100 * kEps * scale) << "step " << n;
    }
}

TEST(Coupling, LightBallFloatsHeavyBallSinks) {
    Tank tank(Vec3(0.6, 0.6, 0.6));
    auto settle = [&](Real density, Real y0) {
        Genevaux2003 g(pool(density, y0), tank.context);
        Genevaux2003::State s;
        g.init(s);
        while (s.time < 2.5) g.step(s, std::min(g.max_stable_dt(s), Real(1) / 240));
        int inside = 0;
        const Vec3 c = centre(s.solid);
        for (const Vec3& x : s.fluid.markers.position)
            inside += (x - c).norm() < 0.09 - g.coupling_radius();
        return std::make_pair(c, inside);
    };
    // Released at rest half a radius too deep, the light ball rises to float half submerged
    // (its centre near the surface, a little higher: the force reaches R beyond the nodes).
    const auto [light, light_inside] = settle(500, 0.25);
    EXPECT_NEAR(light.y(), 0.3, 0.03);
    EXPECT_EQ(light_inside, 0);
    const auto [heavy, heavy_inside] = settle(2000, 0.3);
    EXPECT_LT(heavy.y(), 0.09 + 0.05);
    std::printf(
        "[ info ] ball of 500 kg/m^3 floats at y = %.3f m (surface 0.3, %d markers inside); "
        "of 2000 kg/m^3 rests at y = %.3f m\n",
        light.y(), light_inside, heavy.y());
}

/// A ball of radius 0.1 m released at rest with its centre at start_y in a 0.4 x 0.8 x 0.4 m
/// tank of water 0.7 m deep, with cells and lattice of h (0.02 m is the `buoyancy` preset's
/// quality 1): its centre's height and mean vertical speed, sampled every 10 ms.
struct Release {
    std::vector<double> t, y, v;
    int markers_inside = 0;  ///< liquid markers within 0.8 R of the centre at the end
    /// First time the ball's top reaches the resting surface (0.7 m); infinity if never.
    double breach() const {
        for (std::size_t n = 0; n < t.size(); ++n)
            if (y[n] + 0.1 >= 0.7) return t[n];
        return std::numeric_limits<double>::infinity();
    }
    /// Fastest |speed| while the ball is more than a radius clear of the surface and the
    /// floor: its terminal speed once it has had the room to reach it.
    double top_speed() const {
        double best = 0;
        for (std::size_t n = 0; n < t.size(); ++n)
            if (y[n] + 0.2 < 0.7 && y[n] > 0.2) best = std::max(best, std::abs(v[n]));
        return best;
    }
};

Release release_ball(Real density, Real h, double seconds, Real start_y, bool until_breach) {
    Tank tank(Vec3(0.4, 0.8, 0.4));
    const Genevaux2003Params p = ball_in_water(0.4, 0.7, h, 0.1, Vec3(0.2, start_y, 0.2), density);
    Genevaux2003 g(p, tank.context);
    Genevaux2003::State s;
    g.init(s);
    Release r;
    double next = 0;
    while (s.time < seconds && !(until_breach && r.breach() < seconds)) {
        g.step(s, std::min(g.max_stable_dt(s), Real(1) / 240));
        if (s.time < next) continue;
        next += 0.01;
        Vec3 v = Vec3::Zero();
        for (const Vec3& u : s.solid.v) v += u;
        r.t.push_back(double(s.time));
        r.y.push_back(double(centre(s.solid).y()));
        r.v.push_back(double(v.y()) / double(s.solid.v.size()));
    }
    const Vec3 c = centre(s.solid);
    for (const Vec3& x : s.fluid.markers.position) r.markers_inside += (x - c).norm() < 0.08;
    return r;
}

/// The drag coefficient of a ball of density ratio s moving at speed u in this tank: u is
/// first corrected for the tank's walls (a ball of d = D/2 in a tank of width D moves at
/// 1 - (d/D)^1.5 = 0.65 of its free terminal speed in the Newton regime, Munroe 1889, as
/// quoted by Chhabra et al., Powder Technology 2003), then u = sqrt(8 g R |1 - s| / (3 C_d)).
double drag_coefficient(double ratio, double speed) {
    const double free_speed = speed / (1 - std::pow(0.5, 1.5));
    return 8 * 9.81 * 0.1 * std::abs(1 - ratio) / (3 * free_speed * free_speed);
}

TEST(Coupling, SubmergedLightBallsRiseAtTheirTerminalSpeed) {
    // Buoyancy, added mass and drag all come from the pressure solve that the ball shares
    // with the liquid: it rises like a sphere with a drag coefficient of order one (0.3 to
    // 1.5) at any density ratio, and reaches the surface. (Ratio 0.5 is in the next test.)
    for (Real ratio : {Real(0.25), Real(0.75)}) {
        const Release r = release_ball(1000 * ratio, Real(0.02), 1.5, Real(0.2), true);
        const double cd = drag_coefficient(ratio, r.top_speed());
        std::printf(
            "[ info ] density ratio %.2f: top speed %.3f m/s (C_d %.2f), breach at %.3f s\n",
            double(ratio), r.top_speed(), cd, r.breach());
        EXPECT_GT(cd, 0.3) << "ratio " << ratio;
        EXPECT_LT(cd, 1.5) << "ratio " << ratio;
        EXPECT_LT(r.breach(), 1.5) << "ratio " << ratio;
        EXPECT_EQ(r.markers_inside, 0) << "ratio " << ratio;
    }
}

TEST(Coupling, ABallBreachesAtTheSameTimeAtEveryQuality) {
    // The buoyancy preset's ball (ratio 0.5) at quality 0.75, 1 and 1.5 of its cells and
    // lattice: the rise does not depend on the resolution (it did when the coupling force
    // alone carried the pressure to the ball, whose stiffness does not scale with h).
    // Under the sanitizers, ten times slower, quality 1.5 (two thirds of the cost) is left
    // out: the other builds check the physics at all three, this one the memory.
    std::vector<Real> qualities = {Real(0.75), Real(1), Real(1.5)};
    if (kSanitized) qualities.pop_back();
    std::vector<double> breach;
    for (Real quality : qualities) {
        const Release r = release_ball(500, Real(0.02) / quality, 1.5, Real(0.2), true);
        const double cd = drag_coefficient(0.5, r.top_speed());
        breach.push_back(r.breach());
        std::printf("[ info ] quality %.2f: top speed %.3f m/s (C_d %.2f), breach at %.3f s\n",
                    double(quality), r.top_speed(), cd, r.breach());
        EXPECT_GT(cd, 0.3) << "quality " << quality;
        EXPECT_LT(cd, 1.5) << "quality " << quality;
    }
    const auto [lo, hi] = std::minmax_element(breach.begin(), breach.end());
    EXPECT_LT(*hi, 1.0);
    EXPECT_LT(*hi / *lo, 1.15);
}

TEST(Coupling, AHeavyBallSinksWithoutFillingWithLiquid) {
    // Density ratio 2, released just under the surface (its centre at 0.58 m): it sinks at a speed
    // of the order of its terminal velocity and comes to rest on the floor, the liquid flowing
    // round it, not into it (of the ~2100 markers that would fill 0.8 R, fewer than 2 %).
    const Release r = release_ball(2000, Real(0.02), 1.2, Real(0.58), false);
    const double cd = drag_coefficient(2, r.top_speed());
    std::printf(
        "[ info ] density ratio 2: top speed %.3f m/s (C_d %.2f), rests at y = %.3f m, "
        "%d markers inside\n",
        r.top_speed(), cd, r.y.back(), r.markers_inside);
    EXPECT_GT(cd, 0.3);
    EXPECT_LT(cd, 1.5);
    EXPECT_LT(r.y.back(), 0.1);  // on the floor (y = 0), a little pressed in
    EXPECT_LT(std::abs(r.v.back()), 0.05);
    EXPECT_LT(r.markers_inside, 40);
}

TEST(Coupling, ResumeFromACheckpointIsBitIdentical) {
    Tank tank(Vec3(0.6, 0.6, 0.6));
    Genevaux2003 g(pool(500, 0.45), tank.context);
    Genevaux2003::State a;
    g.init(a);
    // Adaptive steps, as the shot takes them: the step bound must come back from the
    // checkpoint too (it depends on the last coupling field).
    auto dt = [](const Genevaux2003& solver, const Genevaux2003::State& st) {
        return std::min(solver.max_stable_dt(st), Real(1) / 240);
    };
    for (int n = 0; n < 30; ++n) g.step(a, dt(g, a));
    std::stringstream buffer;
    g.save(a, buffer);
    Genevaux2003 g2(pool(500, 0.45), tank.context);
    Genevaux2003::State b = g2.load(buffer);
    for (int n = 0; n < 20; ++n) {
        g.step(a, dt(g, a));
        g2.step(b, dt(g2, b));
    }
    EXPECT_EQ(a.solid.x, b.solid.x);
    EXPECT_EQ(a.solid.v, b.solid.v);
    EXPECT_EQ(a.fluid.markers.position, b.fluid.markers.position);
    for (int axis = 0; axis < 3; ++axis)
        EXPECT_EQ(a.fluid.grid.face(axis).values(), b.fluid.grid.face(axis).values());
}

TEST(Coupling, ReadParamsIsStrict) {
    Json doc = Json::parse(R"({"cell_size": 0.02,
        "liquid": [{"shape": "box", "min": [0,0,0], "max": [1,0.4,1]}],
        "solids": [{"shape": "ball", "center": [0.5,0.7,0.5], "radius": 0.1, "densty": 500}]})");
    JsonReader r(doc, "s.json", "/simulate");
    try {
        Genevaux2003::read_params(r);
        FAIL() << "no error";
    } catch (const ConfigError& e) {
        EXPECT_NE(std::string(e.what()).find("/simulate/solids/0/densty"), std::string::npos)
            << e.what();
    }
    Json twice = Json::parse(R"({"solids": [{"name": "a"}, {"name": "a"}]})");
    JsonReader rt(twice, "s.json", "/simulate");
    EXPECT_THROW(SpringMass::read_params(rt), ConfigError);
}

}  // namespace
}  // namespace tide::solvers
