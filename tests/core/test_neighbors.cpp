#include <gtest/gtest.h>
#include <tbb/global_control.h>

#include <random>

#include "core/grid.h"
#include "core/neighbors.h"
#include "core/parallel.h"

namespace tide {
namespace {

/// Round-off of the build's Real: tolerances below scale with it (float and double builds).
constexpr double kEps = std::numeric_limits<Real>::epsilon();

std::vector<Vec3> random_points(std::size_t n, unsigned seed, Real extent) {
    std::mt19937 rng(seed);
    std::uniform_real_distribution<Real> u(0, extent);
    std::vector<Vec3> p(n);
    for (auto& x : p) x = Vec3(u(rng), u(rng), u(rng));
    return p;
}

TEST(NeighborGrid, MatchesBruteForceExactly) {
    // Cells of the radius (27 visited), of half of it (125, as SPH uses) and of a third.
    for (unsigned seed : {1u, 2u, 3u}) {
        auto pts = random_points(3000, seed, 1);
        pts.push_back(pts[5]);  // a duplicate point
        const Real radius = 0.07;
        const Real cell = radius / Real(seed);
        NeighborGrid grid;
        grid.build(pts, cell);
        std::vector<std::vector<std::uint32_t>> found(pts.size());
        parallel_for(0, pts.size(), [&](std::size_t i) {
            grid.for_each_neighbor(pts[i], radius,
                                   [&](std::uint32_t j, Real) { found[i].push_back(j); });
            std::sort(found[i].begin(), found[i].end());
        });
        for (std::size_t i = 0; i < pts.size(); ++i) {
            std::vector<std::uint32_t> brute;
            for (std::size_t j = 0; j < pts.size(); ++j)
                if ((pts[i] - pts[j]).squaredNorm() <= radius * radius)
                    brute.push_back(std::uint32_t(j));
            ASSERT_EQ(found[i], brute) << "point " << i << " seed " << seed;
        }
    }
}

TEST(NeighborGrid, BatchesAreAscendingSlotsWithTheirDistances) {
    // A dense cluster, so that some neighbourhoods take more than one batch.
    auto pts = random_points(4000, 7, Real(0.3));
    const Real radius = 0.1;  // about 600 neighbours
    NeighborGrid grid;
    grid.build(pts, radius / 2);
    const auto& sorted = grid.points_sorted();
    std::size_t batches = 0, queries = 0;
    for (std::size_t i = 0; i < pts.size(); i += 37, ++queries) {
        std::vector<std::uint32_t> slots;
        grid.for_each_neighbor_batch(
            pts[i], radius, [&](const std::uint32_t* slot, const Real* d2, std::uint32_t n) {
                ASSERT_LE(n, NeighborGrid::kBatch);
                ++batches;
                for (std::uint32_t k = 0; k < n; ++k) {
                    EXPECT_NEAR(d2[k], (sorted[slot[k]] - pts[i]).squaredNorm(),
                                8 * kEps * radius * radius);
                    slots.push_back(slot[k]);
                }
            });
        EXPECT_TRUE(std::is_sorted(slots.begin(), slots.end()));
        std::size_t brute = 0;
        for (const Vec3& q : pts) brute += (q - pts[i]).squaredNorm() <= radius * radius;
        EXPECT_EQ(slots.size(), brute) << "point " << i;
    }
    EXPECT_GT(batches, queries);  // the dense case was exercised
}

TEST(NeighborGrid, EveryPointsNeighboursAtOnceMatchBruteForce) {
    // Sparse and dense sets, cells of the radius and of half of it: each point is reported
    // once, with exactly its neighbours, ascending, and their distances.
    for (Real extent : {Real(1), Real(0.3)}) {
        auto pts = random_points(3000, 11, extent);
        pts.push_back(pts[9]);  // a duplicate point
        const Real radius = 0.07;
        for (Real cell : {radius, radius / 2}) {
            NeighborGrid grid;
            grid.build(pts, cell);
            const auto& sorted = grid.points_sorted();
            std::vector<std::vector<std::uint32_t>> found(pts.size());
            std::vector<int> calls(pts.size(), 0);
            grid.for_each_point_neighbors(radius, [&](std::size_t s, const std::uint32_t* slot,
                                                      const Real* d2, std::uint32_t n) {
                ++calls[s];
                for (std::uint32_t k = 0; k < n; ++k) {
                    EXPECT_NEAR(d2[k], (sorted[slot[k]] - sorted[s]).squaredNorm(),
                                8 * kEps * radius * radius)
                        << "slot " << s;
                    found[s].push_back(slot[k]);
                }
            });
            for (std::size_t s = 0; s < pts.size(); ++s) {
                ASSERT_EQ(calls[s], 1) << "slot " << s;
                ASSERT_TRUE(std::is_sorted(found[s].begin(), found[s].end()));
                std::vector<std::uint32_t> brute;
                for (std::size_t t = 0; t < pts.size(); ++t)
                    if ((sorted[s] - sorted[t]).squaredNorm() <= radius * radius)
                        brute.push_back(std::uint32_t(t));
                ASSERT_EQ(found[s], brute) << "slot " << s << " extent " << extent;
            }
        }
    }
}

TEST(NeighborGrid, QueriesOutsideTheBoundsAndEmptySets) {
    NeighborGrid grid;
    grid.build({}, 0.1);
    int n = 0;
    grid.for_each_neighbor(Vec3::Zero(), 0.1, [&](std::uint32_t, Real) { ++n; });
    EXPECT_EQ(n, 0);
    grid.build({Vec3(0, 0, 0), Vec3(0.05, 0, 0)}, 0.1);
    grid.for_each_neighbor(Vec3(-0.08, 0, 0), 0.1, [&](std::uint32_t, Real) { ++n; });
    EXPECT_EQ(n, 1);
    grid.for_each_neighbor(Vec3(5, 5, 5), 0.1, [&](std::uint32_t, Real) { ++n; });
    EXPECT_EQ(n, 1);
}

TEST(NeighborGrid, SortedOrderIsIndependentOfThreadCount) {
    auto pts = random_points(20000, 9, 2);
    NeighborGrid a, b;
    {
        tbb::global_control one(tbb::global_control::max_allowed_parallelism, 1);
        a.build(pts, 0.05);
    }
    b.build(pts, 0.05);
    EXPECT_EQ(a.sorted(), b.sorted());
}

TEST(NeighborGrid, RebuildingAfterAMoveEqualsAFreshBuild) {
    // A rebuild over as many points starts from the last order: its result must not.
    auto pts = random_points(20000, 4, 2);
    NeighborGrid kept;
    kept.build(pts, 0.05);
    std::mt19937 rng(5);
    std::normal_distribution<Real> step(0, 0.03);
    for (int round = 0; round < 3; ++round) {
        for (auto& x : pts) x += Vec3(step(rng), step(rng), step(rng));
        pts[round] = Vec3::Constant(3);  // one point far out: the bounds grow
        kept.build(pts, 0.05);
        NeighborGrid fresh;
        fresh.build(pts, 0.05);
        EXPECT_EQ(kept.sorted(), fresh.sorted()) << round;
        EXPECT_EQ(kept.points_sorted(), fresh.points_sorted()) << round;
        for (std::size_t i = 0; i < pts.size(); i += 97) {
            std::vector<std::uint32_t> a, b;
            kept.for_each_neighbor(pts[i], 0.05, [&](std::uint32_t j, Real) { a.push_back(j); });
            fresh.for_each_neighbor(pts[i], 0.05, [&](std::uint32_t j, Real) { b.push_back(j); });
            EXPECT_EQ(a, b) << round << " " << i;
        }
    }
}

TEST(NeighborGrid, NonFinitePointIsANumericalError) {
    NeighborGrid grid;
    grid.build(random_points(100, 6, 1), 0.1);
    std::vector<Vec3> pts{Vec3::Zero(), Vec3(std::nan(""), 0, 0)};
    EXPECT_THROW(grid.build(pts, 0.1), NumericalError);
    // and the grid is left empty, not half built
    EXPECT_TRUE(grid.sorted().empty());
    int n = 0;
    grid.for_each_neighbor(Vec3::Zero(), 0.1, [&](std::uint32_t, Real) { ++n; });
    EXPECT_EQ(n, 0);
}

TEST(ScalarGrid, TrilinearSampleReproducesLinearFields) {
    ScalarGrid<Real> g(Vec3i(5, 6, 7), Vec3(1, 2, 3), 0.5);
    for (int k = 0; k < 7; ++k)
        for (int j = 0; j < 6; ++j)
            for (int i = 0; i < 5; ++i) {
                Vec3 p = g.position(i, j, k);
                g(i, j, k) = 2 * p.x() - p.y() + 3 * p.z();
            }
    Vec3 p(1.7, 3.1, 5.2);
    EXPECT_NEAR(g.sample(p), 2 * 1.7 - 3.1 + 3 * 5.2, 64 * kEps * 16);
}

TEST(ScalarGrid, SplatIsTheAdjointOfSample) {
    // What a solid splats onto the faces and gathers back with sample() must conserve its
    // total: sum(splatted * g) = value * g.sample(p) for any g, inside the lattice and at
    // points clamped from outside it, and on a flat (one node thick) axis.
    for (const Vec3i dims : {Vec3i(5, 6, 7), Vec3i(4, 1, 3)}) {
        ScalarGrid<Real> g(dims, Vec3(1, 2, 3), 0.5), splatted(dims, Vec3(1, 2, 3), 0.5);
        for (std::size_t n = 0; n < g.size(); ++n) g.values()[n] = std::sin(Real(n) * Real(0.7));
        for (const Vec3& p : {Vec3(1.7, 3.1, 5.2), Vec3(0.2, 2.6, 3.0), Vec3(3.4, 9.0, 3.7)}) {
            std::fill(splatted.values().begin(), splatted.values().end(), Real(0));
            splatted.splat(p, Real(2.5));
            Real total = 0, dot = 0;
            for (std::size_t n = 0; n < g.size(); ++n) {
                total += splatted.values()[n];
                dot += splatted.values()[n] * g.values()[n];
            }
            EXPECT_NEAR(total, 2.5, 16 * kEps);
            EXPECT_NEAR(dot, 2.5 * g.sample(p), 64 * kEps);
        }
    }
}

TEST(MacGrid, FacesAreStaggeredAndDivergenceOfALinearFieldIsExact) {
    MacGrid mac(Vec3i(4, 4, 4), Vec3::Zero(), 0.25);
    EXPECT_EQ(mac.face(0).dims(), Vec3i(5, 4, 4));
    EXPECT_EQ(mac.face(1).origin(), Vec3(0.125, 0, 0.125));
    // u = x, v = 2y, w = -z: divergence 1 + 2 - 1 = 2 everywhere.
    for (int a = 0; a < 3; ++a) {
        auto& f = mac.face(a);
        const Real scale[3] = {1, 2, -1};
        for (int k = 0; k < f.dims().z(); ++k)
            for (int j = 0; j < f.dims().y(); ++j)
                for (int i = 0; i < f.dims().x(); ++i)
                    f(i, j, k) = scale[a] * f.position(i, j, k)[a];
    }
    for (int k = 0; k < 4; ++k)
        for (int j = 0; j < 4; ++j)
            for (int i = 0; i < 4; ++i) EXPECT_NEAR(mac.divergence(i, j, k), 2, 64 * kEps * 4);
    Vec3 v = mac.velocity(Vec3(0.4, 0.6, 0.3));
    EXPECT_NEAR(v.x(), 0.4, 16 * kEps);
    EXPECT_NEAR(v.y(), 1.2, 16 * kEps);
}

}  // namespace
}  // namespace tide
