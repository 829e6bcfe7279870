// OpenVDB level sets of the liquids, read back with OpenVDB: one grid per fluid, named after
// it, a level set whose zero crossing is where the particles' spheres end.
#include <gtest/gtest.h>
#include <unistd.h>

#include <map>

#include "core/files.h"
#include "surfacing/vdb_level_set.h"

namespace tide::surfacing {
namespace {

/// A ball of particles of radius `r` on a lattice of `spacing`, with phase `phase`.
void add_ball(ParticleSet& p, const Vec3& centre, Real ball, Real spacing, Real r, int phase) {
    for (Real x = -ball; x <= ball; x += spacing)
        for (Real y = -ball; y <= ball; y += spacing)
            for (Real z = -ball; z <= ball; z += spacing) {
                if (Vec3(x, y, z).norm() > ball) continue;
                p.position.push_back(centre + Vec3(x, y, z));
                p.scalar("phase").push_back(Real(phase));
                p.scalar("radius").push_back(r);
            }
}

TEST(VdbExport, EachFluidIsALevelSetNamedAfterIt) {
    ParticleSet p;
    p.add_scalar("phase");
    p.add_scalar("radius");
    add_ball(p, Vec3(0, 0, 0), 0.1, 0.02, 0.01, 0);
    add_ball(p, Vec3(0.5, 0, 0), 0.06, 0.02, 0.01, 1);
    const auto dir = fs::temp_directory_path() / ("tide_vdb_" + std::to_string(::getpid()));
    fs::create_directories(dir);
    const auto file = dir / "fluids_0001.vdb";
    write_fluid_level_sets(file, p, {"white", "yolk", "empty"}, 0.004, 1.5, 1);

    std::map<std::string, VdbGridInfo> grids;  // the file keeps grids in its own order
    for (const auto& g : read_vdb_grids(file)) grids[g.name] = g;
    ASSERT_EQ(grids.size(), 3u);
    ASSERT_TRUE(grids.count("white") && grids.count("yolk") && grids.count("empty"));
    for (const auto& [name, g] : grids) {
        EXPECT_TRUE(g.level_set) << name;
        EXPECT_NEAR(g.voxel_size, 0.004, 1e-12) << name;
    }
    EXPECT_GT(grids["white"].active_voxels, grids["yolk"].active_voxels);  // the bigger ball
    EXPECT_EQ(grids["empty"].active_voxels, 0u);

    // Inside each ball negative, outside positive; the surface lies near the outer particles'
    // sphere ends (at most 0.1 + 1.5 x 0.01), give or take a voxel of smoothing.
    EXPECT_LT(sample_level_set(file, "white", Vec3(0, 0, 0)), 0);
    EXPECT_LT(sample_level_set(file, "white", Vec3(0.07, 0, 0)), 0);
    EXPECT_GT(sample_level_set(file, "white", Vec3(0.14, 0, 0)), 0);
    EXPECT_GT(sample_level_set(file, "white", Vec3(0.5, 0, 0)), 0);  // the other fluid
    EXPECT_LT(sample_level_set(file, "yolk", Vec3(0.5, 0, 0)), 0);
    EXPECT_FALSE(fs::exists(dir / ".fluids_0001.vdb.tmp"));
    EXPECT_THROW(read_vdb_grids(dir / "missing.vdb"), IoError);
    fs::remove_all(dir);
}

}  // namespace
}  // namespace tide::surfacing
