// SPH fluids of Mao & Yang 2006: the kernel (PHYSICS T15), the small convex hull (T19), the
// virtual-particle response (T11), immiscibility (T12), mass and density (T13), Maxwell
// relaxation (T14) and exact resume.
#include <gtest/gtest.h>

#include <algorithm>
#include <random>
#include <sstream>

#include "core/parallel.h"
#include "solvers/sph/hull.h"
#include "solvers/sph/kernel.h"
#include "solvers/sph/sph_mao2006.h"

namespace tide::solvers {
namespace {

constexpr double kEps = std::numeric_limits<Real>::epsilon();

TEST(SphKernel, IntegratesToOneWithACompactOddGradient) {
    const Real h = 1;
    const CubicKernel W(h);
    const int n = 60;
    const Real d = 2 * h / n;
    double sum = 0;
    for (int k = -n; k <= n; ++k)
        for (int j = -n; j <= n; ++j)
            for (int i = -n; i <= n; ++i) sum += W.value(d * Vec3(i, j, k).norm()) * d * d * d;
    EXPECT_NEAR(sum, 1, 1e-3);
    EXPECT_EQ(W.value(h), 0);
    EXPECT_EQ(W.value(1.01 * h), 0);
    // The gradient is odd, points towards the other particle, and is the derivative.
    const Vec3 x(0.21, -0.13, 0.3);
    const Real r = x.norm();
    EXPECT_LT((W.gradient(x, r) + W.gradient(-x, r)).norm(), 10 * kEps);
    EXPECT_LT(W.gradient(x, r).dot(x), 0);
    // Central difference with the step that balances truncation and round-off.
    const double step = std::cbrt(kEps);
    const Real e = Real(step) * r;
    const Real numeric = (W.value(r + e) - W.value(r - e)) / (2 * e);
    EXPECT_NEAR(W.gradient(x, r).norm(), std::abs(numeric), 100 * step * step * std::abs(numeric));
}

std::vector<Vec3> random_points(int n, std::uint32_t seed) {
    std::mt19937 rng(seed);
    std::uniform_real_distribution<Real> u(-1, 1);
    std::vector<Vec3> p;
    while (int(p.size()) < n) {
        const Vec3 x(u(rng), u(rng), u(rng));
        if (x.norm() <= 1) p.push_back(x);
    }
    return p;
}

/// Brute force: a point is strictly inside the hull iff it is strictly below every plane
/// through three points that has all points on its other side or on it.
bool inside_brute_force(const std::vector<Vec3>& p, const Vec3& x, double tol) {
    const int n = int(p.size());
    bool any = false;
    for (int a = 0; a < n; ++a)
        for (int b = a + 1; b < n; ++b)
            for (int c = b + 1; c < n; ++c) {
                Vec3 nrm = (p[b] - p[a]).cross(p[c] - p[a]);
                if (nrm.norm() < tol) continue;
                nrm.normalize();
                int above = 0, below = 0;
                for (const Vec3& q : p) {
                    const Real s = nrm.dot(q - p[a]);
                    above += s > tol;
                    below += s < -tol;
                }
                if (above && below) continue;  // not a supporting plane
                any = true;
                const Real s = nrm.dot(x - p[a]) * (above ? -1 : 1);
                if (s >= -tol) return false;
            }
    return any;
}

TEST(SmallHull, ContainsEveryPointAndAgreesWithABruteForceHull) {
    const double tol = 1e3 * kEps;  // round-off of planes through unit-size points
    for (int n : {4, 10, 30, 64}) {
        const auto p = random_points(n, 7 + n);
        SmallHull hull;
        ASSERT_TRUE(hull.build(p.data(), n)) << n;
        // Every input point is inside or on every face; every face holds its 3 vertices.
        for (int f = 0; f < hull.face_count(); ++f) {
            const auto& face = hull.face(f);
            for (const Vec3& q : p) EXPECT_LE(face.normal.dot(q) - face.offset, tol);
            for (auto v : face.v) EXPECT_NEAR(face.normal.dot(p[v]) - face.offset, 0, tol);
        }
        // Euler: a closed triangulated hull with V vertices has 2V - 4 faces.
        std::vector<int> used(std::size_t(n), 0);
        for (int f = 0; f < hull.face_count(); ++f)
            for (auto v : hull.face(f).v) used[v] = 1;
        int vertices = 0;
        for (int u : used) vertices += u;
        EXPECT_EQ(hull.face_count(), 2 * vertices - 4) << n;
        if (n <= 30) {
            const auto queries = random_points(200, 99);
            for (const Vec3& q : queries)
                ASSERT_EQ(hull.contains(q, Real(tol)), inside_brute_force(p, q, tol)) << n;
        }
    }
    // Degenerate sets give no hull.
    std::vector<Vec3> flat = {Vec3(0, 0, 0), Vec3(1, 0, 0), Vec3(0, 1, 0), Vec3(1, 1, 0),
                              Vec3(0.5, 0.2, 0)};
    SmallHull hull;
    EXPECT_FALSE(hull.build(flat.data(), int(flat.size())));
    EXPECT_FALSE(hull.build(flat.data(), 3));
    // The exit along a direction from the centre of a unit cube's hull is 0.5.
    std::vector<Vec3> cube;
    for (int i = 0; i < 8; ++i) cube.emplace_back(i & 1, (i >> 1) & 1, (i >> 2) & 1);
    ASSERT_TRUE(hull.build(cube.data(), 8));
    EXPECT_NEAR(hull.exit_distance(Vec3::Constant(0.5), Vec3::UnitX()), 0.5, 8 * kEps);
    EXPECT_TRUE(hull.contains(Vec3::Constant(0.5), Real(tol)));
    EXPECT_FALSE(hull.contains(Vec3(1.1, 0.5, 0.5), Real(tol)));
}

TEST(SmallHull, AgreesWithCgalOnFacesAndInsideTests) {
    // PHYSICS T19 against the reference: the same hull vertices (Euler count), the same
    // answer on 1000 inside queries per set, and the same exit distances.
    const double tol = 1e3 * kEps;
    for (int n : {4, 10, 20, 40, 64}) {
        const auto p = random_points(n, 31 + n);
        SmallHull small, reference;
        ASSERT_TRUE(small.build(p.data(), n)) << n;
        ASSERT_TRUE(cgal_hull(p.data(), n, reference)) << n;
        EXPECT_EQ(small.face_count(), reference.face_count()) << n;
        const auto queries = random_points(1000, 5 + n);
        int disagree = 0;
        for (const Vec3& q : queries) {
            disagree += small.contains(q, Real(tol)) != reference.contains(q, Real(tol));
            if (small.contains(q, Real(tol))) {
                const Vec3 d = (q - Vec3(0.1, 0.2, 0.3)).normalized();
                EXPECT_NEAR(small.exit_distance(q, d), reference.exit_distance(q, d), 1e2 * tol);
            }
        }
        EXPECT_EQ(disagree, 0) << n;
    }
    // A cube with interior points: 12 triangles over its 8 corners.
    std::vector<Vec3> cube;
    for (int i = 0; i < 8; ++i) cube.emplace_back(i & 1, (i >> 1) & 1, (i >> 2) & 1);
    cube.emplace_back(0.5, 0.5, 0.5);
    cube.emplace_back(0.2, 0.7, 0.4);
    SmallHull reference;
    ASSERT_TRUE(cgal_hull(cube.data(), int(cube.size()), reference));
    EXPECT_EQ(reference.face_count(), 12);
    for (int f = 0; f < reference.face_count(); ++f)
        for (auto v : reference.face(f).v) EXPECT_LT(v, 8);
    // Flat and too small sets give no hull, as with SmallHull.
    std::vector<Vec3> flat = {Vec3(0, 0, 0), Vec3(1, 0, 0), Vec3(0, 1, 0), Vec3(1, 1, 0),
                              Vec3(0.5, 0.2, 0)};
    EXPECT_FALSE(cgal_hull(flat.data(), int(flat.size()), reference));
    EXPECT_FALSE(cgal_hull(cube.data(), 3, reference));
}

SceneContext open_space() {
    SceneContext c;
    c.domain = {Vec3::Constant(-2), Vec3::Constant(2)};
    c.gravity = Vec3::Zero();
    return c;
}

Region sphere(Vec3 c, Real r, Vec3 v = Vec3::Zero()) {
    Region g;
    g.shape = "sphere";
    g.center = c;
    g.radius = r;
    g.velocity = v;
    return g;
}

SphFluid fluid(std::string name, Region r, Real density = 1000) {
    SphFluid f;
    f.name = std::move(name);
    f.regions = {r};
    f.density = density;
    return f;
}

TEST(Sph, VirtualParticleCollisionConservesMomentum) {
    // PHYSICS T11: one particle of A moving inside a block of B at rest.
    SphParams p;
    const Vec3 site = Vec3::Constant(0.005);  // a site of the lattice (spacing 0.01 from -2)
    p.fluids = {fluid("a", sphere(site, 0.004)), fluid("b", sphere(site, 0.06), 3000)};
    SphMao2006 sph(p, open_space());
    SphMao2006::State s;
    sph.init(s);
    const auto& fluid_of = sph.fluid_of();
    std::size_t i = 0;
    ASSERT_EQ(std::count(fluid_of.begin(), fluid_of.end(), 0u), 1);
    while (fluid_of[i] != 0) ++i;
    // Shift it off the lattice so it is strictly inside B's neighbour hull.
    s.x[i] = site + Vec3(0.0013, 0.0021, -0.0007);
    s.v[i] = Vec3(1, 0.5, 0);
    Vec3 before = Vec3::Zero();
    for (std::size_t k = 0; k < s.x.size(); ++k) before += sph.masses()[k] * s.v[k];
    sph.build_neighbors(s);
    ASSERT_TRUE(sph.collide(s, i, 1));
    Vec3 after = Vec3::Zero();
    for (std::size_t k = 0; k < s.x.size(); ++k) after += sph.masses()[k] * s.v[k];
    EXPECT_LT((after - before).norm(), 1e3 * kEps * before.norm());
    // The virtual particle of B (3x heavier, at rest) throws A back: v_i = (m_i - m_j)/(m_i + m_j)
    // v_i.
    const Real mi = sph.masses()[i], mj = 3 * mi;
    EXPECT_LT((s.v[i] - (mi - mj) / (mi + mj) * Vec3(1, 0.5, 0)).norm(), 1e3 * kEps);
}

/// Two blobs of 1000 kg/m^3, 5 cm radius, meeting head-on at 1 m/s each.
SphParams two_blobs(bool collision, Real ms = 0) {
    SphParams p;
    p.fluids = {fluid("left", sphere(Vec3(-0.055, 0, 0), 0.05, Vec3(1, 0, 0))),
                fluid("right", sphere(Vec3(0.055, 0.01, 0), 0.05, Vec3(-1, 0, 0)))};
    for (auto& f : p.fluids) f.shear_modulus = ms;
    p.collision = collision;
    return p;
}

TEST(Sph, CollidingFluidsDoNotMix) {
    // PHYSICS T12: with the model at most 0.5 % of the particles end a step inside the other
    // fluid's hull; without it the blobs pass into each other.
    auto run = [](bool collision) {
        SphMao2006 sph(two_blobs(collision), open_space());
        SphMao2006::State s;
        sph.init(s);
        double worst = 0;
        while (s.time < 0.06) {
            sph.step(s, sph.max_stable_dt(s));
            worst = std::max(worst, double(sph.count_inside(s)) / double(s.x.size()));
        }
        return worst;
    };
    const double with = run(true), without = run(false);
    EXPECT_LE(with, 0.005);
    EXPECT_GT(without, 0.05);
    std::printf(
        "[ info ] two blobs: at most %.2f %% inside the other fluid (without the model: "
        "%.1f %%)\n",
        100 * with, 100 * without);
}

TEST(Sph, InsideTestAgreesWithTheHullOfEveryNeighbourhood) {
    // The solver rejects a particle whose other-fluid neighbours all lie beyond one plane
    // through it before building their hull: on two fluids scattered at random through one
    // box, it counts exactly the particles a hull of each neighbourhood contains.
    SphParams p = two_blobs(true);
    SphMao2006 sph(p, open_space());
    SphMao2006::State s;
    sph.init(s);
    std::mt19937 rng(7);
    std::uniform_real_distribution<Real> u(-0.06, 0.06);
    for (Vec3& x : s.x) x = Vec3(u(rng), u(rng), u(rng));
    const Real h = sph.support();
    std::size_t expected = 0;
    for (std::size_t i = 0; i < s.x.size(); ++i) {
        const std::uint32_t other = 1 - sph.fluid_of()[i];
        std::vector<std::pair<Real, std::uint32_t>> near;
        for (std::uint32_t j = 0; j < s.x.size(); ++j) {
            const Real d2 = (s.x[j] - s.x[i]).squaredNorm();
            if (sph.fluid_of()[j] == other && d2 < h * h) near.push_back({d2, j});
        }
        std::sort(near.begin(), near.end());
        near.resize(std::min<std::size_t>(near.size(), SmallHull::kMaxPoints));
        if (near.size() < 4) continue;
        std::vector<Vec3> points;
        for (const auto& [d2, j] : near) points.push_back(s.x[j]);
        SmallHull hull;
        expected +=
            hull.build(points.data(), int(points.size())) && hull.contains(s.x[i], Real(1e-9) * h);
    }
    const std::size_t counted = sph.count_inside(s);
    EXPECT_EQ(counted, expected);
    EXPECT_GT(expected, s.x.size() / 4);  // the test has cases of both kinds
    EXPECT_LT(expected, s.x.size());
}

TEST(Sph, MassIsKeptAndTheInteriorStaysAtRestDensity) {
    // PHYSICS T13: no particle is lost or changes mass through a collision, and the mean
    // density of the interior (particles with at least 75 % of a full lattice's neighbours
    // within h, so the surface's kernel deficit is left out) stays within 3 % of rest.
    SphParams p = two_blobs(true, 1e3);
    for (auto& f : p.fluids) f.surface_tension = 1;  // as the presets: cohesion holds them
    SphMao2006 sph(p, open_space());
    SphMao2006::State s;
    sph.init(s);
    const std::size_t count = s.x.size();
    double mass0 = 0;
    for (Real m : sph.masses()) mass0 += double(m);
    const CubicKernel W(sph.support());
    const Real h = sph.support();
    // Neighbours of an interior lattice site within h, itself included.
    const int reach = int(std::floor(h / Real(0.01) + Real(1e-9)));
    std::size_t full = 0;
    for (int k = -reach; k <= reach; ++k)
        for (int j = -reach; j <= reach; ++j)
            for (int i = -reach; i <= reach; ++i) full += Real(0.01) * Vec3(i, j, k).norm() <= h;
    double worst = 0;
    for (int checkpoint = 0; checkpoint < 3; ++checkpoint) {
        const Real until = Real(0.02) * Real(checkpoint + 1);
        while (s.time < until) sph.step(s, sph.max_stable_dt(s));
        double sum = 0;
        int interior = 0;
        for (std::size_t i = 0; i < s.x.size(); ++i) {
            Real rho = 0;
            std::size_t neighbours = 0;
            for (std::size_t j = 0; j < s.x.size(); ++j) {
                if (sph.fluid_of()[j] != sph.fluid_of()[i]) continue;
                const Real r = (s.x[i] - s.x[j]).norm();
                if (r > h) continue;
                rho += sph.masses()[j] * W.value(r);
                ++neighbours;
            }
            if (double(neighbours) < 0.75 * double(full)) continue;
            sum += double(rho / sph.rest_density(sph.fluid_of()[i]));
            ++interior;
        }
        ASSERT_GT(interior, 50);
        worst = std::max(worst, std::abs(sum / interior - 1));
    }
    double mass = 0;
    for (Real m : sph.masses()) mass += double(m);
    EXPECT_EQ(s.x.size(), count);
    EXPECT_EQ(mass, mass0);
    EXPECT_LE(worst, 0.03);
    std::printf("[ info ] interior mean density within %.2f %% of rest through the impact\n",
                100 * worst);
}

/// A 10 cm column of water in a narrow tank under gravity, after 0.6 s.
struct ColumnResult {
    double height_ratio, mean_speed, p95_speed, max_speed, lowest;
    long steps;
};
ColumnResult settle_column(PressureSolver pressure) {
    ObstacleSet floor;
    floor.add(std::make_unique<BoxContainerObstacle>("tank", Vec3(-0.04, 0, -0.04),
                                                     Vec3(0.04, 0.2, 0.04), Real(0.01), true));
    SceneContext c = open_space();
    c.gravity = Vec3(0, -9.81, 0);
    c.obstacles = &floor;
    Region column;
    column.min = Vec3(-0.04, 0, -0.04);
    column.max = Vec3(0.04, 0.1, 0.04);
    SphParams p;
    p.fluids = {fluid("water", column)};
    p.fluids[0].viscosity = 5;
    p.pressure = pressure;
    p.density_tolerance = Real(1e-4);  // dfsph: 0.01 % (at the default 0.1 % it jitters more)
    SphMao2006 sph(p, c);
    SphMao2006::State s;
    sph.init(s);
    auto mean_height = [](const SphMao2006::State& st) {
        double y = 0;
        for (const Vec3& x : st.x) y += x.y();
        return y / double(st.x.size());
    };
    const double y0 = mean_height(s);
    ColumnResult r{0, 0, 0, 0, 1, 0};
    while (s.time < 0.6) {
        sph.step(s, std::min(sph.max_stable_dt(s), Real(2e-3)));
        ++r.steps;
    }
    std::vector<double> speed;
    for (const Vec3& v : s.v) speed.push_back(double(v.norm()));
    std::sort(speed.begin(), speed.end());
    for (double v : speed) r.mean_speed += v / double(speed.size());
    r.p95_speed = speed[speed.size() * 95 / 100];
    r.max_speed = speed.back();
    for (const Vec3& x : s.x) r.lowest = std::min(r.lowest, double(x.y()));
    r.height_ratio = mean_height(s) / y0;
    return r;
}

TEST(Sph, ColumnInATankSettlesToRest) {
    // PHYSICS T1/T13 for SPH: the column comes to rest. Its weak compressibility g H / c0^2
    // is 0.25 %, but the walls (the nearest obstacle surface, mirrored) miss the second wall
    // in corners and edges, so the column settles about 5 % lower: bounded here at 7 % (a
    // known limit, docs/solvers/sph_mao2006.md). At rest on average: a few surface particles
    // keep a jitter (in float builds up to 0.13 m/s, the noise floor of c0^2 times the
    // density round-off).
    for (PressureSolver pressure : {PressureSolver::eos, PressureSolver::dfsph}) {
        const ColumnResult r = settle_column(pressure);
        const char* name = pressure == PressureSolver::eos ? "eos" : "dfsph";
        EXPECT_NEAR(r.height_ratio, 1, 0.07) << name;
        // DFSPH without its divergence solve keeps a little more jitter.
        EXPECT_LT(r.mean_speed, pressure == PressureSolver::eos ? 0.02 : 0.04) << name;
        // A few surface particles jitter. Under dfsph the fastest one's speed depends on
        // the rounding of the sums (0.22 or 0.55 m/s in double for two orders of the same
        // sums, 0.4 in float): the bound on it is loose, and 95 % of the particles must be
        // slower than 0.2 m/s (0.11 measured in double).
        EXPECT_LT(r.p95_speed, pressure == PressureSolver::eos ? 0.08 : 0.2) << name;
        EXPECT_LT(r.max_speed, pressure == PressureSolver::eos ? 0.2 : 1.0) << name;
        EXPECT_GE(r.lowest, 0.0) << name;
        std::printf(
            "[ info ] SPH column (%s) after 0.6 s in %ld steps: mean height x %.4f, mean |v| "
            "%.3g m/s, 95th percentile %.3g m/s, |v|max %.3g m/s\n",
            name, r.steps, r.height_ratio, r.mean_speed, r.p95_speed, r.max_speed);
    }
}

/// A moving obstacle: a plunger of a quarter of the tank's cross-section (A = 0.01 m^2)
/// pushed down at 0.1 m/s into a 10 cm pool (the domain box is the tank), to 4 cm above the
/// floor. With dfsph the liquid left under it fills A x 4 cm at rest density: the particles
/// there, spacing^3 each, within 2 %, so the sweep drove out what it swept, neither
/// compressing the liquid under it nor letting it through. No particle is ever more than half
/// a spacing inside the plunger, which the solve meets with its velocity.
void expect_plunger_sweeps_its_volume(PressureSolver pressure) {
    const char* name = pressure == PressureSolver::eos ? "eos" : "dfsph";
    ObstacleSet plunger;
    plunger.add(std::make_unique<MovingObstacle>(
        std::make_unique<BoxObstacle>("plunger", Vec3(-0.05, 0.12, -0.05), Vec3(0.05, 0.4, 0.05)),
        Motion({{0.2, Vec3::Zero(), Vec3::Zero(), 1}, {1.0, Vec3(0, -0.08, 0), Vec3::Zero(), 1}},
               Motion::Interpolation::linear, Motion::Extrapolation::hold, Vec3::Zero())));
    SceneContext c;
    c.domain = {Vec3(-0.1, 0, -0.1), Vec3(0.1, 0.3, 0.1)};
    c.gravity = Vec3(0, -9.81, 0);
    c.obstacles = &plunger;
    Region pool;
    pool.min = Vec3(-0.1, 0, -0.1);
    pool.max = Vec3(0.1, 0.1, 0.1);
    SphParams p;
    p.fluids = {fluid("water", pool)};
    p.fluids[0].viscosity = 5;
    p.pressure = pressure;
    p.divergence_solve = true;
    SphMao2006 sph(p, c);
    SphMao2006::State s;
    sph.init(s);
    Real deepest = 0;  // inside the plunger [m]
    while (s.time < 1.2) {
        plunger.set_time(s.time);
        sph.step(s, std::min(sph.max_stable_dt(s), Real(2e-3)));
        plunger.set_time(s.time);
        for (const Vec3& x : s.x) deepest = std::max(deepest, -plunger.distance(x));
    }
    int under = 0;
    for (const Vec3& x : s.x) under += std::max(std::abs(x.x()), std::abs(x.z())) < 0.05;
    const double swept = double(under) * std::pow(double(p.spacing), 3) / (0.01 * 0.04);
    std::printf(
        "[ info ] SPH plunger (%s): the liquid under it fills %.4f of the space left; "
        "deepest inside %.2f spacings; compression mean %.3g %%, largest %.3g %%\n",
        name, swept, double(deepest / p.spacing), 100 * sph.mean_compression(),
        100 * sph.max_compression());
    // The fill is dfsph's claim. eos packs the particles beside a moving wall denser than
    // they read (1.020 here, 1.03 at c0 = 60 m/s; see docs/solvers/sph_mao2006.md): for it
    // the plunger only has to keep out of the liquid without squeezing it.
    if (pressure == PressureSolver::dfsph) {
        EXPECT_NEAR(swept, 1, 0.02) << name;
    }
    EXPECT_LT(sph.max_compression(), 0.01) << name;  // and not by squeezing it
    EXPECT_LT(deepest, 0.5 * p.spacing) << name;
}

TEST(Sph, APistonPushedIntoAClosedBoxDrivesUATOutOfItsOutlet) {
    // A piston pushed into a closed box with one outlet: the box (the domain, 0.4 x 0.4 x
    // 0.1 m) is full of water to y = 0.1 m and closed on top by a piston that spans it but
    // for a 0.1 m slot along one wall. From t = 0.3 s (the start lattice settled) the piston
    // descends at U = 0.05 m/s for 1 s. The water risen above y = 0.1 (up the slot) must be
    // U A t, A = 0.3 x 0.1 m^2: its particles, spacing^3 each, within 2 %, and none deeper
    // than half a spacing inside the piston. dfsph, the solver that holds the density: eos at c0 =
    // 20 m/s drives 0.93 of it out, at c0 = 60 m/s 0.965 (docs/solvers/sph_mao2006.md).
    const double U = 0.05, A = 0.3 * 0.1, t_start = 0.3, t_end = 1.3, top = 0.1;
    ObstacleSet piston;
    piston.add(std::make_unique<MovingObstacle>(
        std::make_unique<BoxObstacle>("piston", Vec3(-0.1, top, -0.1), Vec3(0.3, 0.6, 0.2)),
        Motion({{Real(t_start), Vec3::Zero(), Vec3::Zero(), 1},
                {Real(t_end), Vec3(0, Real(-U * (t_end - t_start)), 0), Vec3::Zero(), 1}},
               Motion::Interpolation::linear, Motion::Extrapolation::hold, Vec3::Zero())));
    SceneContext c;
    c.domain = {Vec3::Zero(), Vec3(0.4, 0.4, 0.1)};
    c.gravity = Vec3(0, -9.81, 0);
    c.obstacles = &piston;
    Region water;
    water.min = Vec3::Zero();
    water.max = Vec3(0.4, Real(top), 0.1);
    SphParams p;
    p.fluids = {fluid("water", water)};
    p.fluids[0].viscosity = 5;
    p.pressure = PressureSolver::dfsph;
    p.divergence_solve = true;
    SphMao2006 sph(p, c);
    SphMao2006::State s;
    sph.init(s);
    Real deepest = 0;               // inside the piston [m]
    while (s.time < t_end + 0.3) {  // and 0.3 s for the slot to settle
        piston.set_time(s.time);
        sph.step(s, std::min(sph.max_stable_dt(s), Real(2e-3)));
        piston.set_time(s.time);
        for (const Vec3& x : s.x) deepest = std::max(deepest, -piston.distance(x));
    }
    int above = 0;
    for (const Vec3& x : s.x) above += x.y() > top;
    const double risen =
        double(above) * std::pow(double(p.spacing), 3) / (U * A * (t_end - t_start));
    std::printf(
        "[ info ] SPH piston into a closed box: above the outlet %.4f of U A t; deepest inside "
        "%.2f spacings; compression mean %.3g %%, largest %.3g %%\n",
        risen, double(deepest / p.spacing), 100 * sph.mean_compression(),
        100 * sph.max_compression());
    EXPECT_NEAR(risen, 1, 0.02);
    EXPECT_LT(deepest, 0.5 * p.spacing);
}

/// A pool of water (viscosity 0.01 Pa s), 0.5 x 0.3 x 0.2 m on a 2 cm lattice, in the domain
/// box, let go at rest for 1 s: the kinetic energy at 0.25 s and at 1 s [J], and the fastest
/// particle at the end.
struct PoolRest {
    double early = 0, late = 0, fastest = 0, mass = 0;
};
PoolRest pool_at_rest(PressureSolver pressure) {
    SceneContext c;
    c.domain = {Vec3::Zero(), Vec3(0.5, 0.6, 0.2)};
    c.gravity = Vec3(0, -9.81, 0);
    Region pool;
    pool.min = Vec3::Zero();
    pool.max = Vec3(0.5, 0.3, 0.2);
    SphParams p;
    p.spacing = 0.02;
    p.fluids = {fluid("water", pool)};
    p.fluids[0].viscosity = 0.01;
    p.pressure = pressure;
    SphMao2006 sph(p, c);
    SphMao2006::State s;
    sph.init(s);
    PoolRest r;
    r.mass = 1000 * 0.5 * 0.3 * 0.2;
    auto energy = [&] {
        double e = 0;
        for (const Vec3& v : s.v)
            e += 0.5 * 1000 * std::pow(double(p.spacing), 3) * v.squaredNorm();
        return e;
    };
    while (s.time < 1) {
        sph.step(s, std::min(sph.max_stable_dt(s), Real(0.005)));
        if (r.early == 0 && s.time >= 0.25) r.early = energy();
    }
    r.late = energy();
    for (const Vec3& v : s.v) r.fastest = std::max(r.fastest, double(v.norm()));
    return r;
}

TEST(Sph, APoolOfWaterAtRestInTheBoxStaysAtRest) {
    // Its start lattice holds no hydrostatic pressure, so it first settles and rings; what
    // must not happen is the walls feeding that ringing. With their pressure counted twice
    // they did: 0.35 J at 0.25 s grew to 19 J at 1 s under eos (particles at 3 m/s, a
    // mean speed of 1.1 m/s in a pool at rest), and 4 J to 9 J under dfsph.
    for (PressureSolver pressure : {PressureSolver::eos, PressureSolver::dfsph}) {
        const char* name = pressure == PressureSolver::eos ? "eos" : "dfsph";
        const PoolRest r = pool_at_rest(pressure);
        const double rms = std::sqrt(2 * r.late / r.mass);
        std::printf(
            "[ info ] pool at rest (%s): kinetic energy %.3g J at 0.25 s, %.3g J at 1 s "
            "(rms speed %.3g m/s), fastest %.3g m/s\n",
            name, r.early, r.late, rms, r.fastest);
        EXPECT_LT(r.late, 1.5 * r.early + 0.05) << name;  // the ringing does not grow
        EXPECT_LT(rms, 0.1 * std::sqrt(9.81 * 0.3)) << name;
    }
}

TEST(Sph, APlungerPushedIntoAPoolDrivesOutTheVolumeItSweeps) {
    expect_plunger_sweeps_its_volume(PressureSolver::dfsph);
}

TEST(Sph, APlungerPushedIntoAPoolDrivesOutTheVolumeItSweepsWithTheStateEquation) {
    expect_plunger_sweeps_its_volume(PressureSolver::eos);
}

TEST(Sph, MaxwellStressRelaxes) {
    // PHYSICS T14: a stress at rest decays as exp(-t / lambda_r) (the interior, where the
    // velocity gradient stays zero).
    SphParams p;
    p.fluids = {fluid("gel", sphere(Vec3::Zero(), 0.05))};
    p.fluids[0].shear_modulus = 1;
    p.fluids[0].relaxation_time = 0.05;
    SphMao2006 sph(p, open_space());
    SphMao2006::State s;
    sph.init(s);
    Eigen::Matrix<Real, 3, 3> t0;
    t0 << 10, 2, 0, 2, -4, 1, 0, 1, -6;
    for (auto& t : s.stress) t = t0;
    std::size_t centre = 0;
    for (std::size_t i = 0; i < s.x.size(); ++i)
        if (s.x[i].norm() < s.x[centre].norm()) centre = i;
    for (int n = 0; n < 500; ++n) sph.step(s, Real(1e-4));
    const double ratio = double(s.stress[centre](0, 0) / t0(0, 0));
    EXPECT_NEAR(ratio, std::exp(-1.0), 0.02 * std::exp(-1.0));
}

TEST(Sph, MaxwellStressUnderPlanarExtension) {
    // PHYSICS T14: under the imposed flow v = (e x, -e y, 0) (no rotation), the stress builds
    // as T_xx = 2 Ms lambda e (1 - exp(-t / lambda)): 400 (1 - 1/e) Pa at t = lambda here.
    SphParams p;
    Region block;
    block.min = Vec3::Constant(-0.08);
    block.max = Vec3::Constant(0.08);
    p.fluids = {fluid("gel", block)};
    p.fluids[0].shear_modulus = 1e3;
    p.fluids[0].relaxation_time = 0.2;
    p.fluids[0].viscosity = 0;
    SphMao2006 sph(p, open_space());
    SphMao2006::State s;
    sph.init(s);
    std::size_t centre = 0;
    for (std::size_t i = 0; i < s.x.size(); ++i)
        if (s.x[i].norm() < s.x[centre].norm()) centre = i;
    const Real rate = 1, dt = Real(2e-4);
    for (int n = 0; n < 1000; ++n) {
        for (std::size_t i = 0; i < s.x.size(); ++i)
            s.v[i] = Vec3(rate * s.x[i].x(), -rate * s.x[i].y(), 0);
        sph.step(s, dt);
    }
    const double expected = 2 * 1e3 * 0.2 * (1 - std::exp(-1.0));
    // 3 %: the uncorrected SPH velocity gradient reads about 2 % low on this lattice.
    EXPECT_NEAR(double(s.stress[centre](0, 0)), expected, 0.03 * expected);
    EXPECT_NEAR(double(s.stress[centre](1, 1)), -expected, 0.03 * expected);
    std::printf("[ info ] planar extension: T_xx = %.1f Pa (expected %.1f)\n",
                double(s.stress[centre](0, 0)), expected);
}

TEST(Sph, StiffElasticBlobStaysAtRest) {
    // Velocity first, then the stress from the new velocity (symplectic): a resting blob of
    // Ms = 10^5 Pa with cohesion stays at rest (stepping both from the old velocity grew an
    // elastic mode and burst it within 0.1 s).
    SphParams p;
    p.fluids = {fluid("gel", sphere(Vec3::Zero(), 0.05))};
    p.fluids[0].shear_modulus = 1e5;
    p.fluids[0].surface_tension = 1;
    SphMao2006 sph(p, open_space());
    SphMao2006::State s;
    sph.init(s);
    while (s.time < 0.2) sph.step(s, sph.max_stable_dt(s));
    double vmax = 0;
    for (const Vec3& v : s.v) vmax = std::max(vmax, double(v.norm()));
    EXPECT_LT(vmax, 0.2);
}

/// Spread along x (standard deviation) of fluid f's particles: robust to a stray particle.
double extent_x(const SphMao2006& sph, const SphMao2006::State& s, std::uint32_t f) {
    double sum = 0, sum2 = 0, count = 0;
    for (std::size_t i = 0; i < s.x.size(); ++i)
        if (sph.fluid_of()[i] == f) {
            sum += double(s.x[i].x()), sum2 += double(s.x[i].x()) * double(s.x[i].x());
            ++count;
        }
    return std::sqrt(std::max(0.0, sum2 / count - (sum / count) * (sum / count)));
}

TEST(Sph, AlternatingOrderRemovesTheDeformationBias) {
    // PHYSICS T12 and T11: two identical blobs head-on. With the order alternating, both
    // flatten alike (within 5 %) and the centre of mass stays at rest. The fixed order is
    // reported: at this resolution and over one impact it shows no larger bias (few
    // particles are projected per step).
    auto run = [](bool alternate, double* com_speed) {
        SphParams p;
        p.fluids = {fluid("a", sphere(Vec3(-0.06, 0, 0), 0.05, Vec3(2, 0, 0))),
                    fluid("b", sphere(Vec3(0.06, 0, 0), 0.05, Vec3(-2, 0, 0)))};
        for (auto& f : p.fluids) f.shear_modulus = 1e3, f.viscosity = 2, f.relaxation_time = 0.05;
        p.alternate_order = alternate;
        SphMao2006 sph(p, open_space());
        SphMao2006::State s;
        sph.init(s);
        const double a0 = extent_x(sph, s, 0), b0 = extent_x(sph, s, 1);
        Vec3 momentum = Vec3::Zero();
        double total = 0;
        while (s.time < 0.03) sph.step(s, sph.max_stable_dt(s));
        const double da = a0 - extent_x(sph, s, 0), db = b0 - extent_x(sph, s, 1);
        const double worst = std::abs(da - db) / std::max(da, db);
        for (std::size_t i = 0; i < s.x.size(); ++i) {
            momentum += sph.masses()[i] * s.v[i];
            total += double(sph.masses()[i]);
        }
        *com_speed = double(momentum.norm()) / total;
        return worst;
    };
    double com = 0, com_fixed = 0;
    const double alternating = run(true, &com), fixed = run(false, &com_fixed);
    EXPECT_LE(alternating, 0.05);
    EXPECT_LT(com, 1e-6);
    EXPECT_LT(com_fixed, 1e-6);
    std::printf(
        "[ info ] deformation asymmetry: %.1f %% alternating, %.1f %% first-fluid-first; "
        "centre of mass %.2g m/s\n",
        100 * alternating, 100 * fixed, com);
}

TEST(Sph, ResumeFromACheckpointIsBitIdentical) {
    // eos, and dfsph with both solves: their warm starts are part of the state.
    for (int variant = 0; variant < 2; ++variant) {
        SphParams p = two_blobs(true, 1e3);
        if (variant == 1) p.pressure = PressureSolver::dfsph, p.divergence_solve = true;
        SphMao2006 sph(p, open_space());
        SphMao2006::State a;
        sph.init(a);
        // (until the blobs have met: dfsph's warm starts then hold stiffness)
        auto met = [&] {
            return variant == 0 || *std::max_element(a.stiffness.begin(), a.stiffness.end()) > 0;
        };
        for (int n = 0; n < 30 || (!met() && n < 1000); ++n) sph.step(a, sph.max_stable_dt(a));
        if (variant == 1) {
            EXPECT_GT(*std::max_element(a.stiffness.begin(), a.stiffness.end()), 0);
            EXPECT_GT(*std::max_element(a.stiffness_v.begin(), a.stiffness_v.end()), 0);
        }
        std::stringstream buffer;
        sph.save(a, buffer);
        SphMao2006 other(p, open_space());
        SphMao2006::State b = other.load(buffer);
        for (int n = 0; n < 20; ++n) {
            sph.step(a, sph.max_stable_dt(a));
            other.step(b, other.max_stable_dt(b));
        }
        EXPECT_EQ(a.x, b.x) << variant;
        EXPECT_EQ(a.v, b.v) << variant;
    }
}

/// A small dam break (a 15 cm block in a 60 x 30 x 15 cm tank, 1 cm lattice) under dfsph
/// for 0.3 s: the mean and largest compression over the steps, the mean iterations, the
/// steps, the fastest particle, and at the end the centroid and the share of particles
/// inside another fluid.
struct DamBreak {
    double mean_compression = 0, max_compression = 0, density_iterations = 0,
           divergence_iterations = 0, fastest = 0, inside = 0;
    long steps = 0;
    Eigen::Vector3d centroid = Eigen::Vector3d::Zero();
};
/// The dam break's block as `fluids` identical fluids side by side along the flow.
SphMao2006 dfsph_dam_break_solver(bool divergence, int fluids = 1) {
    SceneContext c;
    c.domain = {Vec3::Zero(), Vec3(0.6, 0.3, 0.15)};
    c.gravity = Vec3(0, -9.81, 0);
    Region block;
    block.min = Vec3::Zero();
    block.max = Vec3::Constant(0.15);
    SphParams p;
    p.spacing = 0.01;
    p.support = 2;
    p.pressure = PressureSolver::dfsph;
    p.divergence_solve = divergence;
    for (int f = 0; f < fluids; ++f) {
        Region slab = block;
        slab.min.x() = block.max.x() * Real(f) / Real(fluids);
        slab.max.x() = block.max.x() * Real(f + 1) / Real(fluids);
        p.fluids.push_back(fluid("water" + std::to_string(f + 1), slab));
        p.fluids.back().viscosity = 0.01;
    }
    return SphMao2006(p, c);
}

DamBreak dfsph_dam_break(bool divergence, int fluids = 1) {
    SphMao2006 sph = dfsph_dam_break_solver(divergence, fluids);
    SphMao2006::State s;
    sph.init(s);
    DamBreak r;
    long steps = 0;
    while (s.time < 0.3) {
        sph.step(s, std::min(sph.max_stable_dt(s), Real(2e-3)));
        ++steps;
        r.mean_compression += sph.mean_compression();
        r.max_compression = std::max(r.max_compression, sph.max_compression());
        for (const Vec3& v : s.v) r.fastest = std::max(r.fastest, double(v.norm()));
    }
    r.steps = steps;
    for (const Vec3& x : s.x) r.centroid += x.cast<double>() / double(s.x.size());
    r.inside = double(sph.count_inside(s)) / double(s.x.size());
    r.mean_compression /= double(steps);
    r.density_iterations = double(sph.pressure_iterations()) / double(steps);
    r.divergence_iterations = double(sph.divergence_iterations()) / double(steps);
    return r;
}

TEST(Sph, DfsphHoldsItsDensityToleranceThroughADamBreak) {
    // The density solve stops at a mean predicted compression of 0.1 %; the compression
    // found at the next step's start stays near it. The divergence solve, which takes the
    // compression rate out first, leaves the density solve less to do.
    const DamBreak alone = dfsph_dam_break(false), both = dfsph_dam_break(true);
    for (const DamBreak& r : {alone, both}) {
        EXPECT_LT(r.mean_compression, 2e-3);
        // The largest, 1-2.8 %, where the wave hits the far wall (10 % before the solve
        // bounded the worst particle and the walls held the velocities it predicts with).
        EXPECT_LT(r.max_compression, 0.03);
        EXPECT_GE(r.density_iterations, 1.0);  // at least one correction per step
    }
    EXPECT_GE(both.divergence_iterations, 1.0);
    EXPECT_LE(both.density_iterations, alone.density_iterations);
    std::printf(
        "[ info ] dfsph dam break, density solve alone / with the divergence solve: "
        "mean compression %.3g / %.3g %%, largest %.3g / %.3g %%, iterations %.2f / "
        "%.2f + %.2f\n",
        100 * alone.mean_compression, 100 * both.mean_compression, 100 * alone.max_compression,
        100 * both.max_compression, alone.density_iterations, both.density_iterations,
        both.divergence_iterations);
}

TEST(Sph, IdenticalFluidsSideBySideBreakAsOneWithDfsph) {
    // The dam break's block as two fluids of the same water, one behind the other: the back
    // one pushes the front one all the way, so the collision model and the density solve
    // meet at every step. The fluids must move as the single block does, with steps as long.
    // Before the solve saw the other fluid (each fluid's interface a free surface the
    // projection alone kept apart), the same case in db64k reached 100 % compression and
    // microsecond steps within 0.3 s.
    const DamBreak one = dfsph_dam_break(true), two = dfsph_dam_break(true, 2);
    std::printf(
        "[ info ] one fluid / two: %ld / %ld steps, fastest %.2f / %.2f m/s, mean compression "
        "%.3g / %.3g %%, largest %.3g / %.3g %%, centroids %.2f mm apart, %.2f %% inside\n",
        one.steps, two.steps, one.fastest, two.fastest, 100 * one.mean_compression,
        100 * two.mean_compression, 100 * one.max_compression, 100 * two.max_compression,
        1e3 * (one.centroid - two.centroid).norm(), 100 * two.inside);
    EXPECT_LE(double(two.steps), 1.25 * double(one.steps));
    // (The fastest particle of one fluid fell from 3.46 to 2.77 m/s when the walls' pressure
    // was counted once; the two fluids' stayed at 3.05-3.49 m/s, thrown at their interface.)
    EXPECT_LT(two.fastest, 1.3 * one.fastest);
    EXPECT_LT(two.mean_compression, 2e-3);
    EXPECT_LT((one.centroid - two.centroid).norm(), 0.005);  // half a spacing
    EXPECT_LE(two.inside, 0.005);
}

/// Least squares Z = intercept + slope T.
struct Line {
    double slope = 0, intercept = 0;
    double time_at(double z) const { return (z - intercept) / slope; }
};
Line fit_line(const std::vector<std::pair<double, double>>& points) {
    double t = 0, z = 0;
    for (const auto& [ti, zi] : points) t += ti, z += zi;
    t /= double(points.size()), z /= double(points.size());
    double tz = 0, tt = 0;
    for (const auto& [ti, zi] : points) tz += (ti - t) * (zi - z), tt += (ti - t) * (ti - t);
    Line line;
    line.slope = tz / tt;
    line.intercept = z - line.slope * t;
    return line;
}

TEST(Sph, ADamBreakSurgeRunsAsInMartinAndMoyce) {
    // Martin & Moyce 1952 (Fig. 3, n^2 = 2): a column a wide and 2a high collapses along a
    // dry floor; front Z = x / a against T = t sqrt(2 g / a). Here a = 0.1 m, 20 particles
    // across a, free-slip walls, water's viscosity, a tank 10a long and 0.04 m deep, dfsph
    // with both solves. Their run-out (T from 2 to 5.7) lies on a line with an RMS scatter
    // of 0.10 in T (0.21 at worst: their point at T = 4.03). Tolerances:
    // - the run-out speed, a clean measurement: within 10 % of the line's slope;
    // - the time the front reaches mid-run-out (Z = 5): at most 0.45 ahead of the line
    //   (their clock started as the gate began to rise, which took a part of the first
    //   T ~ 1; tide's MAC solver, another discretisation of the same inviscid collapse,
    //   leads by 0.25 too: that and twice the scatter's RMS), and not behind it by more
    //   than twice the scatter;
    // - no particle outruns Ritter's inviscid front, 2 sqrt(2 g a) (dZ/dT = 2);
    // - every particle stays within 1.5 times the peak tolerance (0.6 %) of its rest
    //   density: the solve checks its linear prediction at the predicted positions (0.83 %
    //   before it did).
    const Real a = 0.1, g = 9.81;
    SceneContext context;
    context.domain = {Vec3::Zero(), Vec3(10 * a, 3 * a, Real(0.04))};
    context.gravity = Vec3(0, -g, 0);
    Region column;
    column.min = Vec3::Zero();
    column.max = Vec3(a, 2 * a, Real(0.04));
    SphParams p;
    p.spacing = a / 20;
    p.support = 2;
    p.pressure = PressureSolver::dfsph;
    p.divergence_solve = true;
    p.fluids = {fluid("water", column)};
    p.fluids[0].viscosity = 0.001;
    SphMao2006 sph(p, context);
    SphMao2006::State s;
    sph.init(s);
    const double scale = std::sqrt(2 * g / a), ritter = 2 * std::sqrt(2 * g * a);
    // The front: the foremost particle of the body within a/2 of the floor (a gap over
    // 0.2 a ends the body), as in the reference measurements.
    auto front = [&] {
        std::vector<double> xs;
        for (const Vec3& x : s.x)
            if (x.y() < a / 2) xs.push_back(double(x.x()));
        std::sort(xs.begin(), xs.end());
        double body = xs.front();
        for (std::size_t i = 1; i < xs.size() && xs[i] - xs[i - 1] <= 0.2 * a; ++i) body = xs[i];
        return body / a;
    };
    const std::vector<std::pair<double, double>> measured = {
        {1.997, 2.292}, {2.547, 2.995}, {3.345, 4.134}, {4.034, 4.944},
        {4.418, 5.881}, {5.091, 6.980}, {5.685, 7.945}};
    std::vector<std::pair<double, double>> run_out;  // (T, Z) over the same Z
    double fastest = 0, worst = 0;
    while (s.time * scale < 6) {
        sph.step(s, std::min(sph.max_stable_dt(s), Real(0.005)));
        worst = std::max(worst, sph.max_compression());
        for (const Vec3& v : s.v) fastest = std::max(fastest, double(v.head<2>().norm()));
        const double z = front();
        if (z >= measured.front().second && z <= measured.back().second)
            run_out.emplace_back(double(s.time) * scale, z);
    }
    const Line theirs = fit_line(measured), ours = fit_line(run_out);
    const double lead = theirs.time_at(5) - ours.time_at(5);
    EXPECT_NEAR(ours.slope / theirs.slope, 1, 0.1);
    EXPECT_LE(lead, 0.45);
    EXPECT_GE(lead, -0.2);
    EXPECT_LT(fastest, ritter);
    EXPECT_LE(worst, 1.5 * double(p.peak_density_tolerance));
    std::printf(
        "[ info ] dam break: the front leads Martin & Moyce by %.2f in T at Z = 5; run-out "
        "dZ/dT %.2f (theirs %.2f); fastest particle %.2f of Ritter's front; largest "
        "compression %.2f %%\n",
        lead, ours.slope, theirs.slope, fastest / ritter, 100 * worst);
}

/// Martin & Moyce's column (a = 0.1 m wide, 2a high, 20 particles across a) against the
/// box's left wall, floor and both side walls, stepped for 2 ms: the largest compression and
/// the fastest particle. `tank`: obstacles besides the box's faces.
std::pair<double, double> corner_column_start(PressureSolver solver, const ObstacleSet* tank) {
    SceneContext context;
    const Real a = 0.1;
    context.domain = {Vec3::Zero(), Vec3(10 * a, 3 * a, 0.04)};
    context.obstacles = tank;
    SphParams p;
    p.spacing = a / 20;
    p.support = 2;
    p.pressure = solver;
    SphFluid water;
    water.viscosity = 0.001;
    Region column;
    column.min = Vec3::Zero();
    column.max = Vec3(a, 2 * a, 0.04);
    water.regions = {column};
    p.fluids = {water};
    SphMao2006 sph(p, context);
    SphMao2006::State s;
    sph.init(s);
    double worst = 0;
    while (s.time < 0.002) {
        sph.step(s, std::min(sph.max_stable_dt(s), Real(0.0005)));
        worst = std::max(worst, sph.max_compression());
    }
    double fastest = 0;
    for (const Vec3& v : s.v) fastest = std::max(fastest, double(v.norm()));
    std::printf(
        "[ info ] %s%s: largest compression %.2g %%, fastest particle %.3g m/s after 2 ms "
        "(free fall: %.3g m/s)\n",
        solver == PressureSolver::eos ? "eos" : "dfsph", tank ? " with obstacles" : "", 100 * worst,
        fastest, 9.81 * 0.002);
    return {worst, fastest};
}

TEST(Sph, ALatticeInACornerOfTheBoxStartsAtRest) {
    // The column's edges and corners lie on two and three faces. Each site of the lattice
    // continued beyond them counts once, so the start is at rest density everywhere; summing
    // the faces' half-space tables counted the sites beyond an edge twice, and the corner
    // particles read 5.6 % compressed and shot out at 1.4 m/s within the first millisecond,
    // which put the surge front ahead from the start.
    for (PressureSolver solver : {PressureSolver::eos, PressureSolver::dfsph}) {
        const auto [worst, fastest] = corner_column_start(solver, nullptr);
        // Below the column's hydrostatic compression rho g 2a / c0^2 = 0.5 % (eos), which the
        // first milliseconds only begin to build.
        EXPECT_LT(worst, 5e-3);
        EXPECT_LT(fastest, 2 * 9.81 * 0.002);  // no faster than twice what gravity alone gives
    }
}

TEST(Sph, ATankAsLargeAsTheBoxIsTheBoxsWallsCountedOnce) {
    // The same column in a tank whose inner walls are the box's faces, as a scene draws its
    // pool. Counted by both, the walls doubled the corner's density: under dfsph the first
    // step threw the corner particles out faster than any flow.
    ObstacleSet tank;
    tank.add(std::make_unique<BoxContainerObstacle>("tank", Vec3::Zero(), Vec3(1, 0.3, 0.04),
                                                    Real(0.02), /*open_top=*/true));
    for (PressureSolver solver : {PressureSolver::eos, PressureSolver::dfsph}) {
        const auto [worst, fastest] = corner_column_start(solver, &tank);
        EXPECT_LT(worst, 5e-3);
        EXPECT_LT(fastest, 2 * 9.81 * 0.002);
    }
}

TEST(Sph, ALatticeUnderAnObstaclesEdgeStartsAtRest) {
    // The same column touching a lid that covers its right half: the particles under the
    // lid's edge and beside it see the lid's continued lattice, which ends at the edge. A
    // plane through the nearest surface point (its half-space tables) read them compressed
    // as if the lid went on past its edge, and threw them out of a piston's slot at 14 m/s.
    ObstacleSet lid;
    lid.add(std::make_unique<BoxObstacle>("lid", Vec3(0.05, 0.2, -1), Vec3(0.3, 0.4, 1)));
    for (PressureSolver solver : {PressureSolver::eos, PressureSolver::dfsph}) {
        const auto [worst, fastest] = corner_column_start(solver, &lid);
        EXPECT_LT(worst, 5e-3);
        EXPECT_LT(fastest, 2 * 9.81 * 0.002);
    }
}

TEST(Sph, DfsphStepsAlikeOnOneThreadAndOnAll) {
    // Where the density pass keeps each particle's neighbour list depends on how the threads
    // share the particles; the sums over the lists, and so the steps, must not.
    auto run = [](int threads) {
        ThreadLimit limit(threads);
        SphMao2006 sph = dfsph_dam_break_solver(true);
        SphMao2006::State s;
        sph.init(s);
        for (int k = 0; k < 60; ++k) sph.step(s, std::min(sph.max_stable_dt(s), Real(2e-3)));
        return s;
    };
    const SphMao2006::State one = run(1), all = run(0);
    EXPECT_EQ(one.x, all.x);
    EXPECT_EQ(one.v, all.v);
    EXPECT_EQ(one.stiffness, all.stiffness);
}

}  // namespace
}  // namespace tide::solvers
