// MAC liquid (Genevaux et al. 2003) validation: a divergence-free projection, hydrostatic
// rest (PHYSICS T1), PCG against a direct solve, volume conservation of a dam break (T13),
// exact resume from a checkpoint, strict parameters and thread-count independence.
#include <gtest/gtest.h>
#include <unistd.h>

#include <Eigen/SparseCholesky>
#include <filesystem>
#include <fstream>
#include <numbers>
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

/// An open box of space without gravity: the grid box's walls only.
SceneContext weightless(Vec3 size) {
    SceneContext c;
    c.domain = {Vec3::Zero(), size};
    c.gravity = Vec3::Zero();
    return c;
}

/// Sets every face of axis a to f(position of the face).
template <class F>
void fill_faces(MacGrid& g, int a, F&& f) {
    ScalarGrid<Real>& face = g.face(a);
    for (int k = 0; k < face.dims().z(); ++k)
        for (int j = 0; j < face.dims().y(); ++j)
            for (int i = 0; i < face.dims().x(); ++i) face(i, j, k) = f(face.position(i, j, k));
}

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

/// The largest |div u| (as the projection measures it: walls cut cells) over the FLUID cells
/// the projection holds to zero: all of them, or (skip_released) all but those it freed from
/// a wall pulling them.
double max_fluid_divergence(const MacLiquid::State& s, const MacLiquid& solver,
                            bool skip_released = true) {
    const Vec3i n = s.grid.cells();
    const auto& freed = solver.released_cells();
    double m = 0;
    for (int k = 0; k < n.z(); ++k)
        for (int j = 0; j < n.y(); ++j)
            for (int i = 0; i < n.x(); ++i) {
                const std::size_t c = (std::size_t(k) * n.y() + j) * n.x() + i;
                const bool released = skip_released && !freed.empty() && freed[c];
                if (s.labels[c] == MacLiquid::kFluid && !released)
                    m = std::max(m, double(std::abs(solver.divergence(s, i, j, k))));
            }
    return m;
}

void expect_identical(const MacLiquid::State& a, const MacLiquid::State& b) {
    EXPECT_EQ(a.time, b.time);
    for (int axis = 0; axis < 3; ++axis)
        EXPECT_EQ(a.grid.face(axis).values(), b.grid.face(axis).values()) << "axis " << axis;
    EXPECT_EQ(a.labels, b.labels);
    EXPECT_EQ(a.pressure, b.pressure);
    EXPECT_EQ(a.markers.position, b.markers.position);
    EXPECT_EQ(a.markers.scalar("phase"), b.markers.scalar("phase"));
}

TEST(MacLiquid, ProjectionMakesEveryLiquidCellDivergenceFree) {
    // A falling, sideways-moving block over a sphere: moving free surface, tank walls and a
    // curved obstacle's solid faces all meet the projection.
    Tank tank(Vec3(0.4, 0.4, 0.4), true);
    MacLiquidParams p =
        params(0.025, {box(Vec3(0.05, 0.2, 0.05), Vec3(0.3, 0.35, 0.3), Vec3(0.5, -0.5, 0.2))});
    p.reseed = false;  // it adds and removes markers: tested on its own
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
        const double before = max_fluid_divergence(s, solver, false);
        solver.project_pressure(s, dt);
        const double after = max_fluid_divergence(s, solver), umax = max_face_speed(s.grid);
        ASSERT_TRUE(solver.last_pcg().converged) << "step " << step;
        // div after projection is minus the PCG residual, plus round-off: of the update and,
        // in float, the drift of CG's recursive residual from the true one.
        EXPECT_LE(after, tol * before + 1000 * kEps * umax / h) << "step " << step;
        worst = std::max(worst, after * h / umax);
        solver.extrapolate_velocity(s);
        // Extrapolation touches only faces away from the liquid.
        EXPECT_EQ(max_fluid_divergence(s, solver), after);
        solver.advect_markers(s, dt);
        s.time += dt;
    }
    EXPECT_LT(worst, 20 * tol + 1000 * kEps);
    std::printf("[ info ] max |div| h / |u|max after projection: %.3g\n", worst);
}

TEST(MacLiquid, APistonDrivesTheLiquidWithoutLosingIt) {
    // A moving obstacle: a piston across the whole tank pushed 0.3 m at 0.15 m/s into a
    // 20 cm deep liquid. Its cells and faces follow it, the faces carry its velocity into the
    // projection, which stays divergence-free; the liquid it pushes keeps its volume within
    // the 3 % the dam break and the slosh hold, and no marker is left more than half a cell
    // inside it.
    Tank tank(Vec3(1, 0.6, 0.4));
    tank.obstacles.add(std::make_unique<MovingObstacle>(
        std::make_unique<BoxObstacle>("piston", Vec3(0.1, -0.1, -0.1), Vec3(0.14, 0.7, 0.5)),
        Motion({{0, Vec3::Zero(), Vec3::Zero(), 1}, {2, Vec3(0.3, 0, 0), Vec3::Zero(), 1}},
               Motion::Interpolation::linear, Motion::Extrapolation::hold, Vec3::Zero())));
    MacLiquidParams p = params(0.02, {box(Vec3::Zero(), Vec3(1, 0.2, 0.4))});
    p.cfl = 2;
    MacLiquid solver(p, tank.context);
    MacLiquid::State s;
    solver.init(s);
    const double v0 = solver.liquid_volume(s), tol = effective_tolerance(p.pcg_tolerance);
    double worst_volume = 0, deepest = 0, worst_divergence = 0;
    while (s.time < 2) {
        tank.obstacles.set_time(s.time);
        const Real dt = std::min({solver.max_stable_dt(s), Real(0.02), Real(2) - s.time});
        solver.step(s, dt);
        worst_divergence = std::max(worst_divergence, max_fluid_divergence(s, solver) *
                                                          p.cell_size / max_face_speed(s.grid));
        worst_volume = std::max(worst_volume, std::abs(solver.liquid_volume(s) / v0 - 1));
        tank.obstacles.set_time(s.time);
        for (const Vec3& x : s.markers.position)
            deepest = std::max(deepest, double(-tank.obstacles[1].distance(x)));
    }
    std::printf(
        "[ info ] MAC piston: volume within %.2f %%, deepest marker inside %.2f cells, "
        "max |div| h / |u|max %.3g\n",
        100 * worst_volume, deepest / p.cell_size, worst_divergence);
    EXPECT_LT(worst_volume, 0.03);
    EXPECT_LT(deepest, 0.5 * p.cell_size);
    EXPECT_LT(worst_divergence, 20 * tol + 1000 * kEps);
}

TEST(MacLiquid, APistonPushedIntoAClosedBoxDrivesUATOutOfItsOutlet) {
    // A 0.4 x 0.4 x 0.1 m tank full of liquid to y = 0.2 m, closed on top by a piston that
    // spans it but for a 0.1 m slot along one wall: the outlet. The piston descends at
    // U = 0.04 m/s for 1 s, so the liquid risen above its starting face y = 0.2 (up the slot)
    // must be U A t, A = 0.3 x 0.1 m^2, the volume it swept. Measured twice: as the liquid
    // volume above y = 0.2 (the cells' fill, the solver's own measure), and as the flux of
    // the face velocities through the outlet plane integrated over the steps.
    const double U = 0.04, A = 0.3 * 0.1, t_end = 1.2, t_start = 0.2, h = 0.01;
    Tank tank(Vec3(0.4, 0.4, 0.1));
    tank.obstacles.add(std::make_unique<MovingObstacle>(
        std::make_unique<BoxObstacle>("piston", Vec3(-0.1, 0.2, -0.1), Vec3(0.3, 0.6, 0.2)),
        Motion({{Real(t_start), Vec3::Zero(), Vec3::Zero(), 1},
                {Real(t_end), Vec3(0, Real(-U * (t_end - t_start)), 0), Vec3::Zero(), 1}},
               Motion::Interpolation::linear, Motion::Extrapolation::hold, Vec3::Zero())));
    MacLiquidParams p = params(Real(h), {box(Vec3::Zero(), Vec3(0.4, 0.2, 0.1))});
    MacLiquid solver(p, tank.context);
    MacLiquid::State s;
    solver.init(s);
    const int outlet_face = 20;  // the y-faces at y = 0.2
    const Vec3i n = s.grid.cells();
    double flux = 0;  // through the outlet plane, within the slot [m^3]
    while (s.time < t_end - 1e-9) {
        tank.obstacles.set_time(s.time);
        const Real dt = std::min({solver.max_stable_dt(s), Real(0.01), Real(t_end) - s.time});
        solver.step(s, dt);
        for (int k = 0; k < n.z(); ++k)
            for (int i = 30; i < n.x(); ++i)
                flux += double(s.grid.face(1)(i, outlet_face, k)) * h * h * double(dt);
    }
    tank.obstacles.set_time(s.time);
    solver.label_cells(s);
    double above = 0;  // the liquid risen above y = 0.2 [m^3]
    for (int k = 0; k < n.z(); ++k)
        for (int j = outlet_face; j < n.y(); ++j)
            for (int i = 0; i < n.x(); ++i) {
                const std::size_t c = (std::size_t(k) * n.y() + j) * n.x() + i;
                above += std::min(1.0, s.counts[c] / double(p.markers_per_cell)) * h * h * h;
            }
    const double swept = U * A * (t_end - t_start);
    std::printf(
        "[ info ] MAC piston into a closed box: above the outlet %.4f of U A t, flux through "
        "it %.4f\n",
        above / swept, flux / swept);
    EXPECT_NEAR(above / swept, 1, 0.02);
    EXPECT_NEAR(flux / swept, 1, 0.02);
}

/// Liquid filling the upper half of a closed 0.4 x 0.4 x 0.2 m box, let go: the mean fall
/// speed after 0.1 s of the liquid that started a few cells below the lid (y < 0.3 then;
/// the rows next to the lid are slowed by its face, which stays at rest) [m/s].
double fall_speed_under_a_lid(bool separating) {
    Tank tank(Vec3(0.4, 0.4, 0.2));
    MacLiquidParams p = params(0.02, {box(Vec3(0, 0.2, 0), Vec3(0.4, 0.4, 0.2))});
    p.separating_walls = separating;
    MacLiquid solver(p, tank.context);
    MacLiquid::State s;
    solver.init(s);
    while (s.time < 0.1)
        solver.step(
            s, std::min({solver.max_stable_dt(s), Real(0.005), Real(0.1) - s.time + Real(1e-9)}));
    const ParticleSet frame = solver.frame(s);
    const auto& v = frame.vector("v");
    double sum = 0;
    int n = 0;
    for (std::size_t m = 0; m < frame.size(); ++m)
        if (frame.position[m].y() < 0.3) sum += double(v[m].y()), ++n;
    return -sum / n;
}

TEST(MacLiquid, LiquidUnderALidFallsAwayFromIt) {
    // Walls push but never pull. The liquid in the upper half of a closed box falls freely,
    // at g t, its top row freed from the lid; held by u.n = 0 both ways, the lid held it up
    // entirely (a splash stuck to a lid, liquid hung from a ceiling).
    const double g_t = 9.81 * 0.1;
    const double freed = fall_speed_under_a_lid(true), held = fall_speed_under_a_lid(false);
    std::printf("[ info ] under a lid after 0.1 s: falls at %.3f m/s (g t = %.3f), held: %.3f\n",
                freed, g_t, held);
    EXPECT_NEAR(freed, g_t, 0.05 * g_t);
    EXPECT_LT(held, 0.01 * g_t);
}

TEST(MacLiquid, StillWaterOnASlopeTiltedThirtyDegreesStaysStill) {
    // Water let go level in a box whose floor is a slab tilted 30 degrees (a staircase of
    // cells): it rests, its fastest marker below 1 % of sqrt(g h) over 1 s, with the walls
    // separating (hydrostatic pressure is never a pull) and without.
    for (bool separating : {true, false}) {
        ObstacleSet obstacles;
        obstacles.add(std::make_unique<BoxContainerObstacle>(
            "tank", Vec3::Zero(), Vec3(0.6, 0.5, 0.2), Real(0.02), false));
        Keyframe tilt;
        tilt.rotate_deg = Vec3(0, 0, 30);
        auto slab = std::make_unique<MovingObstacle>(
            std::make_unique<BoxObstacle>("slope", Vec3(-0.6, -0.4, -0.1), Vec3(1.2, 0, 0.3)),
            Motion({tilt}, Motion::Interpolation::linear, Motion::Extrapolation::hold,
                   Vec3(0.3, 0.05, 0.1)));
        slab->set_time(0);
        obstacles.add(std::move(slab));
        SceneContext context;
        context.domain = {Vec3::Zero(), Vec3(0.6, 0.5, 0.2)};
        context.obstacles = &obstacles;
        MacLiquidParams p = params(0.02, {box(Vec3::Zero(), Vec3(0.6, 0.3, 0.2))});
        p.separating_walls = separating;
        MacLiquid solver(p, context);
        MacLiquid::State s;
        solver.init(s);
        const double depth = 0.3 - (0.05 - 0.3 * std::tan(std::numbers::pi / 6));  // deepest
        double fastest = 0;
        while (s.time < 1) {
            solver.step(s, std::min(solver.max_stable_dt(s), Real(1) / 60));
            const ParticleSet frame = solver.frame(s);
            for (const Vec3& u : frame.vector("v")) fastest = std::max(fastest, double(u.norm()));
        }
        const double bound = 0.01 * std::sqrt(9.81 * depth);
        std::printf(
            "[ info ] still water on a 30 degree slope (%s walls): fastest marker %.3g "
            "m/s over 1 s (bound %.3g), %zu markers\n",
            separating ? "separating" : "holding", fastest, bound, s.markers.size());
        EXPECT_LT(fastest, bound);
    }
}

/// Free space inside a sphere or (axis z) a cylinder of radius R about `centre`, solid
/// outside: a bowl or a drum to hold liquid, curved walls every cell cuts differently.
class RoundContainer : public Obstacle {
  public:
    RoundContainer(Vec3 centre, Real radius, bool cylinder)
        : Obstacle("container"), centre_(centre), radius_(radius), cylinder_(cylinder) {}
    Real distance(const Vec3& p) const override {
        Vec3 r = p - centre_;
        if (cylinder_) r.z() = 0;
        return radius_ - r.norm();
    }
    Aabb bounds() const override {
        const Real inf = std::numeric_limits<Real>::infinity();
        return {Vec3::Constant(-inf), Vec3::Constant(inf)};
    }
    const char* type() const override { return "round_container"; }

  private:
    Vec3 centre_;
    Real radius_;
    bool cylinder_;
};

TEST(MacLiquid, FaceFractionsOfATiltedPlaneAreItsAreas) {
    // psi of a plane is linear, so each face's open fraction (marching squares over its four
    // triangles) is the exact area of the face above the plane (below a tenth: closed),
    // checked against a 200 x 200 midpoint count.
    ObstacleSet obstacles;
    const Vec3 point(0.2, 0.13, 0.2), normal = Vec3(0.4, 1, 0.25).normalized();
    obstacles.add(std::make_unique<PlaneObstacle>("floor", point, normal));
    SceneContext context;
    context.domain = {Vec3::Zero(), Vec3::Constant(0.4)};
    context.obstacles = &obstacles;
    const Real h = 0.04;
    MacLiquid solver(params(h, {box(Vec3(0, 0.2, 0), Vec3(0.4, 0.3, 0.4))}), context);
    constexpr int kSamples = 200;
    double worst = 0;
    int cut = 0;
    for (int a = 0; a < 3; ++a) {
        const int b = (a + 1) % 3, c = (a + 2) % 3;
        // (off the grid box's walls: where the plane meets them psi is the smaller of two
        // distances, not linear)
        for (int k = 1; k < 9; ++k)
            for (int j = 1; j < 9; ++j)
                for (int i = 1; i < 10; ++i) {
                    Vec3i face;
                    face[a] = i, face[b] = j, face[c] = k;
                    int open = 0;
                    for (int u = 0; u < kSamples; ++u)
                        for (int v = 0; v < kSamples; ++v) {
                            Vec3 x = h * face.cast<Real>();
                            x[b] += h * (u + Real(0.5)) / kSamples;
                            x[c] += h * (v + Real(0.5)) / kSamples;
                            open += (x - point).dot(normal) > 0;
                        }
                    double exact = double(open) / (kSamples * kSamples);
                    if (exact < 0.1) exact = 0;  // a sliver is closed
                    cut += exact > 0 && exact < 1;
                    worst = std::max(worst, std::abs(solver.open_fraction(a, face) - exact));
                }
    }
    std::printf("[ info ] tilted plane: %d faces cut, worst open fraction error %.2g\n", cut,
                worst);
    EXPECT_GT(cut, 50);
    EXPECT_LT(worst, 2.0 / kSamples);
}

TEST(MacLiquid, StillWaterInASphericalBowlStaysStill) {
    // A sphere half full of water at rest, its wall cut by every cell differently: the
    // fractional walls hold it still, the fastest marker below 1 % of sqrt(g R) over 1 s.
    const Real R = 0.2;
    ObstacleSet obstacles;
    obstacles.add(std::make_unique<RoundContainer>(Vec3::Constant(0.22), R, false));
    SceneContext context;
    context.domain = {Vec3::Zero(), Vec3::Constant(0.44)};
    context.obstacles = &obstacles;
    MacLiquid solver(params(0.02, {box(Vec3::Zero(), Vec3(0.44, 0.22, 0.44))}), context);
    MacLiquid::State s;
    solver.init(s);
    const double v0 = solver.liquid_volume(s);
    double fastest = 0;
    while (s.time < 1) {
        solver.step(s, std::min(solver.max_stable_dt(s), Real(1) / 60));
        const ParticleSet frame = solver.frame(s);
        double f = 0;
        Vec3 at;
        for (std::size_t m = 0; m < frame.size(); ++m)
            if (frame.vector("v")[m].norm() > f)
                f = frame.vector("v")[m].norm(), at = frame.position[m];
        for (const Vec3& u : frame.vector("v")) fastest = std::max(fastest, double(u.norm()));
    }
    const double bound = 0.01 * std::sqrt(9.81 * R);
    const double volume = solver.liquid_volume(s) / v0 - 1;
    std::printf(
        "[ info ] still water in a sphere: fastest marker %.3g m/s over 1 s (bound %.3g), "
        "volume %+.2f %%\n",
        fastest, bound, 100 * volume);
    EXPECT_LT(fastest, bound);
    EXPECT_LT(std::abs(volume), 0.03);
}

/// The kinetic energy left after `seconds` of a drum of liquid set spinning as a rigid body
/// at 2 rad/s about its axis round an air core of radius R/4, without gravity, free slip:
/// p = rho omega^2 (r^2 - r_core^2) / 2 holds it, and the exact solution keeps spinning.
double spin_energy_left(WallModel walls, Real seconds, Real h) {
    const Real R = 0.2, omega = 2;
    const Vec3 centre(0.22, 0.22, 0.02);
    ObstacleSet obstacles;
    obstacles.add(std::make_unique<RoundContainer>(centre, R, true));
    SceneContext context = weightless(Vec3(0.44, 0.44, 0.04));
    context.obstacles = &obstacles;
    MacLiquidParams p = params(h, {box(Vec3::Zero(), Vec3(0.44, 0.44, 0.04))});
    p.walls = walls;
    p.separating_walls = false;  // a full drum: no wall pulls, none is freed
    MacLiquid solver(p, context);
    MacLiquid::State s;
    solver.init(s);
    std::vector<std::uint8_t> outside_core(s.markers.size());
    for (std::size_t m = 0; m < outside_core.size(); ++m)
        outside_core[m] = (s.markers.position[m] - centre).head<2>().norm() > R / 4;
    s.markers.keep_if(outside_core);
    fill_faces(s.grid, 0, [&](const Vec3& x) { return -omega * (x.y() - centre.y()); });
    fill_faces(s.grid, 1, [&](const Vec3& x) { return omega * (x.x() - centre.x()); });
    fill_faces(s.grid, 2, [&](const Vec3&) { return Real(0); });
    solver.label_cells(s);
    solver.project_pressure(s, Real(1e-3));  // the field as the walls let it through
    solver.extrapolate_velocity(s);
    const double e0 = solver.stats(s)["kinetic_energy_j"].get<double>();
    while (s.time < seconds) solver.step(s, std::min(solver.max_stable_dt(s), Real(1) / 60));
    return solver.stats(s)["kinetic_energy_j"].get<double>() / e0;
}

TEST(MacLiquid, FractionalWallsKeepADrumOfLiquidSpinning) {
    // Rigid rotation in a round drum is a steady flow of the Euler equations. Against a
    // staircase of voxels it sheds energy into eddies at every step; along fractional walls
    // it slides, and mostly the advection's own dissipation remains. At R = 10 cells after
    // 1 s: 0.58 of the energy left against 0.32; at R = 20 cells 0.81 against 0.47.
    const double fractional = spin_energy_left(WallModel::fractional, 1, 0.02);
    const double voxel = spin_energy_left(WallModel::voxel, 1, 0.02);
    std::printf(
        "[ info ] spinning drum after 1 s: kinetic energy left %.3f fractional, %.3f voxel\n",
        fractional, voxel);
    EXPECT_GT(fractional, 0.55);
    EXPECT_GT(fractional, 1.6 * voxel);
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
    for (Preconditioner preconditioner : {Preconditioner::mic0, Preconditioner::multigrid}) {
        std::vector<Real> pressure;
        PcgWorkspace work;
        PcgStats stats = solve_pcg(A, b, pressure, Real(tol), 1000, work, preconditioner);
        EXPECT_TRUE(stats.converged);
        EXPECT_LT(stats.iterations, n);
        double err = 0;
        for (int r = 0; r < n; ++r)
            err = std::max(err, std::abs(pressure[A.rows[std::size_t(r)]] - reference[r]));
        // Error <= cond(A) * relative residual; cond(A) of this small grid is below 1e3.
        EXPECT_LT(err, 1e3 * tol * reference.cwiseAbs().maxCoeff());
        std::printf("[ info ] PCG (%s) vs LDLT: %d unknowns, %d iterations, max rel. error %.3g\n",
                    preconditioner == Preconditioner::mic0 ? "mic0" : "multigrid", n,
                    stats.iterations, err / reference.cwiseAbs().maxCoeff());
    }
}

/// The pressure system of a tank of `cells`^3 cells three quarters full, random face
/// velocities, a sphere inside cut by the fractional walls.
void random_pressure_system(int cells, PoissonSystem& A, std::vector<Real>& b) {
    Tank tank(Vec3::Constant(1), true);
    MacLiquidParams p = params(Real(1) / cells, {box(Vec3::Zero(), Vec3(1, 0.75, 1))});
    p.markers_per_cell = 1;
    MacLiquid solver(p, tank.context);
    MacLiquid::State s;
    solver.init(s);
    solver.label_cells(s);
    std::mt19937 rng(11);
    std::uniform_real_distribution<Real> uni(-1, 1);
    for (int a = 0; a < 3; ++a)
        for (Real& v : s.grid.face(a).values()) v = uni(rng);
    solver.build_pressure_system(s, Real(0.01), A, b);
}

TEST(MacLiquid, MultigridPreconditionerIsSymmetricAndItsIterationsHoldAsTheGridGrows) {
    // PCG needs M symmetric: y.(M^-1 x) = x.(M^-1 y) to round-off, which the V-cycle's
    // mirrored smoothing (red-black before, black-red after) gives. And multigrid's point:
    // its iterations stay nearly flat as the grid is refined, where MIC(0)'s grow with it.
    PoissonSystem A;
    std::vector<Real> b;
    random_pressure_system(16, A, b);
    PcgWorkspace work;
    build_multigrid(A, work);
    EXPECT_GE(work.levels.size(), 2u);
    std::mt19937 rng(3);
    std::uniform_real_distribution<Real> uni(-1, 1);
    std::vector<Real> x(A.cells(), 0), y(A.cells(), 0), mx, my;
    for (std::uint32_t c : A.rows) x[c] = uni(rng), y[c] = uni(rng);
    apply_multigrid(A, work, x, mx);
    apply_multigrid(A, work, y, my);
    double ymx = 0, xmy = 0, scale = 0;
    for (std::uint32_t c : A.rows) {
        ymx += double(y[c]) * mx[c], xmy += double(x[c]) * my[c];
        scale += std::abs(double(y[c]) * mx[c]);
    }
    EXPECT_NEAR(ymx, xmy, 100 * kEps * scale);
    EXPECT_GT(ymx * xmy, 0);

    int iterations[2][3];
    const int sizes[3] = {12, 24, 48};
    for (int n = 0; n < 3; ++n) {
        random_pressure_system(sizes[n], A, b);
        for (int m = 0; m < 2; ++m) {
            std::vector<Real> p;
            const PcgStats stats =
                solve_pcg(A, b, p, Real(effective_tolerance(1e-6)), 1000, work,
                          m == 0 ? Preconditioner::mic0 : Preconditioner::multigrid);
            EXPECT_TRUE(stats.converged);
            iterations[m][n] = stats.iterations;
        }
    }
    std::printf(
        "[ info ] PCG iterations at 12^3, 24^3, 48^3 cells: mic0 %d %d %d, multigrid %d %d "
        "%d\n",
        iterations[0][0], iterations[0][1], iterations[0][2], iterations[1][0], iterations[1][1],
        iterations[1][2]);
    EXPECT_LE(iterations[1][2], iterations[1][0] + 4);
    EXPECT_LT(iterations[1][2], iterations[0][2]);
    EXPECT_GT(iterations[0][2], iterations[0][0] + 8);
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
    EXPECT_GT(fill_lowest, 0.85);  // bunching, which reseeding evens out:
    EXPECT_LT(fill_highest, 1.0 + 1e-9);
    p.reseed = true;
    MacLiquid reseeded(p, tank.context);
    reseeded.init(s);
    double reseeded_lowest = 1, reseeded_highest = 1;
    while (s.time < 1) {
        reseeded.step(s, reseeded.max_stable_dt(s));
        reseeded.label_cells(s);
        const double fill = double(reseeded.liquid_volume(s)) / v0;
        reseeded_lowest = std::min(reseeded_lowest, fill);
        reseeded_highest = std::max(reseeded_highest, fill);
    }
    EXPECT_GT(reseeded_lowest, 0.95);
    EXPECT_LT(reseeded_highest, 1.05);
    std::printf(
        "[ info ] dam break, reseeded: filled volume / V0 in [%.3f, %.3f], markers x %.3f\n",
        reseeded_lowest, reseeded_highest, double(s.markers.size()) / double(markers));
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

/// A block of liquid in weightless space with every face at one velocity u, labelled.
struct DriftingBlock {
    const Vec3 u{0.3, -0.2, 0.1};
    MacLiquid solver;
    MacLiquid::State s;
    DriftingBlock(Vec3 lo, Vec3 hi)
        : solver(params(0.05, {box(lo, hi)}), weightless(Vec3(1, 1, 1))) {
        solver.init(s);
        for (int a = 0; a < 3; ++a) fill_faces(s.grid, a, [&](const Vec3&) { return u[a]; });
        solver.label_cells(s);
    }
};

TEST(MacLiquid, AdvectingAUniformFieldChangesNothing) {
    DriftingBlock b(Vec3(0.2, 0.2, 0.2), Vec3(0.8, 0.8, 0.8));
    auto& [u, solver, s] = b;
    solver.advect_velocity(s, Real(0.1));
    double worst = 0;
    for (int a = 0; a < 3; ++a)
        for (Real v : s.grid.face(a).values()) worst = std::max(worst, double(std::abs(v - u[a])));
    // Trilinear weights sum to one up to round-off: c (1 - f) + c f is c within an ulp or two.
    EXPECT_LE(worst, 8 * kEps);
}

TEST(MacLiquid, ProjectingADivergenceFreeFieldChangesNothing) {
    // A block drifting through weightless space: uniform velocity, zero divergence.
    DriftingBlock b(Vec3(0.3, 0.3, 0.3), Vec3(0.7, 0.7, 0.7));
    auto& [u, solver, s] = b;
    const MacGrid before = s.grid;
    solver.project_pressure(s, Real(0.05));
    for (int a = 0; a < 3; ++a) EXPECT_EQ(s.grid.face(a).values(), before.face(a).values());
    EXPECT_EQ(solver.last_pcg().iterations, 0);
}

TEST(MacLiquid, SurfaceBetweenCellCentresIsPlacedByTheFill) {
    // Ghost fluid: a column 3/4 of a cell above whole cells. With 64 markers per cell the top
    // cell holds 3 of 4 marker layers (fill 3/4, theta 1/3): the surface sits h/12 above the
    // true one, where the first-order p = 0 at the first AIR centre would put it 3/4 h above.
    const Real h = 0.05;
    Tank tank(Vec3(0.4, 0.6, 0.4));
    const Real H = Real(0.3) + Real(0.75) * h;
    MacLiquidParams p = params(h, {box(Vec3::Zero(), Vec3(0.4, H, 0.4))});
    p.markers_per_cell = 64;
    p.jitter = 0;
    p.pcg_tolerance = 1e-10;
    MacLiquid solver(p, tank.context);
    MacLiquid::State s;
    solver.init(s);
    solver.step(s, Real(1) / 60);
    const double g = 9.81, rho = p.density, h_err = h / 12;
    const Vec3i n = s.grid.cells();
    double worst = 0;
    for (int j = 0; j < 7; ++j) {
        const double y_c = (j + 0.5) * h;
        const double pc = s.pressure[(std::size_t(2) * n.y() + j) * n.x() + 3];
        worst = std::max(worst, std::abs(pc - rho * g * (H - y_c)));
    }
    EXPECT_NEAR(worst, rho * g * h_err, 0.02 * rho * g * h);
    std::printf(
        "[ info ] surface 3/4 into a cell: pressure error %.3g rho g h (first order: "
        "0.75)\n",
        worst / (rho * g * h));
}

TEST(MacLiquid, ExternalAccelerationFieldDrivesTheLiquid) {
    // The coupling's entry point: a known face field a_x = k (y - 1/2), divergence-free, on a
    // weightless block. Every marker must move at v_x = k (y - 1/2) t.
    MacLiquidParams p = params(0.05, {box(Vec3(0.3, 0.3, 0.3), Vec3(0.7, 0.7, 0.7))});
    p.reseed = false;  // markers only ride the field here
    MacLiquid solver(p, weightless(Vec3(1, 1, 1)));
    const Real k = 2;
    fill_faces(solver.external_acceleration(), 0, [&](const Vec3& x) { return k * (x.y() - 0.5); });
    MacLiquid::State s;
    solver.init(s);
    const Real t_end = 0.2;
    while (s.time < t_end - 1e-9) solver.step(s, std::min(Real(0.02), t_end - s.time));
    const ParticleSet frame = solver.frame(s);
    const auto& v = frame.vector("v");
    double worst = 0;
    for (std::size_t m = 0; m < v.size(); ++m) {
        const Vec3& x = s.markers.position[m];
        // Within a cell of the surface the velocity interpolates extrapolated faces, which
        // continue the field as a constant rather than a line.
        if ((x.array() < 0.35).any() || (x.array() > 0.65).any()) continue;
        worst = std::max(worst, double(std::abs(v[m].x() - k * (x.y() - 0.5) * t_end)));
        worst = std::max(worst, double(std::abs(v[m].y())) + double(std::abs(v[m].z())));
    }
    EXPECT_LT(worst, 0.01 * k * 0.2 * t_end);
}

/// Amplitude of the mode u_x = sin(pi x) cos(pi z) in the x-faces (least squares).
double shear_mode_amplitude(const MacGrid& g) {
    const ScalarGrid<Real>& u = g.face(0);
    double num = 0, den = 0;
    for (int k = 0; k < u.dims().z(); ++k)
        for (int j = 0; j < u.dims().y(); ++j)
            for (int i = 0; i < u.dims().x(); ++i) {
                const Vec3 x = u.position(i, j, k);
                const double m =
                    std::sin(std::numbers::pi * x.x()) * std::cos(std::numbers::pi * x.z());
                num += m * u(i, j, k);
                den += m * m;
            }
    return num / den;
}

void expect_shear_mode_decay(Real alpha, bool implicit) {
    // u_x = sin(pi x) cos(pi z) in a unit box full of liquid with free-slip walls is an
    // eigenmode of the viscous operator: it decays as exp(-2 pi^2 nu t).
    const Real h = Real(1) / 32, nu = 0.01, dt = alpha * h * h / nu;
    MacLiquidParams p = params(h, {box(Vec3::Zero(), Vec3(1, 1, 1))});
    p.viscosity = nu;
    p.pcg_tolerance = 1e-10;
    MacLiquid solver(p, weightless(Vec3(1, 1, 1)));
    ASSERT_EQ(solver.viscosity_is_implicit(dt), implicit);
    MacLiquid::State s;
    solver.init(s);
    for (int a = 0; a < 3; ++a) fill_faces(s.grid, a, [](const Vec3&) { return Real(0); });
    fill_faces(s.grid, 0, [](const Vec3& x) {
        return Real(std::sin(std::numbers::pi * x.x()) * std::cos(std::numbers::pi * x.z()));
    });
    solver.label_cells(s);
    const double t_end = std::log(2.0) / (2 * std::numbers::pi * std::numbers::pi * nu);
    const int steps = int(std::lround(t_end / dt));
    for (int n = 0; n < steps; ++n) solver.apply_viscosity(s, dt);
    const double t = steps * double(dt);
    const double expected = std::exp(-2 * std::numbers::pi * std::numbers::pi * nu * t);
    const double measured = shear_mode_amplitude(s.grid);
    EXPECT_NEAR(measured / expected, 1, 0.02) << (implicit ? "implicit" : "explicit");
    EXPECT_LT(max_face_speed(s.grid), 1.0);
    for (int a = 1; a < 3; ++a)
        for (Real v : s.grid.face(a).values()) ASSERT_EQ(v, 0);
    std::printf("[ info ] shear mode, %s, nu dt/h^2 = %.2f, %d steps: decay %.5f vs %.5f\n",
                implicit ? "implicit" : "explicit", double(alpha), steps, measured, expected);
}

TEST(MacLiquid, ViscousShearModeDecaysAtTheAnalyticRate) {
    expect_shear_mode_decay(Real(0.1), false);
    expect_shear_mode_decay(Real(1), true);
}

TEST(MacLiquid, NoSlipFloorMatchesStokesFirstProblem) {
    // A layer of depth H sliding at U over a floor at rest, between side walls at z = 0 and 1.
    // With no slip each wall's boundary layer is erf(d / (2 sqrt(nu t))) (Stokes' first
    // problem; the layers stay thin), taking U 2 sqrt(nu t / pi) per unit of width: the mean
    // speed is U (1 - 2 sqrt(nu t / pi) / H) (1 - 4 sqrt(nu t / pi) / 1 m). With free slip it
    // stays U.
    const double H = 0.2, nu = 0.01, t_end = 0.2;
    auto slide = [&](BoundaryCondition floor) {
        MacLiquidParams p =
            params(0.02, {box(Vec3(0.1, 0, 0), Vec3(0.5, Real(H), 1), Vec3(1, 0, 0))});
        p.viscosity = Real(nu);
        p.domain_boundary = floor;
        MacLiquid solver(p, weightless(Vec3(1, 0.4, 1)));
        MacLiquid::State s;
        solver.init(s);
        while (s.time < t_end - 1e-9) solver.step(s, Real(0.005));
        double mean = 0;
        const ParticleSet frame = solver.frame(s);
        for (const Vec3& v : frame.vector("v")) mean += double(v.x());
        return mean / double(s.markers.size());
    };
    const double free = slide(BoundaryCondition::free_slip),
                 stuck = slide(BoundaryCondition::no_slip);
    const double delta = std::sqrt(nu * t_end / std::numbers::pi);
    const double expected = (1 - 2 * delta / H) * (1 - 4 * delta / 1.0);
    EXPECT_NEAR(free, 1, 1e-6);
    EXPECT_NEAR((1 - stuck) / (1 - expected), 1, 0.05);
    std::printf(
        "[ info ] layer sliding %.1f s: mean speed %.4f (free slip), %.4f (no slip; "
        "Stokes: %.4f)\n",
        t_end, free, stuck, expected);
}

/// The mean x velocity of the faces between liquid cells `r` rows above a plate whose top
/// is the cells' face y = h, over the columns whose centres lie in [x0, x1] [m/s].
double row_speed(const MacLiquid::State& s, int r, double x0, double x1) {
    const Vec3i n = s.grid.cells();
    const double h = double(s.grid.cell_size());
    const int j = 1 + r;
    double sum = 0;
    int faces = 0;
    for (int k = 0; k < n.z(); ++k)
        for (int i = std::max(1, int(x0 / h)); i < std::min(n.x(), int(x1 / h)); ++i) {
            const std::size_t c = (std::size_t(k) * n.y() + j) * n.x() + i;
            if (s.labels[c] == MacLiquid::kFluid && s.labels[c - 1] == MacLiquid::kFluid)
                sum += double(s.grid.face(0)(i, j, k)), ++faces;
        }
    return sum / faces;
}

TEST(MacLiquid, ANoSlipPlateSlidingUnderStillLiquidDragsItAsStokesSays) {
    // The moving wall's tangential velocity enters the viscous solve: a layer of liquid at
    // rest on a no-slip plate that slides at U along x (free-slip walls elsewhere, no
    // gravity). Stokes' first problem seen from the plate, u = U erfc(d / (2 sqrt(nu t))):
    // at 0.2 s, in the layer's middle (which its ends, carried along by the plate, have not
    // reached), the first three rows of faces follow that profile and the line through the
    // first two meets the plate at U, both within 2 % of U; the layer carries U 2 sqrt(nu t
    // / pi) of x momentum per unit area (and density), within 5 %.
    const double H = 0.2, nu = 0.01, t_profile = 0.2, U = 1;
    ObstacleSet plate;
    auto floor = std::make_unique<BoxObstacle>("plate", Vec3(-2, -1, -1), Vec3(3, 0.02, 2));
    floor->boundary = BoundaryCondition::no_slip;
    plate.add(std::make_unique<MovingObstacle>(
        std::move(floor),
        Motion({{0, Vec3::Zero(), Vec3::Zero(), 1}, {1, Vec3(U, 0, 0), Vec3::Zero(), 1}},
               Motion::Interpolation::linear, Motion::Extrapolation::hold, Vec3::Zero())));
    SceneContext c = weightless(Vec3(1, 0.4, 0.4));
    c.obstacles = &plate;
    MacLiquidParams p = params(0.02, {box(Vec3(0.05, 0.02, 0), Vec3(0.65, Real(0.02 + H), 0.4))});
    p.viscosity = Real(nu);
    MacLiquid solver(p, c);
    MacLiquid::State s;
    solver.init(s);
    while (s.time < t_profile - 1e-9) {
        plate.set_time(s.time);
        solver.step(s, Real(0.005));
    }
    const double layer = 2 * std::sqrt(nu * t_profile), h = double(p.cell_size);
    double row[3], worst_profile = 0;
    for (int r = 0; r < 3; ++r) {
        row[r] = row_speed(s, r, 0.35, 0.6) / U;
        const double stokes = std::erfc((r + 0.5) * h / layer);
        worst_profile = std::max(worst_profile, std::abs(row[r] - stokes));
        std::printf("[ info ]   row %d above the plate at %.1f s: %.4f U, Stokes %.4f U\n", r,
                    t_profile, row[r], stokes);
    }
    const double at_plate = 1.5 * row[0] - 0.5 * row[1];
    double carried = 0;  // the middle's x momentum per unit area and density [m^2/s]
    for (int r = 0; r < int(H / h); ++r) carried += row_speed(s, r, 0.35, 0.6) * h;
    const double expected = U * 2 * std::sqrt(nu * t_profile / std::numbers::pi);
    std::printf(
        "[ info ] plate sliding %.1f s: the liquid at it %.4f U, rows within %.4f U of Stokes' "
        "profile, carried %.4f of Stokes' U 2 sqrt(nu t / pi)\n",
        t_profile, at_plate, worst_profile, carried / expected);
    EXPECT_NEAR(at_plate, 1, 0.02);
    EXPECT_LT(worst_profile, 0.02);
    EXPECT_NEAR(carried / expected, 1, 0.05);
}

TEST(MacLiquid, HoneyRunsAtTheInviscidTimeStep) {
    // nu = 0.05 m^2/s is 1000 times beyond the explicit bound at this step: the implicit
    // solve must keep a slumping column finite and slower than water.
    auto front_after = [](Real nu) {
        SceneContext c;
        c.domain = {Vec3::Zero(), kDamTank};
        MacLiquidParams p = dam_break_params(0.025);
        p.viscosity = nu;
        p.domain_boundary = BoundaryCondition::no_slip;  // honey sticks to the tank
        MacLiquid solver(p, c);
        MacLiquid::State s;
        solver.init(s);
        while (s.time < 0.3) solver.step(s, solver.max_stable_dt(s));
        EXPECT_TRUE(nu == 0 || solver.viscosity_is_implicit(solver.max_stable_dt(s)));
        EXPECT_TRUE(nu == 0 || solver.last_viscosity_pcg().converged);
        double x_max = 0;
        for (const Vec3& x : s.markers.position) x_max = std::max(x_max, double(x.x()));
        return x_max;
    };
    const double water = front_after(0), honey = front_after(0.05);
    EXPECT_GT(water, 0.6);
    EXPECT_LT(honey, 0.8 * water);
    EXPECT_GT(honey, 0.2);  // it still slumps
    std::printf("[ info ] front after 0.3 s: water %.3f m, honey %.3f m\n", water, honey);
}

TEST(MacLiquid, NozzleInjectsItsFlux) {
    // A 0.2 x 0.2 m nozzle at 1 m/s in weightless space: 0.04 m^3/s.
    MacInflow nozzle;
    nozzle.region = box(Vec3(0.1, 0.4, 0.4), Vec3(0.2, 0.6, 0.6), Vec3(1, 0, 0));
    MacLiquidParams p = params(0.05, {});
    p.inflow = {nozzle};
    MacLiquid solver(p, weightless(Vec3(1.2, 1, 1)));
    MacLiquid::State s;
    solver.init(s);
    const double marker_volume = std::pow(0.05, 3) / 8;
    const Real t_end = 0.5;
    while (s.time < t_end - 1e-9) solver.step(s, std::min(solver.max_stable_dt(s), t_end - s.time));
    // The liquid outside the nozzle (its cells are refilled at the start of each step).
    double emitted = 0;
    for (const Vec3& x : s.markers.position) emitted += x.x() > 0.2 ? marker_volume : 0;
    EXPECT_NEAR(emitted / (0.04 * t_end), 1, 0.05);
    double x_max = 0;
    for (const Vec3& x : s.markers.position) x_max = std::max(x_max, double(x.x()));
    EXPECT_NEAR(x_max, 0.2 + t_end, 0.06);
    std::printf("[ info ] nozzle: emitted %.4f m^3 (expected %.4f), front at %.3f m\n", emitted,
                0.04 * t_end, x_max);
}

TEST(MacLiquid, ReseedingEvensTheMarkerDensity) {
    // Inside a weightless block, move every marker of two cells into the cell between them:
    // two cells empty (spurious bubbles), one with 24 markers. Reseeding must restore 8, 8
    // and 8 and leave every other cell as it was.
    const Real h = 0.05;
    MacLiquidParams p = params(h, {box(Vec3(0.25, 0.25, 0.25), Vec3(0.75, 0.75, 0.75))});
    MacLiquid solver(p, weightless(Vec3(1, 1, 1)));
    MacLiquid::State s;
    solver.init(s);
    auto in_cell = [&](const Vec3& x, const Vec3& lo) {
        return ((x - lo).array() >= 0).all() && ((x - lo).array() < h).all();
    };
    const Vec3 left(0.4, 0.45, 0.45), right(0.5, 0.45, 0.45);
    for (Vec3& x : s.markers.position) {
        if (in_cell(x, left))
            x.x() += h;
        else if (in_cell(x, right))
            x.x() -= h;
    }
    solver.label_cells(s);
    const std::size_t middle = (std::size_t(9) * 20 + 9) * 20 + 9;
    ASSERT_EQ(s.counts[middle - 1], 0);
    ASSERT_EQ(s.counts[middle], 24);
    ASSERT_EQ(s.counts[middle + 1], 0);
    const auto before = s.counts;
    const std::size_t markers = s.markers.size();
    EXPECT_EQ(solver.reseed_markers(s), 32u);  // 16 added, 16 removed
    for (std::size_t c : {middle - 1, middle, middle + 1}) EXPECT_EQ(s.counts[c], 8);
    EXPECT_EQ(s.markers.size(), markers);
    for (std::size_t c = 0; c < before.size(); ++c)
        if (c + 1 < middle || c > middle + 1) {
            ASSERT_EQ(s.counts[c], before[c]) << "cell " << c;
        }
    // A full block at rest has nothing to even out.
    EXPECT_EQ(solver.reseed_markers(s), 0u);
}

TEST(MacLiquid, SloshingTankKeepsItsVolume) {
    // PHYSICS T13: a tank shaken near its first sloshing mode (0.7 Hz) for 3 s, then left to
    // slosh; over 5 s the volume the markers fill stays within 5 %.
    ObstacleSet none;
    SceneContext c;
    c.domain = {Vec3::Zero(), Vec3(1, 0.6, 0.4)};
    const Real h = 0.04;
    MacLiquidParams p = params(h, {box(Vec3::Zero(), Vec3(1, 0.24, 0.4))});
    p.cfl = 2;
    p.shake.acceleration = Vec3(0.5, 0, 0);
    p.shake.frequency = 0.7;
    p.shake.duration = 3;
    MacLiquid solver(p, c);
    MacLiquid::State s;
    solver.init(s);
    solver.label_cells(s);
    const double v0 = solver.liquid_volume(s);
    double lowest = 1, highest = 1, rise = 0;
    while (s.time < 5) {
        solver.step(s, std::min(solver.max_stable_dt(s), Real(1) / 60));
        solver.label_cells(s);
        const double v = solver.liquid_volume(s) / v0;
        lowest = std::min(lowest, v);
        highest = std::max(highest, v);
        for (const Vec3& x : s.markers.position) rise = std::max(rise, double(x.y()) - 0.24);
    }
    EXPECT_GT(lowest, 0.95);
    EXPECT_LT(highest, 1.05);
    EXPECT_GT(rise, 0.05);  // it did slosh
    std::printf("[ info ] sloshing 5 s: filled volume / V0 in [%.3f, %.3f], highest rise %.3f m\n",
                lowest, highest, rise);
}

TEST(MacLiquid, MeshRegionSeedsTheCellsInsideIt) {
    const std::filesystem::path dir =
        std::filesystem::temp_directory_path() / ("tide_mac_mesh_" + std::to_string(::getpid()));
    std::filesystem::create_directories(dir);
    {
        std::ofstream obj(dir / "cube.obj");
        obj << "v 0.1 0.1 0.1\nv 0.3 0.1 0.1\nv 0.3 0.3 0.1\nv 0.1 0.3 0.1\n"
               "v 0.1 0.1 0.3\nv 0.3 0.1 0.3\nv 0.3 0.3 0.3\nv 0.1 0.3 0.3\n"
               "f 1 3 2\nf 1 4 3\nf 5 6 7\nf 5 7 8\nf 1 2 6\nf 1 6 5\n"
               "f 4 7 3\nf 4 8 7\nf 1 8 4\nf 1 5 8\nf 2 3 7\nf 2 7 6\n";
    }
    Json doc = Json::parse(R"({"cell_size": 0.05,
        "liquid": [{"shape": "mesh", "file": "cube.obj", "velocity": [0, -1, 0]}]})");
    JsonReader r(doc, (dir / "s.json").string(), "/simulate");
    const MacLiquidParams p = MacLiquid::read_params(r);
    MacLiquid solver(p, weightless(Vec3(0.5, 0.5, 0.5)));
    MacLiquid::State s;
    solver.init(s);
    EXPECT_EQ(s.markers.size(), 4u * 4 * 4 * 8);
    const ParticleSet frame = solver.frame(s);
    for (const Vec3& v : frame.vector("v")) ASSERT_LT((v - Vec3(0, -1, 0)).norm(), 1e-9);
    Json missing = Json::parse(R"({"liquid": [{"shape": "mesh", "file": "nope.obj"}]})");
    JsonReader rm(missing, (dir / "s.json").string(), "/simulate");
    try {
        MacLiquid::read_params(rm);
        FAIL() << "no error";
    } catch (const IoError& e) {
        EXPECT_NE(std::string(e.what()).find("/simulate/liquid/0/file"), std::string::npos)
            << e.what();
    }
    std::filesystem::remove_all(dir);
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

TEST(MacLiquid, SpeedBeyondTheLimitStopsTheRunNamingTheFace) {
    Tank tank(kDamTank);
    tank.context.max_speed = 50;
    MacLiquid solver(dam_break_params(0.04), tank.context);
    MacLiquid::State s;
    solver.init(s);
    solver.external_acceleration().face(0)(3, 2, 2) = 1e5;  // 1000 m/s in one 0.01 s step
    try {
        solver.step(s, 0.01);
        FAIL() << "no error";
    } catch (const NumericalError& e) {
        const std::string what = e.what();
        EXPECT_NE(what.find("max_speed"), std::string::npos) << what;
        EXPECT_NE(what.find("face ("), std::string::npos) << what;
    }
}

TEST(MacLiquid, SceneBeyondTheMemoryBudgetIsRefusedUpFront) {
    Tank tank(kDamTank);
    tank.context.memory_budget = 1 << 20;  // 1 MiB
    try {
        MacLiquid solver(dam_break_params(0.005), tank.context);  // 160 x 80 x 40 cells
        FAIL() << "no error";
    } catch (const ConfigError& e) {
        const std::string what = e.what();
        EXPECT_NE(what.find("512000 cells"), std::string::npos) << what;
        EXPECT_NE(what.find("memory budget"), std::string::npos) << what;
    }
    tank.context.memory_budget = 1e9;
    EXPECT_NO_THROW(MacLiquid(dam_break_params(0.02), tank.context));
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
