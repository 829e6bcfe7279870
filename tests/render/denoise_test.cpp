/// The path tracer's feature layers against a scene whose answers are known (a diffuse sphere
/// on the ground, and the same sphere behind a glass slab), the multi-layer EXR file they go
/// into, and the denoiser's gain against a many-sample reference.
#include "render/denoise.h"

#include <gtest/gtest.h>
#include <tbb/global_control.h>

#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>

#include "core/error.h"
#include "core/image.h"
#include "core/mesh.h"
#include "render/embree/embree_backend.h"
#include "render/embree/path_tracer.h"
#include "render/render.h"

namespace tide::render {
namespace {

bool have_embree() {
    const auto names = backend_names();
    return std::find(names.begin(), names.end(), "embree") != names.end();
}

#define REQUIRE_EMBREE() \
    if (!have_embree()) GTEST_SKIP() << "this build has no Embree backend"

/// A red diffuse sphere of radius 0.5 at the origin on a ground at y = -0.5, seen from +z
/// at 3 m, lit by an area light; `glass` puts a clear slab between camera and sphere.
struct SphereScene {
    TriangleMesh sphere = icosphere_mesh(Vec3f(0, 0, 0), 0.5f, 5);
    TriangleMesh slab = box_mesh(Vec3f(-2, -0.45f, 1.2f), Vec3f(2, 2, 1.3f));
    RenderScene scene;
    explicit SphereScene(bool glass = false) {
        scene.camera.eye = Vec3(0, 0, 3);
        scene.camera.look_at = Vec3(0, 0, 0);
        scene.camera.fov_deg = 40;
        scene.ground = true;
        scene.ground_height = -0.5;
        scene.background = Vec3(0.6, 0.7, 0.8);
        Light area{LightType::area, Vec3(1, 2.5, 2), Vec3(1, 1, 1), 30};
        area.direction = Vec3(-0.3, -1, -0.6).normalized();
        scene.lights = {area};
        Material red;
        red.type = MaterialType::diffuse;
        red.color = Vec3(0.8, 0.1, 0.1);
        scene.objects.push_back({"ball", &sphere, red, true});
        if (glass) {
            Material clear;
            clear.type = MaterialType::dielectric;
            clear.ior = 1.5;
            scene.objects.push_back({"slab", &slab, clear, true});
        }
    }
};

RenderSettings settings(int w, int h, int samples) {
    RenderSettings s;
    s.width = w, s.height = h, s.samples = samples;
    s.tone_map = ToneMap::linear;
    s.features = true;
    return s;
}

TEST(FeatureLayers, HoldTheSpheresNormalDepthAlbedoAndObject) {
    REQUIRE_EMBREE();
    const SphereScene s;
    const RenderSettings st = settings(64, 48, 4);
    EmbreeBackend backend;
    backend.render(s.scene, st);
    const FeatureLayers& f = *backend.features();
    const embree::PathTracer tracer(s.scene, st);
    int sphere = 0, ground = 0, sky = 0;
    for (int y = 0; y < st.height; ++y)
        for (int x = 0; x < st.width; ++x) {
            // Pixels whose whole footprint sees one thing (no partial coverage).
            int kinds[4], k = 0;
            for (float dy : {0.0f, 1.0f})
                for (float dx : {0.0f, 1.0f}) {
                    const auto hit =
                        tracer.first_hit(tracer.camera_ray(float(x) + dx, float(y) + dy, 0, 0));
                    kinds[k++] = !hit.hit ? 0 : hit.object == 0 ? 1 : hit.object == -1 ? -1 : 9;
                }
            if (kinds[0] != kinds[1] || kinds[0] != kinds[2] || kinds[0] != kinds[3]) continue;
            const std::size_t p = std::size_t(y) * std::size_t(st.width) + std::size_t(x);
            const Vec3f albedo(f.albedo[3 * p], f.albedo[3 * p + 1], f.albedo[3 * p + 2]);
            const Vec3f normal(f.normal[3 * p], f.normal[3 * p + 1], f.normal[3 * p + 2]);
            const auto centre =
                tracer.first_hit(tracer.camera_ray(float(x) + 0.5f, float(y) + 0.5f, 0, 0));
            // (the depth is one sample's, somewhere in the pixel: within the corners' range)
            float nearest = 1e30f, farthest = 0;
            for (float dy : {0.0f, 1.0f})
                for (float dx : {0.0f, 1.0f}) {
                    const auto hit =
                        tracer.first_hit(tracer.camera_ray(float(x) + dx, float(y) + dy, 0, 0));
                    nearest = std::min(nearest, 3 - hit.position.z());
                    farthest = std::max(farthest, 3 - hit.position.z());
                }
            if (kinds[0] == 1) {
                ++sphere;
                // The sphere's outward normal at the centre's hit, and its depth along the
                // view axis (the camera looks down -z from z = 3).
                const Vec3f expected = centre.position.normalized();
                EXPECT_GT(normal.dot(expected), 0.995f) << x << "," << y;
                EXPECT_GE(f.depth[p], nearest - 1e-3f) << x << "," << y;
                EXPECT_LE(f.depth[p], farthest + 1e-3f) << x << "," << y;
                EXPECT_LT((albedo - Vec3f(0.8f, 0.1f, 0.1f)).norm(), 1e-5f);
                EXPECT_EQ(f.object_id[p], 1);
            } else if (kinds[0] == -1) {
                ++ground;
                EXPECT_GT(normal.y(), 0.9999f);
                EXPECT_EQ(f.object_id[p], -1);
                EXPECT_GE(f.depth[p], nearest - 1e-3f) << x << "," << y;
                EXPECT_LE(f.depth[p], farthest + 1e-3f) << x << "," << y;
            } else if (kinds[0] == 0) {
                ++sky;
                EXPECT_EQ(normal.norm(), 0);
                EXPECT_TRUE(std::isinf(f.depth[p]));
                EXPECT_EQ(f.object_id[p], 0);
                EXPECT_LT((albedo - Vec3f(0.6f, 0.7f, 0.8f)).norm(), 1e-5f);
            }
        }
    EXPECT_GT(sphere, 200);
    EXPECT_GT(ground, 200);
    EXPECT_GT(sky, 200);
}

TEST(FeatureLayers, SeeTheSphereThroughGlass) {
    // Behind a clear slab the albedo and normal are the sphere's (the denoiser's guides),
    // while depth and object are the slab's, the first surface the camera meets.
    REQUIRE_EMBREE();
    const SphereScene s(/*glass=*/true);
    const RenderSettings st = settings(64, 48, 16);
    EmbreeBackend backend;
    backend.render(s.scene, st);
    const FeatureLayers& f = *backend.features();
    const std::size_t p =
        std::size_t(st.height / 2) * std::size_t(st.width) + std::size_t(st.width / 2);
    EXPECT_EQ(f.object_id[p], 2);
    EXPECT_NEAR(f.depth[p], 3 - 1.3, 0.01);
    // (most paths refract through to the ball; a few reflect off the slab to the sky)
    EXPECT_GT(f.albedo[3 * p], 0.6f);
    EXPECT_LT(f.albedo[3 * p + 1], 0.3f);
    EXPECT_GT(f.normal[3 * p + 2], 0.95f);
}

TEST(Denoise, SixteenSamplesFilteredHalveTheErrorAndSharpenTheEdges) {
    // relMSE against a 1024-sample film of the same frame, over all pixels and over the 5 %
    // on the reference's sharpest edges (the ball's silhouette and contact shadow, the
    // horizon): filtering 16 samples must at least halve the first and lower the second.
    REQUIRE_EMBREE();
    const SphereScene s;
    auto film = [&](int samples, bool filtered) {
        RenderSettings st = settings(128, 96, samples);
        st.denoise = filtered;
        st.seed = std::uint64_t(samples);
        EmbreeBackend backend;
        backend.render(s.scene, st);
        return *backend.linear();
    };
    const LinearImage reference = film(1024, false);
    const LinearImage noisy = film(16, false), denoised = film(16, true), better = film(64, false);
    const std::vector<char> edges = edge_pixels(reference, 0.05);
    const double e16 = relative_mse(noisy, reference), e64 = relative_mse(better, reference),
                 e16d = relative_mse(denoised, reference);
    const double edge16 = relative_mse(noisy, reference, &edges),
                 edge64 = relative_mse(better, reference, &edges),
                 edge16d = relative_mse(denoised, reference, &edges);
    std::printf(
        "[ info ] relMSE: 16 spp %.5f, 64 spp %.5f, 16 spp denoised %.5f; on edges 16 spp "
        "%.5f, 64 spp %.5f, 16 spp denoised %.5f\n",
        e16, e64, e16d, edge16, edge64, edge16d);
    // (measured: 16 spp 0.00210, denoised 0.00075, 64 spp 0.00056; on the edges 0.0114,
    // 0.0067 and 0.0030: on a frame this small the filter's reach is a large part of the
    // picture, and it does not reach 64 samples here; docs/render.md has the full frames)
    EXPECT_LT(e16d, 0.5 * e16);
    EXPECT_LT(edge16d, 0.8 * edge16);
}

TEST(Denoise, IsTheSameOnAnyNumberOfThreads) {
    REQUIRE_EMBREE();
    const SphereScene s;
    RenderSettings st = settings(48, 32, 4);
    st.denoise = true;
    EmbreeBackend one, two;
    Image a;
    {
        const tbb::global_control alone(tbb::global_control::max_allowed_parallelism, 1);
        a = one.render(s.scene, st);
    }
    const tbb::global_control pair(tbb::global_control::max_allowed_parallelism, 2);
    EXPECT_EQ(two.render(s.scene, st).rgba, a.rgba);
}

TEST(Denoise, LeavesAFlatNoiselessFilmAsItIs) {
    LinearImage image;
    image.width = 16, image.height = 8;
    image.rgb.assign(16 * 8 * 3, 0.4f);
    FeatureLayers f;
    f.albedo.assign(16 * 8 * 3, 0.5f);
    f.normal.assign(16 * 8 * 3, 0.0f);
    for (std::size_t p = 0; p < 16 * 8; ++p) f.normal[3 * p + 1] = 1;
    f.variance.assign(16 * 8, 0.0f);
    f.object_id.assign(16 * 8, 1.0f);
    LinearImage out = image;
    denoise(out, f, 16);
    for (std::size_t i = 0; i < out.rgb.size(); ++i) EXPECT_FLOAT_EQ(out.rgb[i], 0.4f);
    f.variance.pop_back();
    EXPECT_THROW(denoise(out, f, 16), ConfigError);
}

TEST(Exr, LayersReadBackByName) {
    // A beauty and an albedo layer in one file, each read back as RGB by ffmpeg's EXR
    // decoder (its `layer` option picks "albedo.R/G/B").
    if (std::system("ffmpeg -version > /dev/null 2>&1") != 0)
        GTEST_SKIP() << "no ffmpeg to read EXR";
    const int w = 5, h = 3;
    std::vector<float> rgb(std::size_t(w) * h * 3), albedo(rgb.size()), z(std::size_t(w) * h);
    for (std::size_t i = 0; i < rgb.size(); ++i) rgb[i] = 0.01f * float(i), albedo[i] = 1 - rgb[i];
    const auto dir = std::filesystem::path(::testing::TempDir());
    write_exr(dir / "layers.exr", w, h,
              {{"R", rgb.data(), 3},
               {"G", rgb.data() + 1, 3},
               {"B", rgb.data() + 2, 3},
               {"albedo.R", albedo.data(), 3},
               {"albedo.G", albedo.data() + 1, 3},
               {"albedo.B", albedo.data() + 2, 3},
               {"Z", z.data(), 1}});
    auto read = [&](const std::string& layer) {
        const std::string cmd = "ffmpeg -loglevel error -y " +
                                (layer.empty() ? "" : "-layer " + layer + " ") + "-i " +
                                (dir / "layers.exr").string() + " -f rawvideo -pix_fmt gbrpf32le " +
                                (dir / "layers.raw").string();
        EXPECT_EQ(std::system(cmd.c_str()), 0);
        std::ifstream in(dir / "layers.raw", std::ios::binary);
        std::vector<float> planes(rgb.size());
        in.read(reinterpret_cast<char*>(planes.data()), std::streamsize(planes.size() * 4));
        EXPECT_TRUE(in);
        return planes;
    };
    const int plane_of[3] = {2, 0, 1};  // gbrp: G, then B, then R
    for (const auto& [layer, values] :
         {std::pair<std::string, const std::vector<float>*>{"", &rgb}, {"albedo", &albedo}}) {
        const std::vector<float> planes = read(layer);
        for (int c = 0; c < 3; ++c)
            for (int p = 0; p < w * h; ++p)
                EXPECT_FLOAT_EQ(planes[std::size_t(plane_of[c] * w * h + p)],
                                (*values)[std::size_t(p) * 3 + std::size_t(c)])
                    << layer;
    }
    EXPECT_THROW(write_exr(dir / "twice.exr", w, h, {{"R", rgb.data(), 3}, {"R", rgb.data(), 3}}),
                 IoError);
}

}  // namespace
}  // namespace tide::render
