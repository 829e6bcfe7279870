// The SPH solver's obstacle walls (solvers/sph/obstacle_lattice.h): the lattice continued
// inside an obstacle, exact on a lattice-aligned face, right on average on a turned one, and
// carried with a moving obstacle at its surface velocity.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <numbers>

#include "solvers/sph/obstacle_lattice.h"

namespace tide::solvers {
namespace {

constexpr Real kSpacing = 0.01, kSupport = 0.025;
/// Round-off of the build's Real over a few hundred sums, relative.
constexpr double kRoundOff = std::max(1e-9, 100.0 * std::numeric_limits<Real>::epsilon());
const Aabb kDomain{Vec3::Zero(), Vec3(0.4, 0.4, 0.4)};

/// sum W over the lattice points (spacing kSpacing, half a spacing off the domain's corner)
/// inside `inside`, within the support of x: the continued lattice, brute force.
template <class Inside>
double lattice_sum(const Vec3& x, Inside&& inside) {
    const CubicKernel W(kSupport);
    double sum = 0;
    for (int k = 0; k < 40; ++k)
        for (int j = 0; j < 40; ++j)
            for (int i = 0; i < 40; ++i) {
                const Vec3 q = Vec3::Constant(kSpacing / 2) + kSpacing * Vec3(i, j, k);
                const Real r = (q - x).norm();
                if (r < kSupport && inside(q)) sum += double(W.value(r));
            }
    return sum;
}

TEST(ObstacleLattice, ALatticeAlignedBoxIsTheLatticeContinuedInsideIt) {
    // Beside a face, along an edge and at a corner of a box whose faces lie between lattice
    // rows, the sites are the lattice points inside it: the sums agree to round-off.
    ObstacleSet set;
    set.add(std::make_unique<BoxObstacle>("block", Vec3(0.1, 0.1, 0.1), Vec3(0.3, 0.2, 0.3)));
    const ObstacleLattice lattice(set, kDomain, kSpacing, kSupport);
    const CubicKernel W(kSupport);
    auto inside = [&](const Vec3& q) { return set[0].distance(q) < 0; };
    for (const Vec3& x : {Vec3(0.2, 0.205, 0.2), Vec3(0.2, 0.212, 0.2), Vec3(0.305, 0.205, 0.2),
                          Vec3(0.305, 0.205, 0.305), Vec3(0.2, 0.095, 0.2)}) {
        const double expected = lattice_sum(x, inside);
        EXPECT_NEAR(double(lattice.sums(x, W).density), expected, kRoundOff * expected)
            << x.transpose();
    }
}

TEST(ObstacleLattice, AFloorTiltedAcrossTheLatticeHoldsTheLevelFloorsDensity) {
    // A still floor tilted 25 degrees, beside which a particle at rest distance (half a
    // spacing) is placed at 400 places, against a level floor's density there:
    // - as a mesh (the layers' quadrature), within 1 % on average and 3 % everywhere;
    // - as a turned body or a plane (each sampled in its own frame, along its faces), exactly;
    // - as a sphere of 1 m radius (sampled as an icosphere), within 1 % and 3 %. The world
    //   lattice's points moved onto its layers read from 0.5 to 1.5 of it.
    const Real angle = Real(25 * std::numbers::pi / 180);
    const Vec3 n(-std::sin(angle), std::cos(angle), 0), centre(0.2, 0.2, 0.2);
    ObstacleSet level, plane, mesh, turned, sphere;
    level.add(std::make_unique<PlaneObstacle>("floor", centre, Vec3::UnitY()));
    plane.add(std::make_unique<PlaneObstacle>("floor", centre, n));
    TriangleMesh slab = box_mesh(Vec3f(-0.5f, -0.3f, -0.5f), Vec3f(0.5f, 0.0f, 0.5f));
    const Eigen::Matrix3f turn =
        Eigen::AngleAxisf(float(angle), Eigen::Vector3f::UnitZ()).toRotationMatrix();
    for (Vec3f& p : slab.positions) p = turn * p + centre.cast<float>();
    mesh.add(std::make_unique<MeshObstacle>("floor", slab, "slab"));
    Keyframe tilt;
    tilt.rotate_deg = Vec3(0, 0, 25);
    turned.add(std::make_unique<MovingObstacle>(
        std::make_unique<BoxObstacle>("slab", Vec3(-1, -1, -1), Vec3(1, 0.2, 1)),
        Motion({tilt}, Motion::Interpolation::linear, Motion::Extrapolation::hold, centre)));
    turned.set_time(0);
    sphere.add(std::make_unique<SphereObstacle>("ball", centre - n, Real(1)));
    const CubicKernel W(kSupport);
    const Real reference =
        ObstacleLattice(level, kDomain, kSpacing, kSupport).sums(Vec3(0.2, 0.205, 0.2), W).density;
    const Vec3 along = n.cross(Vec3::UnitZ()).normalized();
    struct Case {
        const char* name;
        const ObstacleSet* set;
        double mean_within, worst_within;
    };
    for (const Case& c : {Case{"mesh", &mesh, 0.01, 0.03}, Case{"turned body", &turned, 1e-3, 5e-3},
                          Case{"plane", &plane, 1e-3, 5e-3}, Case{"sphere", &sphere, 0.01, 0.03}}) {
        const ObstacleLattice lattice(*c.set, kDomain, kSpacing, kSupport);
        EXPECT_NEAR(double((*c.set)[0].normal(centre + Real(0.1) * n).dot(n)), 1, 1e-6);
        double sum = 0, worst = 0;
        const int samples = 400;
        for (int k = 0; k < samples; ++k) {
            const Vec3 on = centre + along * Real(-0.05 + 0.1 * (k % 20) / 19.0) +
                            Vec3::UnitZ() * Real(-0.05 + 0.1 * (k / 20) / 19.0);
            // (onto the surface, then half a spacing out along its normal)
            const Obstacle& o = (*c.set)[0];
            const Vec3 foot = on - o.distance(on) * o.normal(on);
            const double d =
                double(lattice.sums(foot + o.normal(foot) * (kSpacing / 2), W).density) /
                double(reference);
            sum += d, worst = std::max(worst, std::abs(d - 1));
        }
        std::printf(
            "[ info ] tilted floor as a %s: mean density %.4f of the level floor's, "
            "furthest %.4f\n",
            c.name, sum / samples, worst);
        EXPECT_NEAR(sum / samples, 1, c.mean_within) << c.name;
        EXPECT_LT(worst, c.worst_within) << c.name;
    }
}

TEST(ObstacleLattice, SitesMoveWithTheObstacleAtItsSurfaceVelocity) {
    // A box translated and spun by its keyframes: posed at t, its sites keep their layers'
    // depths inside it, and the density rate they add at a point is the sum of v.grad W with
    // each site's velocity the pose's v + omega x r there.
    ObstacleSet set;
    Keyframe a, b;
    b.time = 1;
    b.translate = Vec3(0.05, 0.02, 0);
    b.rotate_deg = Vec3(0, 30, 0);
    set.add(std::make_unique<MovingObstacle>(
        std::make_unique<BoxObstacle>("block", Vec3(0.15, 0.15, 0.15), Vec3(0.25, 0.25, 0.25)),
        Motion({a, b}, Motion::Interpolation::linear, Motion::Extrapolation::hold,
               Vec3(0.2, 0.2, 0.2))));
    set.set_time(0);
    ObstacleLattice lattice(set, kDomain, kSpacing, kSupport);
    const std::size_t count = lattice.size();
    set.set_time(Real(0.5));
    lattice.pose(set);
    ASSERT_EQ(lattice.size(), count);
    const auto& moving = static_cast<const MovingObstacle&>(set[0]);
    const CubicKernel W(kSupport);
    const std::vector<Vec3> sites = lattice.moving_sites();
    ASSERT_EQ(sites.size(), count);
    for (std::size_t i = 0; i < count; i += 7) {
        const Vec3& x = sites[i];
        // inside, at one of the layers' depths
        const Real depth = -set[0].distance(x) / kSpacing;
        EXPECT_NEAR(depth - std::floor(depth), 0.5, 1e-4) << i;
    }
    // The sums at a point (found in the body's frame) equal the sums over the posed sites
    // within the support: sum W, sum grad W and sum v_site.grad W, with v_site the pose's
    // surface velocity.
    int probed = 0;
    // (points of the body's frame: above, beside and below it, off a corner, in its middle)
    for (const Vec3& at : {Vec3(0.2, 0.262, 0.2), Vec3(0.262, 0.21, 0.19), Vec3(0.2, 0.2, 0.142),
                           Vec3(0.258, 0.258, 0.258), Vec3(0.2, 0.2, 0.2)}) {
        const Vec3 probe = moving.pose().to_world(at);
        double density = 0, rate = 0;
        Eigen::Vector3d push = Eigen::Vector3d::Zero();
        for (const Vec3& x : sites) {
            const Real r = (x - probe).norm();
            if (!(r < kSupport)) continue;
            const Vec3 g = W.gradient(x - probe, r);
            density += double(W.value(r));
            push += g.cast<double>();
            rate += double(moving.pose().velocity_at(x).dot(g));
        }
        const ObstacleLattice::Sums measured = lattice.sums(probe, W);
        probed += density > 0;
        EXPECT_NEAR(double(measured.density), density, kRoundOff * std::max(1.0, density));
        EXPECT_LT((measured.push.cast<double>() - push).norm(),
                  kRoundOff * std::max(1.0, push.norm()));
        EXPECT_NEAR(double(measured.rate), rate, kRoundOff * std::max(1.0, std::abs(rate)));
    }
    EXPECT_EQ(probed, 4);
}

}  // namespace
}  // namespace tide::solvers
