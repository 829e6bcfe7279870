/// Image tests of the OSMesa backend: a golden image with a pixel-count tolerance, and
/// analytic checks (silhouette area, shadow position) that do not depend on a stored file.
#include <gtest/gtest.h>
#include <unistd.h>

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <map>
#include <sstream>
#include <string>
#include <utility>

#include "core/error.h"
#include "core/image.h"
#include "core/mesh.h"
#include "render/render.h"

namespace tide::render {
namespace {

// ---------------------------------------------------------------------------------------------
// Helpers: geometry, PPM files, image comparison, projection.

std::array<int, 3> pixel(const Image& img, int x, int y) {
    const std::uint8_t* p = &img.rgba[(std::size_t(y) * img.width + x) * 4];
    return {p[0], p[1], p[2]};
}

/// Mean Rec. 709 luma of the (2r+1)^2 block around (x, y), on the 8-bit values.
double luma(const Image& img, int x, int y, int r = 1) {
    double sum = 0;
    int n = 0;
    for (int dy = -r; dy <= r; ++dy)
        for (int dx = -r; dx <= r; ++dx) {
            auto p = pixel(img, x + dx, y + dy);
            sum += 0.2126 * p[0] + 0.7152 * p[1] + 0.0722 * p[2];
            ++n;
        }
    return sum / n;
}

/// Pinhole projection of a world point to (column, row) with rows top to bottom, written
/// independently of the backend from the Camera's definition.
Eigen::Vector2d project(const Camera& cam, int w, int h, const Vec3& p) {
    Eigen::Vector3d eye = cam.eye.cast<double>(), fwd = (cam.look_at - cam.eye).cast<double>();
    fwd.normalize();
    Eigen::Vector3d right = fwd.cross(cam.up.cast<double>()).normalized();
    Eigen::Vector3d up = right.cross(fwd);
    Eigen::Vector3d d = p.cast<double>() - eye;
    double t = std::tan(cam.fov_deg * M_PI / 360.0), aspect = double(w) / h;
    double x = d.dot(right) / (d.dot(fwd) * t * aspect), y = d.dot(up) / (d.dot(fwd) * t);
    return {(x + 1) / 2 * w, (1 - y) / 2 * h};
}

bool have_osmesa() {
    auto names = backend_names();
    return std::find(names.begin(), names.end(), "osmesa") != names.end();
}

// ---------------------------------------------------------------------------------------------
// The test scene: a sphere floating above the ground, lit from the camera's left so its
// shadow falls to the right, where the camera sees it.

const Vec3 kSphereCenter(0.5, 0.45, 0.5);
constexpr float kSphereRadius = 0.3f;

const TriangleMesh& sphere_mesh() {
    static const TriangleMesh m = icosphere_mesh(kSphereCenter.cast<float>(), kSphereRadius, 5);
    return m;
}

RenderScene test_scene(const TriangleMesh& mesh) {
    RenderScene s;  // default camera: eye (2, 1.5, 2.5) looking at (0.5, 0.3, 0.5)
    s.lights.push_back(Light{LightType::point, Vec3(-1.9, 2.5, 2.3), Vec3(1, 1, 1), 1});
    Object o;
    o.name = "sphere";
    o.mesh = &mesh;
    o.closed = true;
    s.objects.push_back(o);
    return s;
}

RenderSettings reference_settings() {
    RenderSettings r;
    r.width = 320;
    r.height = 180;
    r.samples = 4;
    return r;
}

const char* const kThreadDumpEnv = "TIDE_OSMESA_THREAD_TEST_OUTPUT";

// When ThreadCountDoesNotChangeTheImage re-runs this executable with LP_NUM_THREADS=1, the
// child renders the reference scene here, before any test, and exits. A fresh process is
// needed because llvmpipe reads LP_NUM_THREADS only once per process.
[[maybe_unused]] const bool kThreadChildDone = [] {
    const char* out = std::getenv(kThreadDumpEnv);
    if (out == nullptr) return false;
    int rc = 0;
    try {
        auto backend = make_backend("osmesa");
        RenderSettings r = reference_settings();
        r.threads = 1;
        write_png(out, backend->render(test_scene(sphere_mesh()), r));
    } catch (const std::exception& e) {
        std::fprintf(stderr, "thread test child: %s\n", e.what());
        rc = 1;
    }
    std::exit(rc);
}();

class OsmesaRender : public testing::Test {
  protected:
    void SetUp() override {
        if (!have_osmesa()) GTEST_SKIP() << "this build has no OSMesa backend";
        backend_ = make_backend("osmesa");
    }
    std::unique_ptr<Backend> backend_;
};

// ---------------------------------------------------------------------------------------------
// Tests

// Golden image. Tolerance: at most 0.5 % of the pixels may differ by more than 8/255 in a
// channel, which absorbs Mesa/LLVM rounding changes but not a moved shadow or a changed
// shading model. TIDE_UPDATE_REFERENCES=1 rewrites the reference instead of comparing.
TEST_F(OsmesaRender, MatchesReferenceImage) {
    const std::string ref = std::string(TIDE_TEST_DATA) + "/osmesa_reference.png";
    Image img = backend_->render(test_scene(sphere_mesh()), reference_settings());
    ASSERT_EQ(img.width, 320);
    ASSERT_EQ(img.height, 180);
    ASSERT_EQ(img.rgba.size(), 320u * 180u * 4u);
    for (std::size_t i = 3; i < img.rgba.size(); i += 4) ASSERT_EQ(img.rgba[i], 255) << "alpha";

    const char* update = std::getenv("TIDE_UPDATE_REFERENCES");
    if (update != nullptr && std::string(update) == "1") {
        write_png(ref, img);
        GTEST_SKIP() << "rewrote " << ref;
    }
    Image expected = read_png(ref);
    ASSERT_EQ(expected.width, img.width);
    ASSERT_EQ(expected.height, img.height);
    ImageDifference d = compare_images(img, expected, 8);
    const std::size_t allowed = img.rgba.size() / 4 / 200;  // 0.5 %
    if (d.pixels_above > allowed) write_png(::testing::TempDir() + "osmesa_actual.png", img);
    EXPECT_LE(d.pixels_above, allowed)
        << "max channel difference " << d.max_difference << "; actual image written to "
        << ::testing::TempDir() << "osmesa_actual.png; rerun with TIDE_UPDATE_REFERENCES=1 "
        << "if the change is intended";
}

TEST_F(OsmesaRender, RenderingTwiceGivesTheSameImage) {
    RenderScene s = test_scene(sphere_mesh());
    Image a = backend_->render(s, reference_settings());
    RenderSettings other = reference_settings();
    other.width = 100, other.height = 77, other.samples = 1;  // rebuilds the render targets
    Image b = backend_->render(s, other);
    EXPECT_EQ(b.width, 100);
    EXPECT_EQ(b.rgba.size(), 100u * 77u * 4u);
    Image c = backend_->render(s, reference_settings());
    EXPECT_EQ(a.rgba, c.rgba);
}

// The sphere's silhouette, seen along the axis through its centre, is a disk of angular
// radius asin(r / d); its area in pixels follows from the focal length.
TEST_F(OsmesaRender, SilhouetteMatchesProjectedDiskArea) {
    RenderScene s = test_scene(sphere_mesh());
    s.ground = false;
    s.camera.look_at = kSphereCenter;
    const int w = 640, h = 360;
    const double d = (s.camera.eye - kSphereCenter).norm();
    const double radius_px =
        std::tan(std::asin(kSphereRadius / d)) / std::tan(s.camera.fov_deg * M_PI / 360) * h / 2;
    const double expected = M_PI * radius_px * radius_px;

    for (int samples : {1, 4}) {
        RenderSettings r;
        r.width = w, r.height = h, r.samples = samples;
        Image img = backend_->render(s, r);
        Image bg = img;
        for (std::size_t i = 0; i < bg.rgba.size(); i += 4)
            std::copy_n(img.rgba.begin(), 4, bg.rgba.begin() + i);  // corner = background
        std::size_t covered = compare_images(img, bg, 8).pixels_above;
        // Without anti-aliasing a pixel counts iff its centre is covered: unbiased. With 4
        // samples, partly covered edge pixels count too (about +1 % at this radius).
        const double tol = samples == 1 ? 0.015 : 0.03;
        EXPECT_NEAR(double(covered), expected, tol * expected)
            << samples << " samples, disk radius " << radius_px << " px";
    }
}

// Anti-aliasing leaves intermediate colours along the silhouette; one sample does not.
TEST_F(OsmesaRender, MultisamplingSmoothsEdges) {
    RenderScene s = test_scene(sphere_mesh());
    s.ground = false;
    s.lights.clear();
    s.ambient = 1;  // the sphere is flat albedo, so any other colour is an edge blend
    s.objects[0].material.specular = 0;
    auto blended = [&](int samples) {
        RenderSettings r = reference_settings();
        r.samples = samples;
        Image img = backend_->render(s, r);
        auto bg = pixel(img, 0, 0), fg = pixel(img, img.width / 2, img.height / 2);
        int n = 0;
        for (int y = 0; y < img.height; ++y)
            for (int x = 0; x < img.width; ++x) {
                auto p = pixel(img, x, y);
                if (p != bg && p != fg) ++n;
            }
        return n;
    };
    EXPECT_EQ(blended(1), 0);
    EXPECT_GT(blended(4), 50);
}

// The ground point on the line from the light through the sphere's centre is in the
// umbra; a ground point on the lit side, away from the sphere, is not.
TEST_F(OsmesaRender, SphereCastsShadowOnGround) {
    RenderScene s = test_scene(sphere_mesh());
    const Vec3 light = s.lights[0].position;
    const Real t = (light.y() - s.ground_height) / (light.y() - kSphereCenter.y());
    const Vec3 umbra = light + (kSphereCenter - light) * t;
    const Vec3 lit(0.2, s.ground_height, 1.1);

    const int w = 320, h = 180;
    Image img = backend_->render(s, reference_settings());
    Eigen::Vector2d pu = project(s.camera, w, h, umbra), pl = project(s.camera, w, h, lit);
    Eigen::Vector2d pc = project(s.camera, w, h, kSphereCenter);
    // Preconditions of the scene: both points are in the frame, the umbra is not hidden by
    // the sphere (its image radius is about 28 px here).
    for (const auto& p : {pu, pl}) {
        ASSERT_GT(p.x(), 2);
        ASSERT_LT(p.x(), w - 3);
        ASSERT_GT(p.y(), 2);
        ASSERT_LT(p.y(), h - 3);
    }
    ASSERT_GT((pu - pc).norm(), 40);
    double shadowed = luma(img, int(pu.x()), int(pu.y())),
           bright = luma(img, int(pl.x()), int(pl.y()));
    EXPECT_LT(shadowed, 0.75 * bright)
        << "umbra at pixel " << pu.transpose() << ", lit ground at " << pl.transpose();

    // Without the light's shadow the same pixel is as bright as other lit ground.
    s.objects.clear();
    Image empty = backend_->render(s, reference_settings());
    EXPECT_GT(luma(empty, int(pu.x()), int(pu.y())), 0.85 * bright);
}

TEST_F(OsmesaRender, TransparentObjectBlendsWithWhatIsBehind) {
    RenderScene s = test_scene(sphere_mesh());
    s.ground = false;
    RenderSettings r = reference_settings();
    Eigen::Vector2d c = project(s.camera, r.width, r.height, kSphereCenter);
    auto at_center = [&](Real opacity) {
        s.objects[0].material.opacity = opacity;
        return pixel(backend_->render(s, r), int(c.x()), int(c.y()));
    };
    auto opaque = at_center(1), half = at_center(0.5), bg = at_center(0);
    for (int k = 0; k < 3; ++k) {
        EXPECT_GT(half[k], std::min(opaque[k], bg[k]) - 2) << "channel " << k;
        EXPECT_LT(half[k], std::max(opaque[k], bg[k]) + 2) << "channel " << k;
    }
    EXPECT_NE(half, opaque);
}

// Culling back faces of a closed mesh (and storing back faces in the shadow map) is an
// optimisation: the picture must stay the same up to shadow-bias differences.
TEST_F(OsmesaRender, ClosedAndTwoSidedDrawingAgree) {
    RenderScene closed = test_scene(sphere_mesh()), open = closed;
    open.objects[0].closed = false;
    Image a = backend_->render(closed, reference_settings());
    Image b = backend_->render(open, reference_settings());
    EXPECT_LT(compare_images(a, b, 8).pixels_above, a.rgba.size() / 4 / 200);
}

TEST_F(OsmesaRender, MeshWithoutNormalsIsFlatShaded) {
    TriangleMesh flat = sphere_mesh();
    flat.normals.clear();
    RenderScene smooth_scene = test_scene(sphere_mesh()), flat_scene = test_scene(flat);
    Image a = backend_->render(smooth_scene, reference_settings());
    Image b = backend_->render(flat_scene, reference_settings());
    ImageDifference d = compare_images(a, b, 8);
    // Same coverage and nearly the same shading (5120 facets at level 5 is fine), no NaNs
    // (which would come out black).
    EXPECT_LT(d.pixels_above, a.rgba.size() / 4 / 100);
    Eigen::Vector2d c = project(smooth_scene.camera, 320, 180, kSphereCenter);
    EXPECT_GT(luma(b, int(c.x()), int(c.y())), 20);
}

TEST_F(OsmesaRender, InvalidInputThrowsConfigError) {
    RenderScene s = test_scene(sphere_mesh());
    RenderSettings r = reference_settings();
    r.samples = 0;
    EXPECT_THROW(backend_->render(s, r), ConfigError);
    r = reference_settings();
    r.width = 0;
    EXPECT_THROW(backend_->render(s, r), ConfigError);
    RenderScene no_mesh = s;
    no_mesh.objects[0].mesh = nullptr;
    EXPECT_THROW(backend_->render(no_mesh, reference_settings()), ConfigError);
    RenderScene bad_camera = s;
    bad_camera.camera.look_at = bad_camera.camera.eye;
    EXPECT_THROW(backend_->render(bad_camera, reference_settings()), ConfigError);
    // The backend is still usable after rejecting input.
    EXPECT_NO_THROW(backend_->render(s, reference_settings()));
}

TEST_F(OsmesaRender, BadMeshIndexThrowsError) {
    TriangleMesh bad = sphere_mesh();
    bad.triangles[7][1] = int(bad.positions.size());
    EXPECT_THROW(backend_->render(test_scene(bad), reference_settings()), Error);
}

// Creating and destroying backends (each with its own context) must not leak: after a warm-up
// that fills Mesa's process-wide caches, resident memory stays flat.
// gcc and clang say "built with AddressSanitizer" differently.
#if defined(__SANITIZE_ADDRESS__)
#define TIDE_ASAN 1
#elif defined(__has_feature)
#if __has_feature(address_sanitizer)
#define TIDE_ASAN 1
#endif
#endif

TEST_F(OsmesaRender, CreatingAndDestroyingContextsDoesNotLeak) {
#ifdef TIDE_ASAN
    GTEST_SKIP() << "AddressSanitizer's quarantine keeps freed memory resident; in this build "
                    "LeakSanitizer checks for leaks instead";
#endif
    auto rss_mb = [] {
        std::ifstream statm("/proc/self/statm");
        long pages = 0, resident = 0;
        statm >> pages >> resident;
        return double(resident) * double(sysconf(_SC_PAGESIZE)) / (1 << 20);
    };
    RenderScene s = test_scene(sphere_mesh());
    auto cycle = [&] {
        auto b = make_backend("osmesa");
        b->render(s, reference_settings());
    };
    for (int i = 0; i < 3; ++i) cycle();
    const double before = rss_mb();
    for (int i = 0; i < 20; ++i) cycle();
    EXPECT_LT(rss_mb() - before, 20.0) << "MB after 20 create/render/destroy cycles";
}

// llvmpipe bins triangles per tile and each tile is rasterised by one thread, so the thread
// count must not change a single pixel. The one-thread image comes from a child process.
TEST_F(OsmesaRender, ThreadCountDoesNotChangeTheImage) {
    char exe[4096] = {};
    ssize_t n = readlink("/proc/self/exe", exe, sizeof exe - 1);
    ASSERT_GT(n, 0);
    const std::string out =
        ::testing::TempDir() + "osmesa_one_thread_" + std::to_string(getpid()) + ".png";
    const std::string cmd = "LP_NUM_THREADS=1 " + std::string(kThreadDumpEnv) + "='" + out + "' '" +
                            std::string(exe) + "' --gtest_list_tests > /dev/null";
    ASSERT_EQ(std::system(cmd.c_str()), 0) << cmd;
    Image one = read_png(out);
    std::remove(out.c_str());
    Image many = backend_->render(test_scene(sphere_mesh()), reference_settings());
    ImageDifference d = compare_images(one, many, 0);
    EXPECT_EQ(d.pixels_above, 0u) << "max channel difference " << d.max_difference;
}

}  // namespace
}  // namespace tide::render
