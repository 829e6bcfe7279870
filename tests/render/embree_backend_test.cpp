/// The path tracer against answers known in closed form: a furnace, a point and a sun over a
/// diffuse plane, Beer-Lambert absorption, the lateral shift of a glass slab and a sphere's
/// silhouette; then reproducibility and a reference image with a stated tolerance.
#include "render/embree/embree_backend.h"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>

#include "core/image.h"
#include "core/implicit_field.h"
#include "core/mesh.h"
#include "render/denoise.h"
#include "render/embree/implicit_geometry.h"
#include "render/embree/path_tracer.h"
#include "render/render.h"

namespace tide::render {
namespace {

constexpr double kPi = 3.14159265358979;

bool have_embree() {
    const auto names = backend_names();
    return std::find(names.begin(), names.end(), "embree") != names.end();
}

#define REQUIRE_EMBREE() \
    if (!have_embree()) GTEST_SKIP() << "this build has no Embree backend"

RenderSettings small(int w = 64, int h = 48, int samples = 4) {
    RenderSettings s;
    s.width = w;
    s.height = h;
    s.samples = samples;
    s.tone_map = ToneMap::linear;
    return s;
}

Material diffuse(Vec3 albedo) {
    Material m;
    m.type = MaterialType::diffuse;
    m.color = albedo;
    return m;
}

Material clear_dielectric(Real ior) {
    Material m;
    m.type = MaterialType::dielectric;
    m.ior = ior;
    return m;
}

/// A scene of one object seen from +z, no ground, a uniform grey sky and no lights.
RenderScene one_object(const TriangleMesh& mesh, const Material& m, Real sky = 0.5) {
    RenderScene s;
    s.camera.eye = Vec3(0, 0, 4);
    s.camera.look_at = Vec3(0, 0, 0);
    s.camera.fov_deg = 30;
    s.ground = false;
    s.background = Vec3::Constant(sky);
    s.objects.push_back({"object", &mesh, m, true});
    return s;
}

/// Mean linear radiance (channel c) over the pixels whose camera ray hits object 0.
double mean_over_object(const RenderScene& scene, const RenderSettings& settings, int c = 0) {
    EmbreeBackend backend;
    backend.render(scene, settings);
    const LinearImage& img = *backend.linear();
    const embree::PathTracer tracer(scene, settings);
    double sum = 0;
    int n = 0;
    for (int y = 0; y < img.height; ++y)
        for (int x = 0; x < img.width; ++x) {
            // Only pixels whose whole footprint is on the object (no partial coverage).
            bool inside = true;
            for (float dy : {0.0f, 1.0f})
                for (float dx : {0.0f, 1.0f})
                    inside &=
                        tracer.first_hit(tracer.camera_ray(float(x) + dx, float(y) + dy, 0, 0))
                            .object == 0;
            if (!inside) continue;
            sum += img.rgb[(std::size_t(y) * img.width + x) * 3 + std::size_t(c)];
            ++n;
        }
    EXPECT_GT(n, 50);
    return sum / n;
}

// ---------------------------------------------------------------------------------------------
// Furnace: inside a sky of uniform radiance, a closed object that absorbs nothing reflects
// exactly that radiance; one that absorbs a fraction reflects the rest.

TEST(EmbreeFurnace, WhiteDiffuseSphereRendersTheSkyRadiance) {
    REQUIRE_EMBREE();
    const TriangleMesh sphere = icosphere_mesh(Vec3f(0, 0, 0), 0.8f, 4);
    const double L = mean_over_object(one_object(sphere, diffuse(Vec3::Ones())), small());
    EXPECT_NEAR(L, 0.5, 0.005);
}

TEST(EmbreeFurnace, GreyDiffuseSphereReflectsItsAlbedo) {
    REQUIRE_EMBREE();
    const TriangleMesh sphere = icosphere_mesh(Vec3f(0, 0, 0), 0.8f, 4);
    const double L = mean_over_object(one_object(sphere, diffuse(Vec3::Constant(0.4))), small());
    EXPECT_NEAR(L, 0.4 * 0.5, 0.002);  // convex: one bounce, then the sky
}

TEST(EmbreeFurnace, ClearGlassSphereConservesRadiance) {
    REQUIRE_EMBREE();
    const TriangleMesh sphere = icosphere_mesh(Vec3f(0, 0, 0), 0.8f, 4);
    // Fresnel picks reflection or refraction at random; the estimate converges to the sky.
    const double L = mean_over_object(one_object(sphere, clear_dielectric(1.5)), small(64, 48, 64));
    EXPECT_NEAR(L, 0.5, 0.005);
}

TEST(EmbreeFurnace, CoatedSphereNeverGainsEnergy) {
    REQUIRE_EMBREE();
    const TriangleMesh sphere = icosphere_mesh(Vec3f(0, 0, 0), 0.8f, 4);
    Material m;
    m.type = MaterialType::glossy;
    m.color = Vec3::Ones();
    m.specular = 1;
    const double L = mean_over_object(one_object(sphere, m), small(64, 48, 16));
    EXPECT_LE(L, 0.5 * 1.005);
    EXPECT_GT(L, 0.5 * 0.95);  // the coat loses only what it scatters into the surface
}

// ---------------------------------------------------------------------------------------------
// Direct light on a diffuse plane facing the camera: radiance = albedo E / pi.

RenderScene lit_plane(const TriangleMesh& plane, Light light) {
    RenderScene s = one_object(plane, diffuse(Vec3::Constant(0.6)), 0);
    s.lights.push_back(light);
    return s;
}

TEST(EmbreeLights, PointLightGivesInverseSquareIrradiance) {
    REQUIRE_EMBREE();
    const TriangleMesh plane = box_mesh(Vec3f(-2, -2, -1), Vec3f(2, 2, 0));
    Light l;
    l.position = Vec3(0, 0, 2);
    l.intensity = 8;  // W/sr
    RenderSettings st = small(9, 9, 1);
    st.width = st.height = 9;
    RenderScene s = lit_plane(plane, l);
    s.camera.fov_deg = 1;  // the centre pixel sees the foot of the light, cos = 1
    EmbreeBackend backend;
    backend.render(s, st);
    const float L = backend.linear()->rgb[(4 * 9 + 4) * 3];
    EXPECT_NEAR(L, 0.6 * 8 / (2 * 2) / kPi, 1e-3);
}

TEST(EmbreeLights, SunGivesItsIrradianceTimesTheCosine) {
    REQUIRE_EMBREE();
    const TriangleMesh plane = box_mesh(Vec3f(-2, -2, -1), Vec3f(2, 2, 0));
    Light l;
    l.type = LightType::directional;
    l.direction = Vec3(0, -std::sin(0.5), -std::cos(0.5));  // 0.5 rad from the plane normal
    l.intensity = 3;
    l.angle_deg = 0;
    const double L = mean_over_object(lit_plane(plane, l), small());
    EXPECT_NEAR(L, 0.6 * 3 * std::cos(0.5) / kPi, 1e-4);
}

TEST(EmbreeLights, SmallAreaLightMatchesAPointLightOfEqualIntensity) {
    REQUIRE_EMBREE();
    const TriangleMesh plane = box_mesh(Vec3f(-2, -2, -1), Vec3f(2, 2, 0));
    Light area;
    area.type = LightType::area;
    area.position = Vec3(0, 0, 2);
    area.direction = Vec3(0, 0, -1);
    area.width = area.height = 0.02;
    area.intensity = 8 * kPi;  // a Lambertian emitter of power P has I = P / pi on its axis
    RenderSettings st = small(9, 9, 64);
    RenderScene s = lit_plane(plane, area);
    s.camera.fov_deg = 1;
    EmbreeBackend backend;
    backend.render(s, st);
    const float L = backend.linear()->rgb[(4 * 9 + 4) * 3];
    EXPECT_NEAR(L, 0.6 * 8 / (2 * 2) / kPi, 2e-3);
}

/// A coated plane facing the camera (F0 = 0.5 at normal incidence, roughness 0.25: a Phong
/// lobe of exponent e = 30) with a black sky: the radiance a light gives it is the
/// diffuse base's albedo (1 - F) E cos / pi plus the coat's F (e + 1) / (2 pi) cos^e alpha E.
struct CoatedPlane {
    static constexpr double F = 0.5, e = 30, albedo = 0.6;
    TriangleMesh plane = box_mesh(Vec3f(-2, -2, -1), Vec3f(2, 2, 0));
    RenderScene scene;
    explicit CoatedPlane(const Light& light) {
        Material m;
        m.type = MaterialType::glossy;
        m.color = Vec3::Constant(albedo);
        m.specular = 10 * F;
        m.roughness = std::sqrt(2 / (e + 2));
        scene = one_object(plane, m, 0);
        scene.camera.fov_deg = 1;  // the middle pixels look straight down the normal
        scene.lights.push_back(light);
    }
    /// The radiance towards the camera from light arriving along w (unit, towards the light)
    /// with irradiance E on a surface facing it.
    static double reflected(const Vec3& w, double E) {
        const double cos_alpha = std::max(0.0, double(w.z()));  // the view's mirror is +z
        return E *
               (albedo * (1 - F) * w.z() / kPi + F * (e + 1) / (2 * kPi) * std::pow(cos_alpha, e));
    }
    /// The mean of the 3 x 3 middle pixels of a 9 x 9 film (channel 0).
    double middle(int samples) const {
        EmbreeBackend backend;
        backend.render(scene, small(9, 9, samples));
        double sum = 0;
        for (int y = 3; y < 6; ++y)
            for (int x = 3; x < 6; ++x) sum += backend.linear()->rgb[std::size_t(y * 9 + x) * 3];
        return sum / 9;
    }
};

TEST(EmbreeLights, TheSunsHighlightInACoatIsItsLobe) {
    // The sun 5 degrees off the mirror direction: no sampled reflection can meet it, so its
    // highlight comes from the light samples alone.
    REQUIRE_EMBREE();
    Light sun;
    sun.type = LightType::directional;
    const double a = 5 * kPi / 180;
    sun.direction = Vec3(-std::sin(a), 0, -std::cos(a));
    sun.intensity = 2;
    sun.angle_deg = 0;
    const CoatedPlane s(sun);
    const double expected = CoatedPlane::reflected(-sun.direction, 2);
    EXPECT_NEAR(s.middle(4), expected, 0.003 * expected);
}

TEST(EmbreeLights, AnAreaLightInACoatIsCountedOnceByBothStrategies) {
    // A 0.4 m square light 2 m above the plane, a little off the mirror direction: the coat
    // finds it by its sampled reflections and by the light samples, and the power heuristic
    // must weigh the two to one. The expected radiance is the light's integral by quadrature.
    REQUIRE_EMBREE();
    Light area;
    area.type = LightType::area;
    area.position = Vec3(0.25, 0, 2);
    area.direction = Vec3(-0.1, 0, -1).normalized();
    area.width = area.height = 0.4;
    area.intensity = 10;  // W: radiance P / (pi A)
    const CoatedPlane s(area);
    // The light's axes, as the path tracer builds them (Duff et al. 2017's basis).
    const Vec3 n = area.direction;
    const double sign = std::copysign(1.0, n.z()), inv = -1 / (sign + n.z()),
                 c = n.x() * n.y() * inv;
    const Vec3 a(1 + sign * n.x() * n.x() * inv, sign * c, -sign * n.x()),
        b(c, sign + n.y() * n.y() * inv, -n.y());
    const int k = 400;
    const double radiance = area.intensity / (kPi * area.width * area.height);
    double expected = 0;
    for (int i = 0; i < k; ++i)
        for (int j = 0; j < k; ++j) {
            const Vec3 q = area.position + a * ((i + 0.5) / k - 0.5) * area.width +
                           b * ((j + 0.5) / k - 0.5) * area.height;
            const double d2 = q.squaredNorm();
            const Vec3 w = q / std::sqrt(d2);
            const double cos_l = -w.dot(area.direction);
            const double dA = area.width * area.height / (double(k) * k);
            expected += CoatedPlane::reflected(w, radiance * cos_l * dA / d2);
        }
    const double L = s.middle(1024);
    std::printf("[ info ] coated plane under an area light: %.5f rendered, %.5f by quadrature\n", L,
                expected);
    EXPECT_NEAR(L, expected, 0.01 * expected);
}

TEST(EmbreeLights, AnOpaqueBlockerCastsAShadowAndGlassOnlyDimsIt) {
    REQUIRE_EMBREE();
    TriangleMesh scene_mesh = box_mesh(Vec3f(-2, -2, -1), Vec3f(2, 2, 0));
    const TriangleMesh blocker = box_mesh(Vec3f(-0.5f, -0.5f, 0.9f), Vec3f(0.5f, 0.5f, 1.0f));
    Light l;
    l.position = Vec3(0, 0, 2);
    l.intensity = 8;
    RenderSettings st = small(9, 9, 1);
    auto centre = [&](const Material& m) {
        RenderScene s = lit_plane(scene_mesh, l);
        s.objects.push_back({"blocker", &blocker, m, true});
        s.camera.eye = Vec3(3, 0, 0.5);  // from the side, under the blocker, at the light's foot
        s.camera.look_at = Vec3(0, 0, 0);
        s.camera.fov_deg = 0.5;
        EmbreeBackend backend;
        backend.render(s, st);
        return backend.linear()->rgb[(4 * 9 + 4) * 3];
    };
    const double unshadowed = 0.6 * 8 / 4 / kPi;
    EXPECT_EQ(centre(diffuse(Vec3::Ones())), 0.0f);
    // Glass n = 1.5 at normal incidence transmits (1 - 0.04) at each of its two faces.
    const float through_glass = centre(clear_dielectric(1.5));
    EXPECT_NEAR(through_glass / unshadowed, 0.96 * 0.96, 0.01);
}

// ---------------------------------------------------------------------------------------------
// Dielectrics

TEST(EmbreeDielectric, BeerLambertAbsorptionOverTheSlabThickness) {
    REQUIRE_EMBREE();
    // ior 1 removes Fresnel reflection: only absorption is left. 0.2 m of a medium that
    // leaves (0.5, 0.8, 1) of white light after 0.1 m transmits those squared.
    const TriangleMesh slab = box_mesh(Vec3f(-3, -3, -0.1f), Vec3f(3, 3, 0.1f));
    Material m = clear_dielectric(1.0);
    m.absorption_color = Vec3(0.5, 0.8, 1.0);
    m.absorption_depth = 0.1;
    RenderSettings st = small(5, 5, 1);
    RenderScene s = one_object(slab, m, 1.0);
    s.camera.fov_deg = 1;
    EmbreeBackend backend;
    backend.render(s, st);
    const float* c = &backend.linear()->rgb[(2 * 5 + 2) * 3];
    EXPECT_NEAR(c[0], 0.25, 1e-4);
    EXPECT_NEAR(c[1], 0.64, 1e-4);
    EXPECT_NEAR(c[2], 1.0, 1e-4);
}

TEST(EmbreeDielectric, GlassSlabShiftsARayByTheAnalyticOffset) {
    REQUIRE_EMBREE();
    const double d = 0.1, n = 1.5;
    const TriangleMesh slab = box_mesh(Vec3f(-5, -d, -5), Vec3f(5, 0, 5));
    RenderScene s = one_object(slab, clear_dielectric(n));
    const embree::PathTracer tracer(s, small());
    for (double theta_deg : {0.0, 20.0, 45.0, 70.0}) {
        const double theta = theta_deg * kPi / 180;
        const Vec3f dir(float(std::sin(theta)), float(-std::cos(theta)), 0);
        const Vec3f origin = -dir * 2.0f;  // reaches the top face at the origin
        const auto points = tracer.refraction_chain({origin, dir}, 2);
        ASSERT_EQ(points.size(), 2u) << theta_deg;
        const double theta_t = std::asin(std::sin(theta) / n);
        const double expected = d * std::sin(theta - theta_t) / std::cos(theta_t);
        // Distance of the exit point from the undeviated line through the origin.
        const Vec3f e = points[1];
        const double shift = (e - dir * e.dot(dir)).norm();
        EXPECT_NEAR(shift, expected, 1e-5) << theta_deg;
        EXPECT_NEAR(e.y(), -d, 1e-6);
    }
}

TEST(EmbreeDielectric, FresnelSplitsKeepTheMeanAndCutTheNoise) {
    // A glass ball in front of a lit diffuse wall under a bright sky, seen whole: following
    // both the reflection and the refraction at the first surface (fresnel_splits 1) in
    // place of one by the Fresnel odds changes the expected image nowhere and lowers the
    // noise of 16 samples against 256.
    REQUIRE_EMBREE();
    const TriangleMesh ball = icosphere_mesh(Vec3f(0, 0, 0), 0.7f, 4);
    const TriangleMesh wall = box_mesh(Vec3f(-3, -3, -2), Vec3f(3, 3, -1.8f));
    RenderScene s = one_object(ball, clear_dielectric(1.5), 1.0);
    s.objects.push_back({"wall", &wall, diffuse(Vec3(0.2, 0.3, 0.6)), true});
    Light sun;
    sun.type = LightType::directional;
    sun.direction = Vec3(0.3, -0.4, -1).normalized();
    sun.intensity = 2;
    s.lights.push_back(sun);
    auto film = [&](int splits, int samples) {
        RenderSettings st = small(32, 24, samples);
        st.fresnel_splits = splits;
        st.seed = std::uint64_t(samples + splits);
        EmbreeBackend backend;
        backend.render(s, st);
        return *backend.linear();
    };
    const LinearImage reference = film(0, 256), split_reference = film(1, 256);
    double mean = 0, split_mean = 0;
    for (std::size_t i = 0; i < reference.rgb.size(); ++i)
        mean += reference.rgb[i], split_mean += split_reference.rgb[i];
    EXPECT_NEAR(split_mean / mean, 1, 0.003);
    const double chosen = relative_mse(film(0, 16), reference),
                 split = relative_mse(film(1, 16), reference);
    std::printf("[ info ] glass ball, 16 samples: relMSE %.5f choosing, %.5f split\n", chosen,
                split);
    EXPECT_LT(split, 0.8 * chosen);
}

TEST(EmbreeDielectric, NestedDielectricsLetTheHigherPriorityOwnTheOverlap) {
    REQUIRE_EMBREE();
    // A water block pushed 5 mm into a glass wall: a ray through the wall meets the water
    // surface inside the glass, which must be skipped (Schmidt & Budge 2002); the
    // glass-to-water face then refracts with n = 1.52 / 1.333, not as glass-to-air.
    const TriangleMesh glass = box_mesh(Vec3f(-1, -1, 0), Vec3f(1, 1, 0.02f));
    const TriangleMesh water = box_mesh(Vec3f(-1, -1, -1), Vec3f(1, 1, 0.015f));
    Material g = named_material("glass"), w = named_material("water");
    g.absorption_color = w.absorption_color = Vec3::Ones();
    RenderScene s = one_object(glass, g);
    s.objects.push_back({"water", &water, w, true});
    const embree::PathTracer tracer(s, small());
    const double theta = 0.6;
    const Vec3f dir(float(std::sin(theta)), 0, float(-std::cos(theta)));
    const auto points = tracer.refraction_chain({Vec3f(0, 0, 0.02f) - dir, dir}, 3);
    ASSERT_GE(points.size(), 2u);
    EXPECT_NEAR(points[0].z(), 0.02, 1e-6);  // enters the glass
    EXPECT_NEAR(points[1].z(), 0.0, 1e-6);   // leaves it into water: the 0.015 face skipped
}

TEST(EmbreeEnvironment, SkyImageIsLookedUpByDirection) {
    REQUIRE_EMBREE();
    // Top half red, bottom half blue: looking up sees red, down blue, whatever the rotation.
    LinearImage sky{8, 4, std::vector<float>(8 * 4 * 3, 0.0f)};
    for (int y = 0; y < 4; ++y)
        for (int x = 0; x < 8; ++x) sky.rgb[std::size_t((y * 8 + x) * 3 + (y < 2 ? 0 : 2))] = 1;
    RenderScene s;
    s.ground = false;
    s.environment = &sky;
    s.environment_intensity = 0.5;
    s.environment_rotation_deg = 90;
    RenderSettings st = small(5, 5, 1);
    s.camera.fov_deg = 1;
    auto centre = [&](Vec3 look) {
        s.camera.eye = Vec3::Zero();
        s.camera.look_at = look;
        s.camera.up = std::abs(look.y()) > 0.5 ? Vec3(0, 0, 1) : Vec3(0, 1, 0);
        EmbreeBackend backend;
        backend.render(s, st);
        const float* c = &backend.linear()->rgb[(2 * 5 + 2) * 3];
        return Vec3(c[0], c[1], c[2]);
    };
    EXPECT_TRUE(centre(Vec3(0, 1, 0)).isApprox(Vec3(0.5, 0, 0), 1e-5));
    EXPECT_TRUE(centre(Vec3(0, -1, 0)).isApprox(Vec3(0, 0, 0.5), 1e-5));
}

TEST(EmbreeEnvironment, ImageLongitudeFollowsTheRotation) {
    REQUIRE_EMBREE();
    // One bright column at the image centre (longitude 0, towards -z).
    LinearImage sky{16, 4, std::vector<float>(16 * 4 * 3, 0.0f)};
    for (int y = 0; y < 4; ++y)
        for (int x = 7; x <= 8; ++x)
            for (int c = 0; c < 3; ++c) sky.rgb[std::size_t((y * 16 + x) * 3 + c)] = 1;
    RenderScene s;
    s.ground = false;
    s.environment = &sky;
    s.camera.eye = Vec3::Zero();
    s.camera.fov_deg = 1;
    RenderSettings st = small(5, 5, 1);
    auto centre = [&](Vec3 look, double rotation) {
        s.camera.look_at = look;
        s.environment_rotation_deg = rotation;
        EmbreeBackend backend;
        backend.render(s, st);
        return backend.linear()->rgb[(2 * 5 + 2) * 3];
    };
    EXPECT_NEAR(centre(Vec3(0, 0, -1), 0), 1.0, 1e-5);
    EXPECT_NEAR(centre(Vec3(1, 0, 0), 0), 0.0, 1e-5);
    // Turning the sky by -90 degrees brings longitude 0 to where +x was.
    EXPECT_NEAR(centre(Vec3(1, 0, 0), -90), 1.0, 1e-5);
}

TEST(EmbreeSpheres, ParticleSpheresHitAtTheirRadius) {
    REQUIRE_EMBREE();
    RenderScene s;
    s.ground = false;
    s.spheres.push_back(
        {"particles", {Vec3f(0, 0, 0), Vec3f(1, 0, 0)}, {0.25f, 0.1f}, diffuse(Vec3::Ones()), {}});
    const embree::PathTracer tracer(s, small());
    const auto hit = tracer.first_hit({Vec3f(0, 0, 3), Vec3f(0, 0, -1)});
    ASSERT_TRUE(hit.hit);
    EXPECT_EQ(hit.object, 0);  // the first sphere set (after the zero meshes)
    EXPECT_NEAR(hit.t, 3 - 0.25, 1e-5);
    EXPECT_NEAR(tracer.first_hit({Vec3f(1, 0, 3), Vec3f(0, 0, -1)}).t, 3 - 0.1, 1e-5);
    EXPECT_FALSE(tracer.first_hit({Vec3f(0.5f, 0, 3), Vec3f(0, 0, -1)}).hit);
}

TEST(EmbreeImplicit, UserGeometryHitsAParticleAtItsThicknessAndOccludes) {
    REQUIRE_EMBREE();
    // One particle's implicit sphere through Embree's user-geometry callbacks (intersect for
    // the path tracer, occluded for shadow queries), hit at D - e from outside.
    const ImplicitLiquid field({Vec3(0.1, 0.2, 0.3)}, 0.005, ImplicitParams{}, nullptr);
    const float e = float(field.profile().thickness), D = 0.05f;
    const embree::ImplicitBricks bricks(field);
    embree::Scene scene;
    scene.add_user(bricks);
    scene.commit();
    const embree::Ray towards{Vec3f(0.1f + D, 0.2f, 0.3f), Vec3f(-1, 0, 0)};
    const embree::Hit hit = scene.intersect(towards);
    ASSERT_TRUE(hit.hit());
    EXPECT_NEAR(hit.t, D - e, field.tolerance() + 1e-6);
    EXPECT_GT(hit.normal.normalized().x(), 0.99f);  // outward, towards the ray's origin
    EXPECT_TRUE(scene.occluded(towards));
    EXPECT_FALSE(scene.occluded({towards.origin, towards.direction, 0, D - 2 * e}));
    EXPECT_FALSE(scene.occluded({towards.origin, Vec3f(1, 0, 0)}));
    // From inside (a refracted ray), the exit at the far side.
    const embree::Hit out = scene.intersect({Vec3f(0.1f, 0.2f, 0.3f), Vec3f(0, 1, 0)});
    ASSERT_TRUE(out.hit());
    EXPECT_NEAR(out.t, e, field.tolerance() + 1e-6);
}

// ---------------------------------------------------------------------------------------------
// Geometry and film

TEST(EmbreeCamera, SphereSilhouetteMatchesItsProjection) {
    REQUIRE_EMBREE();
    const double r = 0.5, D = 4, fov = 30;
    const TriangleMesh sphere = icosphere_mesh(Vec3f(0, 0, 0), float(r), 6);
    RenderScene s = one_object(sphere, diffuse(Vec3::Ones()));
    RenderSettings st = small(400, 400, 1);
    const embree::PathTracer tracer(s, st);
    int covered = 0;
    for (int y = 0; y < st.height; ++y)
        for (int x = 0; x < st.width; ++x)
            covered += tracer.first_hit(tracer.camera_ray(float(x) + 0.5f, float(y) + 0.5f, 0, 0))
                           .object == 0;
    const double f = st.height / 2.0 / std::tan(fov * kPi / 360);
    const double rho = f * std::tan(std::asin(r / D));
    EXPECT_NEAR(covered / (kPi * rho * rho), 1.0, 0.01);
}

/// A grey sphere on the ground under an area light.
RenderScene lit_sphere(const TriangleMesh& sphere) {
    RenderScene s = one_object(sphere, diffuse(Vec3::Constant(0.5)));
    s.ground = true;
    s.ground_height = -0.8;
    s.lights.push_back(Light{LightType::area, Vec3(0, 3, 1), Vec3(1, 1, 1), 40});
    return s;
}

TEST(EmbreeFilm, TheSameFrameRendersBitForBitAndTheSeedChangesTheNoise) {
    REQUIRE_EMBREE();
    const TriangleMesh sphere = icosphere_mesh(Vec3f(0, 0, 0), 0.8f, 4);
    const RenderScene s = lit_sphere(sphere);
    RenderSettings st = small(96, 64, 4);
    EmbreeBackend a, b;
    const Image first = a.render(s, st), second = b.render(s, st);
    EXPECT_EQ(first.rgba, second.rgba);
    st.seed = 2;
    EXPECT_NE(a.render(s, st).rgba, first.rgba);
}

TEST(EmbreeFilm, FilmicCurveIsMonotoneAndMapsBlackToBlack) {
    RenderSettings st;
    EXPECT_EQ(ToneCurve(st)(0), 0);
    int last = 0;
    for (float x = 0; x < 20; x += 0.01f) {
        const int v = ToneCurve(st)(x);
        EXPECT_GE(v, last);
        last = v;
    }
    EXPECT_GE(last, 254);
    // One stop of exposure doubles the linear value.
    RenderSettings lin;
    lin.tone_map = ToneMap::linear;
    lin.exposure = 1;
    EXPECT_EQ(ToneCurve(lin)(0.25f), ToneCurve(RenderSettings{.tone_map = ToneMap::linear})(0.5f));
}

/// The reference scene: a glass ball, a water-filled glass box and a coated ball on a
/// checker ground under a sun, a soft area light and the sky.
RenderScene reference_scene(const TriangleMesh& glass_ball, const TriangleMesh& box,
                            const TriangleMesh& water, const TriangleMesh& ball) {
    RenderScene s;
    s.camera.eye = Vec3(0.6, 0.9, 2.4);
    s.camera.look_at = Vec3(0, 0.3, 0);
    s.camera.fov_deg = 40;
    Light sun;
    sun.type = LightType::directional;
    sun.direction = Vec3(0.4, -1, -0.5).normalized();
    sun.intensity = 2.5;
    sun.angle_deg = 2;
    Light area{LightType::area, Vec3(-1, 2, 1), Vec3(1, 0.9, 0.8), 30};
    area.direction = Vec3(0.4, -1, -0.4).normalized();
    s.lights = {sun, area};
    Material yolk = named_material("yolk");
    s.objects.push_back({"glass_ball", &glass_ball, named_material("glass"), true});
    s.objects.push_back({"tank", &box, named_material("glass"), true});
    s.objects.push_back({"water", &water, named_material("water"), true});
    s.objects.push_back({"ball", &ball, yolk, true});
    return s;
}

TEST(EmbreeFilm, ReferenceFrameMatchesWithinTolerance) {
    REQUIRE_EMBREE();
    const TriangleMesh glass_ball = icosphere_mesh(Vec3f(-0.45f, 0.25f, 0.2f), 0.25f, 4);
    TriangleMesh box = box_mesh(Vec3f(0.05f, 0, -0.4f), Vec3f(0.65f, 0.5f, 0.2f));
    const TriangleMesh water = box_mesh(Vec3f(0.07f, 0.02f, -0.38f), Vec3f(0.63f, 0.35f, 0.18f));
    const TriangleMesh ball = icosphere_mesh(Vec3f(0.35f, 0.15f, -0.1f), 0.12f, 4);
    RenderSettings st;
    st.width = 192;
    st.height = 128;
    st.samples = 32;
    EmbreeBackend backend;
    const Image img = backend.render(reference_scene(glass_ball, box, water, ball), st);
    const std::filesystem::path ref = std::string(TIDE_TEST_DATA) + "/embree_reference.png";
    if (std::getenv("TIDE_UPDATE_REFERENCES")) {
        write_png(ref, img);
        GTEST_SKIP() << "reference rewritten: " << ref;
    }
    // Tolerance: the path is the same on every machine, but Embree's ISA (AVX2 or AVX-512)
    // can move a hit by an ulp and send a few paths elsewhere: at most 2 % of the pixels may
    // differ by more than 24/255, none by noise alone on this machine.
    const ImageDifference diff = compare_images(img, read_png(ref), 24);
    if (diff.fraction_above > 0.02)
        write_png(std::filesystem::path(::testing::TempDir()) / "embree_actual.png", img);
    EXPECT_LE(diff.fraction_above, 0.02)
        << "max difference " << diff.max_difference << "; wrote " << ::testing::TempDir()
        << "embree_actual.png; rerun with TIDE_UPDATE_REFERENCES=1 after a deliberate change";
}

TEST(EmbreeFilm, ExrHoldsTheLinearValues) {
    REQUIRE_EMBREE();
    if (std::system("ffmpeg -version > /dev/null 2>&1") != 0)
        GTEST_SKIP() << "no ffmpeg to read EXR";
    const int w = 7, h = 3;
    std::vector<float> rgb(std::size_t(w) * h * 3);
    for (std::size_t i = 0; i < rgb.size(); ++i) rgb[i] = 0.01f * float(i) + 0.5f;
    const auto dir = std::filesystem::path(::testing::TempDir());
    write_exr(dir / "t.exr", w, h, rgb.data());
    const std::string cmd = "ffmpeg -loglevel error -y -i " + (dir / "t.exr").string() +
                            " -f rawvideo -pix_fmt gbrpf32le " + (dir / "t.raw").string();
    ASSERT_EQ(std::system(cmd.c_str()), 0);
    std::ifstream in(dir / "t.raw", std::ios::binary);
    std::vector<float> planes(rgb.size());
    in.read(reinterpret_cast<char*>(planes.data()), std::streamsize(planes.size() * 4));
    ASSERT_TRUE(in);
    // gbrp: the G plane, then B, then R.
    const int plane_of[3] = {2, 0, 1};
    for (int c = 0; c < 3; ++c)
        for (int p = 0; p < w * h; ++p)
            EXPECT_FLOAT_EQ(planes[std::size_t(plane_of[c] * w * h + p)],
                            rgb[std::size_t(p) * 3 + std::size_t(c)]);
}

/// A black sphere of radius 0.3 against a white sky, seen from +z at 4 m (37 pixels a metre
/// there), moving along +x at `speed`; the share of the sky it hides in each pixel of the
/// middle row.
std::vector<double> sphere_row(float speed, Real shutter_seconds, int samples,
                               bool particle = false) {
    TriangleMesh sphere = icosphere_mesh(Vec3f(0, 0, 0), 0.3f, 5);
    if (speed != 0) sphere.velocities.assign(sphere.positions.size(), Vec3f(speed, 0, 0));
    RenderScene s = one_object(sphere, diffuse(Vec3::Zero()), 1.0);
    if (particle) {  // the same sphere as one particle drawn as a sphere
        s.objects.clear();
        s.spheres.push_back({"particle", {Vec3f::Zero()}, {0.3f}, diffuse(Vec3::Zero()), {}});
        if (speed != 0) s.spheres[0].velocities = {Vec3f(speed, 0, 0)};
    }
    RenderSettings st = small(320, 80, samples);
    st.shutter_seconds = shutter_seconds;
    EmbreeBackend backend;
    backend.render(s, st);
    const LinearImage& img = *backend.linear();
    std::vector<double> covered(std::size_t(img.width));
    for (int x = 0; x < img.width; ++x)
        covered[std::size_t(x)] =
            1 -
            img.rgb[(std::size_t(img.height / 2) * std::size_t(img.width) + std::size_t(x)) * 3];
    return covered;
}

/// The row's extent where the sphere hides more than `share` of the sky, in pixels (the
/// crossings interpolated between pixel centres).
double extent(const std::vector<double>& row, double share) {
    auto crossing = [&](int from, int step) {
        for (int x = from; x >= 0 && x < int(row.size()); x += step)
            if (row[std::size_t(x)] > share) {
                const double a = row[std::size_t(x - step)], b = row[std::size_t(x)];
                return x - step * (b - share) / (b - a);
            }
        return double(from);
    };
    return crossing(int(row.size()) - 1, -1) - crossing(0, 1);
}

TEST(EmbreeMotionBlur, AMovingSphereDrawsAStreakOfSpeedTimesShutter) {
    // Over the shutter the disc of diameter D sweeps L = v t_s: the row is hidden where the
    // disc passed, fully over D - L in the middle and less towards the ends, over D + L in
    // all; the extent where it hides more than a share q of the sky is D + L (1 - 2q).
    REQUIRE_EMBREE();
    const double fov = 30, distance = 4, height = 80;
    const double pixels_per_m = height / 2 / std::tan(fov * kPi / 360) / distance;
    const std::vector<double> still = sphere_row(0, 0.1, 64);
    for (const float speed : {3.0f, 6.0f}) {
        const std::vector<double> moving = sphere_row(speed, 0.1, 256);
        const double L = speed * 0.1 * pixels_per_m;  // the streak [pixels]
        for (const double q : {0.1, 0.25}) {
            const double grown = extent(moving, q) - extent(still, 0.5);
            std::printf("[ info ] v = %.0f m/s: extent above %.2f grew %.2f px, expected %.2f\n",
                        double(speed), q, grown, L * (1 - 2 * q));
            EXPECT_NEAR(grown, L * (1 - 2 * q), 1.0) << speed << " " << q;
        }
        // The disc's area is kept: the summed hidden share equals the still one's.
        double a = 0, b = 0;
        for (std::size_t x = 0; x < still.size(); ++x) a += still[x], b += moving[x];
        EXPECT_NEAR(b, a, 0.5);
    }
}

TEST(EmbreeMotionBlur, AParticleDrawnAsASphereStreaksAsTheMeshDoes) {
    REQUIRE_EMBREE();
    const std::vector<double> mesh = sphere_row(6, 0.1, 64),
                              particle = sphere_row(6, 0.1, 64, true);
    for (const double q : {0.1, 0.25}) EXPECT_NEAR(extent(particle, q), extent(mesh, q), 0.5) << q;
    EXPECT_GT(extent(particle, 0.1), extent(sphere_row(0, 0.1, 16, true), 0.1) + 10);
}

TEST(EmbreeMotionBlur, ABallThatTurnsAQuarterRoundDrawsAnArcGivenTheShuttersSteps) {
    // A small ball on a 1 m arm turns a quarter round about the view axis while the shutter
    // is open. Given its positions at nine steps it is drawn along the arc, whose centroid
    // lies 0.900 R out along the bisector (R sin(pi/4) / (pi/4)); as two steps it would be
    // the chord, 0.707 R out.
    REQUIRE_EMBREE();
    TriangleMesh ball = icosphere_mesh(Vec3f(1, 0, 0), 0.05f, 3);
    const std::vector<Vec3f> body = ball.positions;
    for (int k = 0; k < 9; ++k) {
        const float a = float(kPi / 2 * k / 8);
        std::vector<Vec3f>& step = ball.shutter_positions.emplace_back();
        for (const Vec3f& p : body)
            step.emplace_back(std::cos(a) * p.x() - std::sin(a) * p.y(),
                              std::sin(a) * p.x() + std::cos(a) * p.y(), p.z());
    }
    RenderScene s = one_object(ball, diffuse(Vec3::Zero()), 1.0);
    s.camera.eye = Vec3(0.5, 0.5, 6);
    s.camera.look_at = Vec3(0.5, 0.5, 0);
    RenderSettings st = small(160, 160, 32);
    st.shutter_seconds = 0.02;
    EmbreeBackend backend;
    backend.render(s, st);
    const embree::PathTracer tracer(s, st);
    const Vec2f origin = tracer.project(Vec3f(0, 0, 0)), arm = tracer.project(Vec3f(1, 0, 0));
    const double pixels_per_m = double(arm.x() - origin.x());
    double sx = 0, sy = 0, hidden = 0;
    const LinearImage& img = *backend.linear();
    for (int y = 0; y < img.height; ++y)
        for (int x = 0; x < img.width; ++x) {
            const double h = 1 - img.rgb[(std::size_t(y) * std::size_t(img.width) + x) * 3];
            sx += h * (x + 0.5 - origin.x()), sy += h * (origin.y() - (y + 0.5)), hidden += h;
        }
    const double out = std::hypot(sx, sy) / hidden / pixels_per_m;
    std::printf("[ info ] the turning ball's centroid: %.3f R out at %.1f degrees\n", out,
                std::atan2(sy, sx) * 180 / kPi);
    EXPECT_NEAR(out, 0.900, 0.02);
    EXPECT_NEAR(std::atan2(sy, sx), kPi / 4, 0.02);
}

TEST(EmbreeMotionBlur, TheMotionLayerHoldsTheFilmMotionOverAFrame) {
    // The sphere's nearest point, 3.7 m from the eye, moving at (3, 1.5, 0) m/s for 1/24 s:
    // on the film f x / z with f = (H / 2) / tan(fov / 2), u to the right, v up.
    REQUIRE_EMBREE();
    TriangleMesh sphere = icosphere_mesh(Vec3f(0, 0, 0), 0.3f, 5);
    sphere.velocities.assign(sphere.positions.size(), Vec3f(3, 1.5f, 0));
    RenderScene s = one_object(sphere, diffuse(Vec3::Constant(0.5)), 1.0);
    RenderSettings st = small(320, 80, 4);
    st.features = true;
    st.frame_seconds = 1.0 / 24;
    EmbreeBackend backend;
    backend.render(s, st);
    const FeatureLayers& f = *backend.features();
    const double focal = 40 / std::tan(30 * kPi / 360);
    const std::size_t centre = std::size_t(40) * 320 + 160;
    EXPECT_NEAR(f.motion[2 * centre], focal * 3 / 24 / 3.7, 0.05);
    EXPECT_NEAR(f.motion[2 * centre + 1], focal * 1.5 / 24 / 3.7, 0.05);
    EXPECT_EQ(f.motion[0], 0);  // the sky
    EXPECT_EQ(f.motion[1], 0);
}

TEST(EmbreeMotionBlur, AStillSceneRendersTheSameWithTheShutterOpen) {
    REQUIRE_EMBREE();
    const TriangleMesh sphere = icosphere_mesh(Vec3f(0, 0, 0), 0.8f, 4);
    const RenderScene s = lit_sphere(sphere);
    RenderSettings st = small(96, 64, 4);
    EmbreeBackend a, b;
    const Image shut = a.render(s, st);
    st.shutter_seconds = 0.02;
    EXPECT_EQ(b.render(s, st).rgba, shut.rgba);
}

}  // namespace
}  // namespace tide::render
