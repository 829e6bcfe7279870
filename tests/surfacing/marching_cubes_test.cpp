// Marching cubes: analytic areas and volumes, closedness and orientation on every case and on
// noise, topology (Euler characteristic), boundary handling and thread independence.
#include "surfacing/marching_cubes.h"

#include <gtest/gtest.h>
#include <tbb/global_control.h>

#include <cmath>
#include <numbers>
#include <random>

namespace tide::surfacing {
namespace {

template <class F>
ScalarGrid<float> sample(int n, Real h, Vec3 origin, F&& f) {
    ScalarGrid<float> g(Vec3i(n, n, n), origin, h);
    for (int k = 0; k < n; ++k)
        for (int j = 0; j < n; ++j)
            for (int i = 0; i < n; ++i) g(i, j, k) = float(f(g.position(i, j, k)));
    return g;
}

long euler_characteristic(const TriangleMesh& m) {
    // Closed surface: every edge in two triangles, so E = 3F / 2.
    return long(m.positions.size()) - long(3 * m.triangles.size() / 2) + long(m.triangles.size());
}

void expect_closed(const TriangleMesh& m, const std::string& what) {
    EXPECT_EQ(mesh_open_or_inconsistent_edges(m), 0u) << what;
    EXPECT_EQ(m.normals.size(), m.positions.size()) << what;
    // Welded: every vertex is used.
    std::vector<char> used(m.positions.size(), 0);
    for (const Tri& t : m.triangles)
        for (int c = 0; c < 3; ++c) used[t[c]] = 1;
    EXPECT_EQ(std::count(used.begin(), used.end(), 0), 0) << what;
}

TEST(MarchingCubes, CaseTableClosesEveryConfiguration) {
    // A 2^3 grid is one cube plus the virtual padding: all 256 configurations appear.
    for (int config = 0; config < 256; ++config) {
        ScalarGrid<float> g(Vec3i(2, 2, 2), Vec3::Zero(), 1);
        for (int c = 0; c < 8; ++c) g(c & 1, (c >> 1) & 1, c >> 2) = (config >> c) & 1 ? 1.f : -1.f;
        TriangleMesh m = marching_cubes(g, 0);
        expect_closed(m, "configuration " + std::to_string(config));
        if (config) {
            EXPECT_GT(mesh_volume(m), 0) << "configuration " << config;
        }
        // Each connected inside component is a sphere: chi = 2 per component, so even.
        EXPECT_EQ(euler_characteristic(m) % 2, 0) << "configuration " << config;
        const auto tris = marching_cubes_case(config);
        EXPECT_EQ(tris.empty(), config == 0 || config == 255) << config;
    }
}

TEST(MarchingCubes, SphereAreaAndVolumeWithinOnePercent) {
    const Real r = 0.4, h = 1.0 / 63;
    const Vec3 c(0.5, 0.5, 0.5);
    auto g = sample(64, h, Vec3::Zero(), [&](const Vec3& p) { return r - (p - c).norm(); });
    TriangleMesh m = marching_cubes(g, 0);
    expect_closed(m, "sphere");
    const double pi = std::numbers::pi;
    EXPECT_NEAR(mesh_area(m) / (4 * pi * r * r), 1.0, 0.01);
    EXPECT_NEAR(mesh_volume(m) / (4.0 / 3 * pi * r * r * r), 1.0, 0.01);
    EXPECT_EQ(euler_characteristic(m), 2);
    // Normals point outward and match the analytic ones.
    double worst = 1;
    for (std::size_t v = 0; v < m.positions.size(); ++v) {
        Vec3f radial = (m.positions[v] - c.cast<float>()).normalized();
        worst = std::min(worst, double(radial.dot(m.normals[v])));
    }
    EXPECT_GT(worst, 0.99);
}

TEST(MarchingCubes, NoiseFieldsAreClosedAndOriented) {
    for (int seed = 0; seed < 40; ++seed) {
        std::mt19937 rng(seed);
        std::uniform_real_distribution<float> u(-1, 1);
        const int n = 6 + seed % 7;
        ScalarGrid<float> g(Vec3i(n, n + 1, n + 2), Vec3(0.1, -0.2, 0.3), 0.5);
        for (float& v : g.values()) v = u(rng);
        TriangleMesh m = marching_cubes(g, seed % 3 == 0 ? 0.3f : 0.f);
        ASSERT_FALSE(m.empty());
        expect_closed(m, "seed " + std::to_string(seed));
        EXPECT_GT(mesh_volume(m), 0) << "seed " << seed;
        EXPECT_EQ(euler_characteristic(m) % 2, 0) << "seed " << seed;
    }
}

TEST(MarchingCubes, FieldTouchingTheBoundaryIsClosed) {
    // A sphere centred on a grid corner, and a grid that is inside everywhere.
    auto g = sample(20, 0.1, Vec3::Zero(), [](const Vec3& p) { return 1.2 - p.norm(); });
    TriangleMesh m = marching_cubes(g, 0);
    expect_closed(m, "corner sphere");
    EXPECT_GT(mesh_volume(m), 0);
    EXPECT_EQ(euler_characteristic(m), 2);

    ScalarGrid<float> full(Vec3i(5, 6, 7), Vec3::Zero(), 1, 1.f);
    TriangleMesh box = marching_cubes(full, 0);
    expect_closed(box, "full grid");
    EXPECT_EQ(euler_characteristic(box), 2);
    // Closed half a voxel outside the nodes, with bevelled box edges: slightly below 5*6*7.
    EXPECT_LT(mesh_volume(box), 5.0 * 6 * 7);
    EXPECT_GT(mesh_volume(box), 4.0 * 5 * 6);
}

TEST(MarchingCubes, TorusHasGenusOne) {
    const Real R = 0.3, r = 0.12, h = 1.0 / 47;
    auto g = sample(48, h, Vec3::Zero(), [&](const Vec3& p) {
        Vec3 q = p - Vec3(0.5, 0.5, 0.5);
        Real ring = std::hypot(q.x(), q.y()) - R;
        return r - std::hypot(ring, q.z());
    });
    TriangleMesh m = marching_cubes(g, 0);
    expect_closed(m, "torus");
    EXPECT_EQ(euler_characteristic(m), 0);
    const double pi = std::numbers::pi;
    EXPECT_NEAR(mesh_volume(m) / (2 * pi * pi * R * r * r), 1.0, 0.02);
}

TEST(MarchingCubes, EmptyAndFullFields) {
    ScalarGrid<float> g(Vec3i(4, 4, 4), Vec3::Zero(), 1, -1.f);
    EXPECT_TRUE(marching_cubes(g, 0).empty());
    // Values equal to iso are outside.
    EXPECT_TRUE(marching_cubes(g, -1.f).empty());
}

TEST(MarchingCubes, SameResultWithOneAndTwoThreads) {
    std::mt19937 rng(7);
    std::uniform_real_distribution<float> u(-1, 1);
    ScalarGrid<float> g(Vec3i(40, 37, 45), Vec3::Zero(), 0.1);
    for (float& v : g.values()) v = u(rng);
    TriangleMesh a, b;
    {
        tbb::global_control limit(tbb::global_control::max_allowed_parallelism, 1);
        a = marching_cubes(g, 0.1f);
    }
    {
        tbb::global_control limit(tbb::global_control::max_allowed_parallelism, 2);
        b = marching_cubes(g, 0.1f);
    }
    ASSERT_EQ(a.positions.size(), b.positions.size());
    ASSERT_EQ(a.triangles.size(), b.triangles.size());
    EXPECT_TRUE(a.positions == b.positions);
    EXPECT_TRUE(a.normals == b.normals);
    EXPECT_TRUE(a.triangles == b.triangles);
    expect_closed(a, "noise 40x37x45");
}

}  // namespace
}  // namespace tide::surfacing
