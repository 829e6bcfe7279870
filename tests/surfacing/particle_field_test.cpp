// Particle fields and surface_particles: a single particle is a sphere of its radius, a block
// of particles encloses about the block's volume, results do not depend on the thread count.
#include "surfacing/particle_field.h"

#include <gtest/gtest.h>
#include <tbb/global_control.h>

#include <cmath>
#include <numbers>
#include <random>

#include "surfacing/surfacer.h"

namespace tide::surfacing {
namespace {

const double pi = std::numbers::pi;

double equivalent_radius(const TriangleMesh& m) { return std::cbrt(3 * mesh_volume(m) / (4 * pi)); }

// n^3 particles at spacing 2r: the block of their Voronoi cells is (2 r n)^3.
ParticleSet lattice_block(int n, Real r, Real jitter = 0, unsigned seed = 1) {
    ParticleSet ps;
    std::mt19937 rng(seed);
    std::uniform_real_distribution<Real> u(-jitter, jitter);
    for (int k = 0; k < n; ++k)
        for (int j = 0; j < n; ++j)
            for (int i = 0; i < n; ++i)
                ps.position.push_back(2 * r * Vec3(i, j, k) + Vec3(u(rng), u(rng), u(rng)));
    ps.resize(ps.position.size());
    return ps;
}

class SingleParticle : public ::testing::TestWithParam<std::string> {};

TEST_P(SingleParticle, IsASphereOfItsRadius) {
    const Real r = 0.05;
    ParticleSet ps;
    ps.position.push_back(Vec3(0.3, -0.2, 1.0));
    SurfaceParams p;
    p.method = GetParam();
    p.voxel_size = r / 8;
    TriangleMesh m = surface_particles(ps, r, p);
    ASSERT_FALSE(m.empty());
    EXPECT_EQ(mesh_open_or_inconsistent_edges(m), 0u);
    EXPECT_NEAR(equivalent_radius(m) / r, 1.0, 0.02);
    for (const Vec3f& v : m.positions)
        EXPECT_NEAR((v.cast<Real>() - ps.position[0]).norm() / r, 1.0, 0.03);
}

TEST_P(SingleParticle, RadiusAttributeOverridesTheDefault) {
    ParticleSet ps;
    ps.position = {Vec3(0, 0, 0), Vec3(1, 0, 0)};
    ps.resize(2);
    auto& radius = ps.add_scalar("radius");
    radius = {0.1, 0.2};
    SurfaceParams p;
    p.method = GetParam();
    p.voxel_size = 0.02;
    TriangleMesh m = surface_particles(ps, 123.0, p);  // default radius unused
    EXPECT_EQ(mesh_open_or_inconsistent_edges(m), 0u);
    const double expected = 4.0 / 3 * pi * (0.1 * 0.1 * 0.1 + 0.2 * 0.2 * 0.2);
    EXPECT_NEAR(mesh_volume(m) / expected, 1.0, 0.05);
}

INSTANTIATE_TEST_SUITE_P(Methods, SingleParticle,
                         ::testing::Values("metaball", "zhu_bridson2005", "yu_turk2013"));

TEST(ParticleField, IsolatedMetaballValueAtRadiusIsIso) {
    ParticleSet ps;
    ps.position.push_back(Vec3::Zero());
    FieldParams fp;
    fp.voxel_size = 0.01;
    ParticleField f = metaball_field(ps, 0.1, fp);
    EXPECT_NEAR(f.grid.sample(Vec3(0.1, 0, 0)), f.iso, 2e-3);
    EXPECT_NEAR(f.iso, std::pow(1 - 1 / 6.25, 3), 1e-6);  // kernel_scale 2.5
    // Padded: the boundary nodes are outside.
    EXPECT_EQ(f.grid(0, 0, 0), 0.f);
}

TEST(ParticleField, LatticeBlockVolume) {
    // 8^3 particles, r = 0.01, voxel = r / 2: the block is (16 r)^3. With kernel_scale 2.5 a
    // flat square layer of spacing 2r reaches the metaball iso about 1.0 r beyond its centres
    // (continuum estimate: pi R^2 / (4 d^2) (1 - z^2/R^2)^4 = iso), and the Zhu-Bridson surface
    // lies one radius out; both lose a little at the rounded box edges and corners (measured:
    // 0.997 and 0.979). Tolerance: 5 %, and 2 % above. chi == 2 also rules out interior voids,
    // which the metaball sum has at kernel_scale 2 (8 k(0.87) < iso at lattice cube centres).
    const Real r = 0.01;
    const double block = std::pow(16 * r, 3);
    ParticleSet ps = lattice_block(8, r);
    struct Case {
        const char* method;
        double lo, hi;
    };
    for (Case c : {Case{"metaball", 0.95, 1.02}, Case{"zhu_bridson2005", 0.95, 1.02}}) {
        SurfaceParams p;
        p.method = c.method;
        p.voxel_size = r / 2;
        TriangleMesh m = surface_particles(ps, r, p);
        EXPECT_EQ(mesh_open_or_inconsistent_edges(m), 0u) << c.method;
        const double ratio = mesh_volume(m) / block;
        EXPECT_GT(ratio, c.lo) << c.method << " " << ratio;
        EXPECT_LT(ratio, c.hi) << c.method << " " << ratio;
        // One connected closed surface of genus 0.
        long chi =
            long(m.positions.size()) - long(3 * m.triangles.size() / 2) + long(m.triangles.size());
        EXPECT_EQ(chi, 2) << c.method;
    }
}

TEST(ParticleField, MarkerFieldOfABlockIsClosedWithTheBlocksVolume) {
    // Genevaux et al.'s marker count: voxel = marker spacing 2r, two smoothing passes. The
    // half-full level sits on the block's faces (each face voxel is half inside), so the
    // volume is the block's up to the rounding of edges and corners by the smoothing.
    // Tolerance: 10 % below (the rounding), 2 % above.
    const Real r = 0.01;
    const double block = std::pow(16 * r, 3);
    SurfaceParams p;
    p.method = "marker_field";
    p.smoothing_passes = 2;
    TriangleMesh m = surface_particles(lattice_block(8, r, 0.2 * r), r, p);
    EXPECT_EQ(mesh_open_or_inconsistent_edges(m), 0u);
    const double ratio = mesh_volume(m) / block;
    EXPECT_GT(ratio, 0.90) << ratio;  // measured 0.945
    EXPECT_LT(ratio, 1.02) << ratio;
    long chi =
        long(m.positions.size()) - long(3 * m.triangles.size() / 2) + long(m.triangles.size());
    EXPECT_EQ(chi, 2);
}

TEST(ParticleField, MarkerFieldDropsIsolatedMarkersAsThePaperReports) {
    // A lone marker fills 1/1 voxel; one smoothing pass halves it to the iso level, so it is
    // no longer inside: the "disappearing droplets" of marker-count smoothing.
    ParticleSet ps;
    ps.resize(1);
    SurfaceParams p;
    p.method = "marker_field";
    p.smoothing_passes = 1;
    EXPECT_TRUE(surface_particles(ps, 0.01, p).empty());
}

TEST(ParticleField, SameResultWithOneAndTwoThreads) {
    const Real r = 0.01;
    ParticleSet ps = lattice_block(12, r, 0.4 * r, 3);
    for (const std::string& method : surfacer_names()) {
        SurfaceParams p;
        p.method = method;
        p.mesh_smoothing = 2;  // and the volume step after it
        p.keep_volume = true;
        TriangleMesh a, b;
        {
            tbb::global_control limit(tbb::global_control::max_allowed_parallelism, 1);
            a = surface_particles(ps, r, p);
        }
        {
            tbb::global_control limit(tbb::global_control::max_allowed_parallelism, 2);
            b = surface_particles(ps, r, p);
        }
        EXPECT_FALSE(a.empty());
        EXPECT_EQ(mesh_open_or_inconsistent_edges(a), 0u) << method;
        EXPECT_TRUE(a.positions == b.positions) << method;
        EXPECT_TRUE(a.triangles == b.triangles) << method;
    }
}

TEST(ParticleField, RejectsBadInput) {
    ParticleSet ps;
    ps.position.push_back(Vec3::Zero());
    SurfaceParams p;
    EXPECT_THROW(surface_particles(ps, 0.0, p), ConfigError);
    p.method = "nope";
    EXPECT_THROW(surface_particles(ps, 0.1, p), ConfigError);
    p.method = "metaball";
    ps.position[0].x() = std::nan("");
    EXPECT_THROW(surface_particles(ps, 0.1, p), NumericalError);
    EXPECT_TRUE(surface_particles(ParticleSet{}, 0.1, p).empty());
}

}  // namespace
}  // namespace tide::surfacing
