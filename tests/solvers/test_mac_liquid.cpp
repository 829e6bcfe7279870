// MAC liquid (Genevaux et al. 2003) validation: a divergence-free projection, hydrostatic
// rest (PHYSICS T1), PCG against a direct solve, volume conservation of a dam break (T13),
// exact resume from a checkpoint, strict parameters and thread-count independence.
#include <gtest/gtest.h>

#include <Eigen/SparseCholesky>
#include <random>
#include <sstream>

#include "core/parallel.h"
#include "core/timer.h"
#include "solvers/mac_liquid/mac_liquid.h"

namespace tide::solvers {
namespace {

/// Round-off of the build's Real: exact-arithmetic checks allow a few ulps per operation.
constexpr double kEps = std::numeric_limits<Real>::epsilon();
/// The solver never asks PCG for less than 20 ulps (see project_pressure).
double effective_tolerance(double tol) { return std::max(tol, 20 * kEps); }

/// A closed tank whose inner box is the simulation domain.
struct Tank {
    ObstacleSet obstacles;
    SceneContext context;
    Tank(Vec3 size, bool with_sphere = false) {
        obstacles.add(
            std::make_unique<BoxContainerObstacle>("tank", Vec3::Zero(), size, Real(0.02), false));
        if (with_sphere)
            obstacles.add(std::make_unique<SphereObstacle>(
                "ball", Vec3(size.x() / 2, size.y() * Real(0.3), size.z() / 2),
                Real(0.25) * size.y()));
        context.domain = {Vec3::Zero(), size};
        context.obstacles = &obstacles;
    }
};

Region box(Vec3 min, Vec3 max, Vec3 v = Vec3::Zero()) {
    Region s;
    s.shape = "box";
    s.min = min;
    s.max = max;
    s.velocity = v;
    return s;
}

MacLiquidParams params(Real h, std::vector<Region> liquid) {
    MacLiquidParams p;
    p.cell_size = h;
    p.liquid = std::move(liquid);
    return p;
}

/// A dam break: a column in the -x corner of a 0.8 x 0.4 x 0.2 m tank.
MacLiquidParams dam_break_params(Real h) {
    return params(h, {box(Vec3::Zero(), Vec3(0.2, 0.3, 0.2))});
}
const Vec3 kDamTank(0.8, 0.4, 0.2);

int fluid_cells(const MacLiquid::State& s) {
    int n = 0;
    for (auto l : s.labels) n += l == MacLiquid::kFluid;
    return n;
}

double max_face_speed(const MacGrid& g) {
    double m = 0;
    for (int a = 0; a < 3; ++a)
        for (Real v : g.face(a).values()) m = std::max(m, double(std::abs(v)));
    return m;
}

double max_fluid_divergence(const MacLiquid::State& s) {
    const Vec3i n = s.grid.cells();
    double m = 0;
    for (int k = 0; k < n.z(); ++k)
        for (int j = 0; j < n.y(); ++j)
            for (int i = 0; i < n.x(); ++i)
                if (s.labels[(std::size_t(k) * n.y() + j) * n.x() + i] == MacLiquid::kFluid)
                    m = std::max(m, double(std::abs(s.grid.divergence(i, j, k))));
    return m;
}

void expect_identical(const MacLiquid::State& a, const MacLiquid::State& b) {
    EXPECT_EQ(a.time, b.time);
    for (int axis = 0; axis < 3; ++axis)
        EXPECT_EQ(a.grid.face(axis).values(), b.grid.face(axis).values()) << "axis " << axis;
    EXPECT_EQ(a.labels, b.labels);
    EXPECT_EQ(a.pressure, b.pressure);
    EXPECT_EQ(a.markers.position, b.markers.position);
    EXPECT_EQ(a.markers.vector("v"), b.markers.vector("v"));
    EXPECT_EQ(a.markers.scalar("phase"), b.markers.scalar("phase"));
}

TEST(MacLiquid, ProjectionMakesEveryLiquidCellDivergenceFree) {
    // A falling, sideways-moving block over a sphere: moving free surface, tank walls and a
    // curved obstacle's solid faces all meet the projection.
    Tank tank(Vec3(0.4, 0.4, 0.4), true);
    MacLiquidParams p =
        params(0.025, {box(Vec3(0.05, 0.2, 0.05), Vec3(0.3, 0.35, 0.3), Vec3(0.5, -0.5, 0.2))});
    p.volume_relaxation_time = 0;  // its divergence targets are tested on their own
    MacLiquid solver(p, tank.context);
    MacLiquid::State s;
    solver.init(s);
    const double h = p.cell_size, tol = effective_tolerance(p.pcg_tolerance);
    double worst = 0;
    for (int step = 0; step < 15; ++step) {
        const Real dt = solver.max_stable_dt(s);
        solver.label_cells(s);
        solver.advect_velocity(s, dt);
        solver.add_forces(s, dt);
        solver.enforce_solid_faces(s);
        const double before = max_fluid_divergence(s);
        solver.project_pressure(s, dt);
        const double after = max_fluid_divergence(s), umax = max_face_speed(s.grid);
        ASSERT_TRUE(solver.last_pcg().converged) << "step " << step;
        // div after projection is minus the PCG residual, plus round-off: of the update and,
        // in float, the drift of CG's recursive residual from the true one.
        EXPECT_LE(after, tol * before + 1000 * kEps * umax / h) << "step " << step;
        worst = std::max(worst, after * h / umax);
        solver.extrapolate_velocity(s);
        // Extrapolation touches only faces away from the liquid.
        EXPECT_EQ(max_fluid_divergence(s), after);
        solver.advect_markers(s, dt);
        s.time += dt;
    }
    EXPECT_LT(worst, 20 * tol + 1000 * kEps);
    std::printf("[ info ] max |div| h / |u|max after projection: %.3g\n", worst);
}

TEST(MacLiquid, HydrostaticTankStaysAtRest) {
    // PHYSICS T1: a tank half full at rest. The ghost-fluid surface of a column that fills
    // whole cells lies on the face above the top cells, so rho g (H - y_c) is exact.
    const Real h = 0.05;
    Tank tank(Vec3(0.4, 0.6, 0.4));
    MacLiquidParams p = params(h, {box(Vec3::Zero(), Vec3(0.4, 0.3, 0.4))});
    p.pcg_tolerance = 1e-10;
    MacLiquid solver(p, tank.context);
    MacLiquid::State s;
    solver.init(s);
    const auto x0 = s.markers.position;
    int steps = 0;
    while (s.time < 1) {
        solver.step(s, std::min(solver.max_stable_dt(s), Real(1) / 60));
        ++steps;
    }
    const double g = 9.81, tol = effective_tolerance(p.pcg_tolerance);
    // Each step's velocity error is about the solve's residual, tol * (g dt / h) * h.
    const double u_bound = 50 * tol * g;
    EXPECT_LT(max_face_speed(s.grid), u_bound);
    double drift = 0;
    for (std::size_t m = 0; m < x0.size(); ++m)
        drift = std::max(drift, double((s.markers.position[m] - x0[m]).norm()));
    EXPECT_LT(drift, 0.05 * h);
    // Pressure: 6 liquid layers, the surface at y = H = 0.3 m.
    const double H = 0.3, rho = p.density;
    double perr = 0;
    const Vec3i n = s.grid.cells();
    for (int k = 0; k < n.z(); ++k)
        for (int j = 0; j < 6; ++j)
            for (int i = 0; i < n.x(); ++i) {
                const double y_c = (j + 0.5) * h;
                const double pc = s.pressure[(std::size_t(k) * n.y() + j) * n.x() + i];
                perr = std::max(perr, std::abs(pc - rho * g * (H - y_c)));
            }
    EXPECT_LT(perr, std::max(1e-6, 1e4 * kEps) * rho * g * H);
    std::printf(
        "[ info ] hydrostatic after %d steps: |u|max %.3g m/s, marker drift %.3g h, "
        "pressure error %.3g Pa\n",
        steps, max_face_speed(s.grid), drift / h, perr);
}

TEST(MacLiquid, PcgAgreesWithADirectSolve) {
    // A liquid slab with holes of solid and a free surface, random face velocities.
    Tank tank(Vec3(0.32, 0.28, 0.24));
    MacLiquidParams p = params(0.04, {box(Vec3::Zero(), Vec3(0.32, 0.2, 0.24))});
    MacLiquid solver(p, tank.context);
    MacLiquid::State s;
    solver.init(s);
    solver.label_cells(s);
    std::mt19937 rng(7);
    std::uniform_real_distribution<Real> uni(-1, 1);
    for (std::size_t c = 0; c < s.labels.size(); ++c)
        if (s.labels[c] == MacLiquid::kFluid && rng() % 7 == 0) s.labels[c] = MacLiquid::kSolid;
    for (int a = 0; a < 3; ++a)
        for (Real& v : s.grid.face(a).values()) v = uni(rng);
    const Real dt = 0.01;
    PoissonSystem A;
    std::vector<Real> b;
    solver.build_pressure_system(s, dt, A, b);
    ASSERT_GT(A.rows.size(), 100u);

    // The same matrix in Eigen, assembled from the stored couplings.
    const int n = int(A.rows.size());
    std::vector<int> row_of(A.cells(), -1);
    for (int r = 0; r < n; ++r) row_of[A.rows[std::size_t(r)]] = r;
    std::vector<Eigen::Triplet<double>> triplets;
    const std::size_t strides[3] = {1, std::size_t(A.dims.x()),
                                    std::size_t(A.dims.x()) * std::size_t(A.dims.y())};
    const std::vector<Real>* plus[3] = {&A.plus_x, &A.plus_y, &A.plus_z};
    Eigen::VectorXd rhs(n);
    for (int r = 0; r < n; ++r) {
        const std::size_t c = A.rows[std::size_t(r)];
        rhs[r] = b[c];
        triplets.emplace_back(r, r, A.diag[c]);
        for (int a = 0; a < 3; ++a) {
            const Real coupling = (*plus[a])[c];
            if (coupling == 0) continue;
            ASSERT_GE(row_of[c + strides[a]], 0);
            triplets.emplace_back(r, row_of[c + strides[a]], coupling);
            triplets.emplace_back(row_of[c + strides[a]], r, coupling);
        }
    }
    Eigen::SparseMatrix<double> M(n, n);
    M.setFromTriplets(triplets.begin(), triplets.end());
    Eigen::SimplicialLDLT<Eigen::SparseMatrix<double>> direct(M);
    ASSERT_EQ(direct.info(), Eigen::Success);
    const Eigen::VectorXd reference = direct.solve(rhs);

    // The matrix-free product equals the assembled one.
    std::vector<Real> x(A.cells(), 0), y;
    for (int r = 0; r < n; ++r) x[A.rows[std::size_t(r)]] = uni(rng);
    A.apply(x, y);
    Eigen::VectorXd xe(n);
    for (int r = 0; r < n; ++r) xe[r] = x[A.rows[std::size_t(r)]];
    const Eigen::VectorXd ye = M * xe;
    for (int r = 0; r < n; ++r)
        EXPECT_NEAR(y[A.rows[std::size_t(r)]], ye[r], 20 * kEps * ye.cwiseAbs().maxCoeff());

    const double tol = effective_tolerance(1e-10);
    std::vector<Real> pressure;
    PcgStats stats = solve_pcg(A, b, pressure, Real(tol), 1000);
    EXPECT_TRUE(stats.converged);
    EXPECT_LT(stats.iterations, n);
    double err = 0;
    for (int r = 0; r < n; ++r)
        err = std::max(err, std::abs(pressure[A.rows[std::size_t(r)]] - reference[r]));
    // Error <= cond(A) * relative residual; cond(A) of this small grid is below 1e3.
    EXPECT_LT(err, 1e3 * tol * reference.cwiseAbs().maxCoeff());
    std::printf("[ info ] PCG vs LDLT: %d unknowns, %d iterations, max rel. error %.3g\n", n,
                stats.iterations, err / reference.cwiseAbs().maxCoeff());
}

TEST(MacLiquid, DamBreakConservesMarkersAndLiquidVolume) {
    // PHYSICS T13. Without reseeding the marker count is exact. The filled volume (sum of
    // min(1, markers / markers_per_cell) h^3) is what the markers stand for: it drops where
    // markers bunch, which the volume correction counters. The FLUID-cell volume counts every
    // cell the surface crosses as full, so it grows when the column (cell-aligned at t = 0)
    // spreads into a thin, wavy layer, by about h/2 times the surface area: 25-30 % for this
    // coarse grid (8 x 12 x 8 column cells).
    Tank tank(kDamTank);
    tank.context.gravity = Vec3(0, -9.81, 0);
    MacLiquidParams p = dam_break_params(0.025);
    p.reseed = false;
    MacLiquid solver(p, tank.context);
    MacLiquid::State s;
    solver.init(s);
    solver.label_cells(s);
    const std::size_t markers = s.markers.size();
    const int cells0 = fluid_cells(s);
    ASSERT_EQ(cells0, 8 * 12 * 8);
    EXPECT_EQ(markers, std::size_t(cells0) * 8);
    const double v0 = 0.2 * 0.3 * 0.2;
    EXPECT_NEAR(solver.liquid_volume(s), v0, 1e-9);
    int steps = 0;
    double lowest = 1, highest = 1, fill_lowest = 1, fill_highest = 1;
    long iterations = 0;
    Timer timer;
    while (s.time < 1) {
        solver.step(s, solver.max_stable_dt(s));
        ++steps;
        iterations += solver.last_pcg().iterations;
        EXPECT_TRUE(solver.last_pcg().converged) << "step " << steps;
        solver.label_cells(s);
        const double ratio = double(fluid_cells(s)) / cells0;
        lowest = std::min(lowest, ratio);
        highest = std::max(highest, ratio);
        const double fill = double(solver.liquid_volume(s)) / v0;
        fill_lowest = std::min(fill_lowest, fill);
        fill_highest = std::max(fill_highest, fill);
    }
    const double seconds = timer.seconds();
    EXPECT_EQ(s.markers.size(), markers);
    EXPECT_GT(fill_lowest, 0.9);
    EXPECT_LT(fill_highest, 1.0 + 1e-9);
    EXPECT_GT(lowest, 0.95);
    EXPECT_LT(highest, 1.35);
    // The column must have collapsed and spread along the floor to the far wall.
    double x_max = 0;
    for (const Vec3& x : s.markers.position) x_max = std::max(x_max, double(x.x()));
    EXPECT_GT(x_max, 0.7);
    std::printf(
        "[ info ] dam break: %d steps, FLUID volume / V0 in [%.3f, %.3f], filled volume / V0 "
        "in [%.3f, %.3f], %.3g cell-steps/s, %.1f PCG iterations per step\n",
        steps, lowest, highest, fill_lowest, fill_highest,
        double(s.grid.cell_count()) * steps / seconds, double(iterations) / steps);
}

TEST(MacLiquid, ResumeFromACheckpointIsBitIdentical) {
    Tank tank(kDamTank);
    MacLiquidParams p = dam_break_params(0.04);
    MacLiquid a(p, tank.context), b(p, tank.context);
    MacLiquid::State sa, sb;
    a.init(sa);
    for (int i = 0; i < 15; ++i) a.step(sa, a.max_stable_dt(sa));
    std::stringstream checkpoint;
    a.save(sa, checkpoint);
    for (int i = 0; i < 15; ++i) a.step(sa, a.max_stable_dt(sa));
    sb = b.load(checkpoint);
    for (int i = 0; i < 15; ++i) b.step(sb, b.max_stable_dt(sb));
    expect_identical(sa, sb);
}

TEST(MacLiquid, OneAndTwoThreadsGiveIdenticalResults) {
    Tank tank(kDamTank);
    MacLiquidParams p = dam_break_params(0.025);
    auto run = [&](int threads) {
        ThreadLimit limit(threads);
        MacLiquid solver(p, tank.context);
        MacLiquid::State s;
        solver.init(s);
        for (int i = 0; i < 20; ++i) solver.step(s, solver.max_stable_dt(s));
        return s;
    };
    const MacLiquid::State one = run(1), two = run(2);
    expect_identical(one, two);
}

TEST(MacLiquid, ReadParamsIsStrict) {
    Json doc = Json::parse(
        R"({"cell_size": 0.02, "liquid": [{"shape": "sphere", "center": [0,0,0], "radus": 1}]})");
    JsonReader r(doc, "s.json", "/simulate");
    try {
        MacLiquid::read_params(r);
        FAIL() << "no error";
    } catch (const ConfigError& e) {
        EXPECT_NE(std::string(e.what()).find("/simulate/liquid/0/radus"), std::string::npos)
            << e.what();
    }
    Tank tank(kDamTank);
    Json top = Json::parse(R"({"solver": "mac_liquid_genevaux2003", "cell_sise": 0.02,
        "liquid": [{"shape": "box", "min": [0,0,0], "max": [0.1,0.1,0.1]}]})");
    JsonReader rt(top, "s.json", "/simulate");
    try {
        make_simulation(rt, tank.context);
        FAIL() << "no error";
    } catch (const ConfigError& e) {
        EXPECT_NE(std::string(e.what()).find("/simulate/cell_sise"), std::string::npos) << e.what();
    }
    Json cube = Json::parse(R"({"markers_per_cell": 9,
        "liquid": [{"shape": "box", "min": [0,0,0], "max": [0.1,0.1,0.1]}]})");
    JsonReader rc(cube, "s.json", "/simulate");
    EXPECT_THROW(MacLiquid::read_params(rc), ConfigError);
    Json empty = Json::object();
    JsonReader re(empty, "s.json", "/simulate");
    EXPECT_THROW(MacLiquid::read_params(re), ConfigError);
}

TEST(MacLiquid, FrameHasVelocityPhaseAndRadius) {
    Tank tank(kDamTank);
    MacLiquid solver(dam_break_params(0.04), tank.context);
    MacLiquid::State s;
    solver.init(s);
    const ParticleSet f = solver.frame(s);
    ASSERT_EQ(f.size(), s.markers.size());
    EXPECT_TRUE(f.has_vector("v"));
    EXPECT_TRUE(f.has_scalar("phase"));
    ASSERT_TRUE(f.has_scalar("radius"));
    EXPECT_NEAR(f.scalar("radius")[0], 0.04 / 2 / 2, 10 * kEps);
    EXPECT_EQ(solver.phase_names(), std::vector<std::string>{"liquid"});
}

TEST(MacLiquid, NonFiniteVelocityIsANumericalErrorNamingTheFace) {
    Tank tank(kDamTank);
    MacLiquid solver(dam_break_params(0.04), tank.context);
    MacLiquid::State s;
    solver.init(s);
    solver.external_acceleration().face(1)(2, 3, 2) = std::numeric_limits<Real>::quiet_NaN();
    try {
        solver.step(s, 0.01);
        FAIL() << "no error";
    } catch (const NumericalError& e) {
        const std::string what = e.what();
        EXPECT_TRUE(what.find("face (2, 3, 2)") != std::string::npos ||
                    what.find("cell (") != std::string::npos)
            << what;
    }
}

}  // namespace
}  // namespace tide::solvers
