// Base64 and the VTU particle caches: what goes in comes back, attribute by attribute.
#include <gtest/gtest.h>

#include <random>

#include "core/base64.h"
#include "core/files.h"
#include "core/vtu.h"

namespace tide {
namespace {

TEST(Base64, EncodesTheRfc4648VectorsAndDecodesAnyBytesBack) {
    const std::pair<const char*, const char*> vectors[] = {
        {"", ""}, {"f", "Zg=="}, {"fo", "Zm8="}, {"foo", "Zm9v"}, {"foobar", "Zm9vYmFy"}};
    for (const auto& [plain, coded] : vectors) {
        EXPECT_EQ(base64_encode(plain), coded);
        EXPECT_EQ(base64_decode(coded), plain);
    }
    std::mt19937 rng(7);
    for (int n : {1, 2, 3, 100, 1001}) {
        std::string bytes(std::size_t(n), '\0');
        for (char& c : bytes) c = char(rng() & 0xff);
        EXPECT_EQ(base64_decode(base64_encode(bytes)), bytes) << n;
    }
    EXPECT_THROW(base64_decode("Zm9v*"), IoError);
}

ParticleSet sample_particles(std::size_t n) {
    ParticleSet p;
    std::mt19937 rng(3);
    std::uniform_real_distribution<double> u(-1, 1);
    p.resize(n);
    auto& v = p.add_vector("v");
    auto& phase = p.add_scalar("phase");
    auto& radius = p.add_scalar("radius");
    for (std::size_t i = 0; i < n; ++i) {
        p.position[i] = Vec3(Real(u(rng)), Real(u(rng)), Real(u(rng)));
        v[i] = Vec3(Real(u(rng)), Real(10 * u(rng)), Real(0));
        phase[i] = Real(i % 2);
        radius[i] = Real(0.005);
    }
    return p;
}

TEST(Vtu, ParticlesReadBackWithEveryNamedAttribute) {
    const auto dir = fs::temp_directory_path() / ("tide_vtu_" + std::to_string(::getpid()));
    fs::create_directories(dir);
    const ParticleSet p = sample_particles(257);
    write_particles_vtu(dir / "particles_0001.vtu", p, {{"fluid", "0 white"}, {"fluid", "1 yolk"}});
    const ParticleSet q = read_particles_vtu(dir / "particles_0001.vtu");
    ASSERT_EQ(q.size(), p.size());
    ASSERT_TRUE(q.has_vector("v") && q.has_scalar("phase") && q.has_scalar("radius"));
    for (std::size_t i = 0; i < p.size(); ++i) {
        EXPECT_LT((q.position[i] - p.position[i]).norm(), 1e-6);  // Float32 in the file
        EXPECT_LT((q.vector("v")[i] - p.vector("v")[i]).norm(), 1e-5);
        EXPECT_EQ(q.scalar("phase")[i], p.scalar("phase")[i]);
    }
    const std::string xml = read_text_file(dir / "particles_0001.vtu");
    EXPECT_NE(xml.find("NumberOfCells=\"257\""), std::string::npos);  // one vertex per particle
    EXPECT_NE(xml.find("<!-- fluid 1 yolk -->"), std::string::npos);

    write_pvd(dir / "particles.pvd", {{0.0, "particles_0001.vtu"}, {0.04, "particles_0002.vtu"}});
    const std::string pvd = read_text_file(dir / "particles.pvd");
    EXPECT_NE(pvd.find("timestep=\"0.04\" part=\"0\" file=\"particles_0002.vtu\""),
              std::string::npos);

    write_text_atomic(dir / "bad.vtu", "<VTKFile><Piece NumberOfPoints=\"3\"></Piece></VTKFile>");
    EXPECT_THROW(read_particles_vtu(dir / "bad.vtu"), IoError);
    fs::remove_all(dir);
}

}  // namespace
}  // namespace tide
