#include <gtest/gtest.h>

#include <fstream>
#include <random>

#include "core/checkpoint.h"
#include "core/files.h"
#include "core/image.h"
#include "core/ply.h"

namespace tide {
namespace {

fs::path temp_dir(const std::string& name) {
    fs::path d = fs::temp_directory_path() / ("tide_test_" + name + "_" + std::to_string(getpid()));
    fs::remove_all(d);
    fs::create_directories(d);
    return d;
}

ParticleSet random_particles(std::size_t n) {
    std::mt19937 rng(3);
    std::uniform_real_distribution<float> u(-1, 1);
    ParticleSet p;
    p.resize(n);
    auto& v = p.add_vector("v");
    auto& density = p.add_scalar("density");
    for (std::size_t i = 0; i < n; ++i) {
        p.position[i] = Vec3(u(rng), u(rng), u(rng));
        v[i] = Vec3(u(rng), u(rng), u(rng));
        density[i] = Real(1000 + u(rng));
    }
    return p;
}

TEST(Ply, ParticlesRoundTripKeepsNamedAttributesAndComments) {
    auto dir = temp_dir("ply");
    ParticleSet p = random_particles(1000);
    PlyComments c;
    c.entries = {{"fluid", "0 liquid"}, {"time", "0.5"}};
    write_particles_ply(dir / "p.ply", p, c);
    PlyComments back_comments;
    ParticleSet q = read_particles_ply(dir / "p.ply", &back_comments);
    ASSERT_EQ(q.size(), p.size());
    ASSERT_TRUE(q.has_vector("v"));
    ASSERT_TRUE(q.has_scalar("density"));
    for (std::size_t i = 0; i < p.size(); ++i) {
        // Files store float32: exact for float-representable values.
        EXPECT_EQ(q.position[i].cast<float>(), p.position[i].cast<float>());
        EXPECT_EQ(q.vector("v")[i].cast<float>(), p.vector("v")[i].cast<float>());
        EXPECT_EQ(float(q.scalar("density")[i]), float(p.scalar("density")[i]));
    }
    EXPECT_EQ(back_comments.get("fluid"), "0 liquid");
    EXPECT_EQ(back_comments.get("time"), "0.5");
    std::string header = read_text_file(dir / "p.ply").substr(0, 300);
    EXPECT_NE(header.find("property float vx"), std::string::npos);
    EXPECT_NE(header.find("format binary_little_endian"), std::string::npos);
}

TEST(Ply, MeshRoundTripWithNormals) {
    auto dir = temp_dir("mesh");
    TriangleMesh m;
    m.positions = {{0, 0, 0}, {1, 0, 0}, {0, 1, 0}, {0, 0, 1}};
    m.normals = {{0, 0, 1}, {1, 0, 0}, {0, 1, 0}, {0, 0, 1}};
    m.triangles = {{0, 2, 1}, {0, 1, 3}, {0, 3, 2}, {1, 2, 3}};
    write_mesh_ply(dir / "m.ply", m);
    TriangleMesh q = read_mesh_ply(dir / "m.ply");
    EXPECT_EQ(q.positions, m.positions);
    EXPECT_EQ(q.normals, m.normals);
    EXPECT_EQ(q.triangles, m.triangles);
    EXPECT_TRUE(q.velocities.empty());
    // Vertex velocities (vx vy vz, for motion blur) go along when present.
    m.velocities = {{0.5f, 0, 0}, {0, -2, 0}, {0, 0, 3}, {1, 1, 1}};
    write_mesh_ply(dir / "moving.ply", m);
    q = read_mesh_ply(dir / "moving.ply");
    EXPECT_EQ(q.velocities, m.velocities);
    EXPECT_EQ(q.normals, m.normals);
}

TEST(Ply, ReadsAsciiPolygonsAndRejectsTruncatedFiles) {
    auto dir = temp_dir("ascii");
    std::ofstream(dir / "quad.ply") << "ply\nformat ascii 1.0\nelement vertex 4\n"
                                       "property float x\nproperty float y\nproperty float z\n"
                                       "element face 1\nproperty list uchar int vertex_indices\n"
                                       "end_header\n0 0 0\n1 0 0\n1 1 0\n0 1 0\n4 0 1 2 3\n";
    TriangleMesh q = read_mesh_ply(dir / "quad.ply");
    EXPECT_EQ(q.triangles.size(), 2u);
    ParticleSet p = random_particles(10);
    write_particles_ply(dir / "p.ply", p);
    std::string bytes = read_text_file(dir / "p.ply");
    std::ofstream(dir / "cut.ply", std::ios::binary) << bytes.substr(0, bytes.size() - 7);
    EXPECT_THROW(read_particles_ply(dir / "cut.ply"), IoError);
    EXPECT_THROW(read_particles_ply(dir / "absent.ply"), IoError);
}

TEST(Files, AtomicWriteLeavesOldFileIntactWhenTheWriterFails) {
    auto dir = temp_dir("atomic");
    write_text_atomic(dir / "a.txt", "first");
    EXPECT_THROW(write_file_atomic(dir / "a.txt",
                                   [](std::ostream& out) {
                                       out << "half";
                                       throw IoError("simulated crash mid-write");
                                   }),
                 IoError);
    EXPECT_EQ(read_text_file(dir / "a.txt"), "first");
    // No temporary is left behind.
    int files = 0;
    for (auto& e : fs::directory_iterator(dir)) files += e.is_regular_file();
    EXPECT_EQ(files, 1);
}

TEST(Files, UnwritableDestinationIsAnIoErrorNamingThePath) {
    // A path below a regular file cannot be created, even by root.
    auto dir = temp_dir("unwritable");
    write_text_atomic(dir / "plain", "x");
    try {
        write_text_atomic(dir / "plain" / "a.txt", "x");
        FAIL() << "no error";
    } catch (const IoError& e) {
        EXPECT_NE(std::string(e.what()).find("plain/a.txt"), std::string::npos) << e.what();
    }
    EXPECT_THROW(ensure_directory(dir / "plain" / "sub"), IoError);
}

TEST(Files, HashesAreStableAndContentSensitive) {
    EXPECT_EQ(hash_string("tide"), hash_string("tide"));
    EXPECT_NE(hash_string("tide"), hash_string("tidf"));
    EXPECT_EQ(hash_string("").size(), 16u);
    EXPECT_EQ(frame_path("out", "frame", 7, "png"), fs::path("out/frame_0007.png"));
}

TEST(Image, PngRoundTripAndComparison) {
    auto dir = temp_dir("png");
    Image img(17, 9);
    for (std::size_t i = 0; i < img.rgba.size(); ++i) img.rgba[i] = std::uint8_t(i * 7);
    write_png(dir / "i.png", img);
    Image back = read_png(dir / "i.png");
    EXPECT_EQ(back.rgba, img.rgba);
    back.pixel(3, 4)[1] ^= 0x40;
    ImageDifference d = compare_images(img, back, 8);
    EXPECT_EQ(d.max_difference, 64);
    EXPECT_NEAR(d.fraction_above, 1.0 / (17 * 9), 1e-12);
}

TEST(Checkpoint, ParticleSetRoundTripIsExact) {
    ParticleSet p = random_particles(257);
    std::stringstream s;
    CheckpointWriter w(s);
    w.pod(Real(1.25));
    w.particles(p);
    CheckpointReader r(s);
    EXPECT_EQ(r.pod<Real>(), Real(1.25));
    ParticleSet q = r.particles();
    EXPECT_EQ(q.position, p.position);
    EXPECT_EQ(q.vector("v"), p.vector("v"));
    EXPECT_EQ(q.scalar("density"), p.scalar("density"));
    std::stringstream cut(s.str().substr(0, 100));
    CheckpointReader rc(cut);
    EXPECT_THROW(
        {
            rc.pod<Real>();
            rc.particles();
        },
        IoError);
}

}  // namespace
}  // namespace tide

namespace tide {
namespace {

TEST(ParticleSet, AnAttributeStaysValidWhileOthersAreAdded) {
    ParticleSet p;
    p.position.resize(3, Vec3::Zero());
    auto& first = p.add_scalar("phase");
    for (int k = 0; k < 20; ++k) p.add_scalar("extra" + std::to_string(k));
    auto& v = p.add_vector("v");
    first[2] = 7;
    v[1] = Vec3(1, 2, 3);
    for (int k = 0; k < 20; ++k) p.add_vector("w" + std::to_string(k));
    EXPECT_EQ(p.scalar("phase")[2], 7);
    EXPECT_EQ(p.vector("v")[1], Vec3(1, 2, 3));
}

}  // namespace
}  // namespace tide
