/// Render bench: one 1920x1080 preview frame of a ~1M-triangle liquid-like blob.
#include <sys/resource.h>

#include <Eigen/Geometry>
#include <chrono>
#include <cmath>

#include "core/implicit_field.h"
#include "core/obstacles.h"
#include "core/parallel.h"
#include "core/timer.h"
#include "pipelines/scene.h"
#include "render/denoise.h"
#include "render/render.h"
#include "render/render_params.h"
#include "surfacing/marching_cubes.h"
#include "tools/bench/bench.h"
#ifdef TIDE_WITH_EMBREE
#include "render/embree/embree_backend.h"
#include "render/embree/embree_scene.h"
#endif

namespace tide::bench {
namespace {

/// A lumpy closed surface (a sphere with low-frequency bumps, like a settling splash) as a
/// latitude-longitude grid with about `triangles` triangles and area-weighted vertex normals.
TriangleMesh blob(long triangles) {
    // 2 * lon * (lat - 1) triangles with lon = 2 * lat.
    const int lat = std::max(4, int(std::lround(std::sqrt(double(triangles) / 4.0))));
    const int lon = 2 * lat;
    const Vec3f center(0.5f, 0.4f, 0.5f);
    auto surface = [&](double theta, double phi) {
        double r = 0.35 * (1 + 0.08 * std::sin(6 * theta) * std::cos(5 * phi) +
                           0.04 * std::sin(11 * phi + 3 * theta));
        return Vec3f(center + Vec3f(float(r * std::sin(theta) * std::cos(phi)),
                                    float(r * std::cos(theta)),
                                    float(r * std::sin(theta) * std::sin(phi))));
    };
    TriangleMesh m;
    m.positions.push_back(surface(0, 0));  // north pole
    for (int i = 1; i < lat; ++i)
        for (int j = 0; j < lon; ++j)
            m.positions.push_back(surface(M_PI * i / lat, 2 * M_PI * j / lon));
    m.positions.push_back(surface(M_PI, 0));  // south pole
    const int south = int(m.positions.size()) - 1;
    auto ring = [&](int i, int j) { return 1 + (i - 1) * lon + (j % lon); };
    // Counter-clockwise seen from outside.
    for (int j = 0; j < lon; ++j) m.triangles.push_back(Tri(0, ring(1, j + 1), ring(1, j)));
    for (int i = 1; i + 1 < lat; ++i)
        for (int j = 0; j < lon; ++j) {
            m.triangles.push_back(Tri(ring(i, j), ring(i, j + 1), ring(i + 1, j)));
            m.triangles.push_back(Tri(ring(i, j + 1), ring(i + 1, j + 1), ring(i + 1, j)));
        }
    for (int j = 0; j < lon; ++j)
        m.triangles.push_back(Tri(south, ring(lat - 1, j), ring(lat - 1, j + 1)));

    m.normals.assign(m.positions.size(), Vec3f::Zero());
    for (const Tri& t : m.triangles) {
        Vec3f n =
            (m.positions[t[1]] - m.positions[t[0]]).cross(m.positions[t[2]] - m.positions[t[0]]);
        for (int k = 0; k < 3; ++k) m.normals[t[k]] += n;
    }
    for (Vec3f& n : m.normals) n.normalize();
    return m;
}

/// CPU seconds of the whole process (llvmpipe's rasteriser threads included): on a shared
/// machine a steadier figure than wall time.
double cpu_seconds() {
    rusage r{};
    getrusage(RUSAGE_SELF, &r);
    return double(r.ru_utime.tv_sec + r.ru_stime.tv_sec) +
           1e-6 * double(r.ru_utime.tv_usec + r.ru_stime.tv_usec);
}

}  // namespace

Result bench_osmesa_frame(const Args& args) {
    using Clock = std::chrono::steady_clock;
    const long target = args.size > 0 ? args.size : 1'000'000;
    const TriangleMesh mesh = blob(target);

    render::RenderScene scene;
    scene.lights.push_back(render::Light{});
    // Closed, like a marching-cubes surface of a padded grid: back faces are culled.
    scene.objects.push_back(render::Object{"blob", &mesh, render::Material{}, /*closed=*/true});
    render::RenderSettings settings;
    settings.width = 1920;
    settings.height = 1080;
    settings.samples = 4;
    settings.threads = args.threads;

    auto backend = render::make_backend("osmesa");
    // The first frame also creates the context and compiles the shaders.
    auto t0 = Clock::now();
    backend->render(scene, settings);
    const double first = std::chrono::duration<double>(Clock::now() - t0).count();

    // At least 3 timed frames, more while under 2 s; each uploads the mesh again, as the
    // render stage does for every new frame of a simulation.
    int frames = 0;
    t0 = Clock::now();
    const double cpu0 = cpu_seconds();
    double total = 0;
    while (frames < 3 || total < 2.0) {
        backend->render(scene, settings);
        ++frames;
        total = std::chrono::duration<double>(Clock::now() - t0).count();
    }

    Result r;
    r.name = "osmesa_frame";
    r.size = long(mesh.triangles.size());
    r.wall_s = total / frames;  // per frame
    r.throughput = frames / total;
    r.unit = "frames/s";
    r.extra["triangles"] = double(mesh.triangles.size());
    r.extra["width"] = settings.width;
    r.extra["height"] = settings.height;
    r.extra["samples"] = settings.samples;
    r.extra["frames"] = frames;
    r.extra["first_frame_s"] = first;
    r.extra["cpu_s_per_frame"] = (cpu_seconds() - cpu0) / frames;
    return r;
}

}  // namespace tide::bench

#ifdef TIDE_WITH_EMBREE
namespace tide::bench {
namespace {

/// A ball_in_tank-like frame without a simulation: the preset's glass tank (its obstacle
/// meshed as the render stage does), water with a rippled top and the half-sunk ball.
struct TankFrame {
    TriangleMesh tank, water, ball;
};

TriangleMesh mesh_field(const Aabb& box, Real voxel, const std::function<Real(const Vec3&)>& sdf) {
    const Vec3i dims = (box.size() / voxel).array().ceil().cast<int>() + 1;
    ScalarGrid<float> field(dims, box.min, voxel);
    parallel_for(
        0, std::size_t(dims.z()),
        [&](std::size_t k) {
            for (int j = 0; j < dims.y(); ++j)
                for (int i = 0; i < dims.x(); ++i)
                    field(i, j, int(k)) = float(-sdf(field.position(i, j, int(k))));
        },
        1);
    TriangleMesh m = surfacing::marching_cubes(field, 0.0f);
    return m;
}

TankFrame tank_frame() {
    TankFrame f;
    const BoxContainerObstacle tank("tank", Vec3(0, 0, 0), Vec3(1, 0.8, 1), 0.02, true);
    // (as the render stage draws a tank: its exact walls, pipelines/shot.cpp)
    f.tank = tank_mesh(tank.inner_min().cast<float>(), tank.inner_max().cast<float>(),
                       float(tank.wall()), tank.open_top());
    f.water =
        mesh_field(Aabb{Vec3::Constant(-0.02), Vec3(1.02, 0.6, 1.02)}, 0.01, [](const Vec3& p) {
            const Vec3 q = (p - Vec3(0.5, 0.25, 0.5)).cwiseAbs() - Vec3(0.505, 0.25, 0.505);
            const Real box = std::min(q.maxCoeff(), Real(0)) + q.cwiseMax(0).norm();
            const Real r = (Vec3(p.x(), 0, p.z()) - Vec3(0.5, 0, 0.5)).norm();
            const Real top = p.y() - (0.45 + 0.015 * std::cos(40 * r) * std::exp(-2 * r));
            return std::max(box, top);
        });
    compute_vertex_normals(f.water);
    f.ball = icosphere_mesh(Vec3f(0.5f, 0.45f, 0.5f), 0.1f, 4);
    return f;
}

/// The render block of a preset, read exactly as the render stage reads it.
render::RenderParams preset_render(const std::string& preset) {
    pipelines::Scene scene = pipelines::load_scene(preset);
    JsonReader r(scene.doc.at("render"), scene.file.string(), "/render");
    return render::read_render_params(r);
}

}  // namespace

Result bench_embree_primary(const Args& args) {
    const long target = args.size > 0 ? args.size : 1'000'000;
    const TriangleMesh mesh = blob(target);
    render::RenderScene scene;
    // Close enough that the blob fills about 85 % of the frame.
    scene.camera.eye = Vec3(0.5, 0.45, 1.12);
    scene.camera.look_at = Vec3(0.5, 0.4, 0.5);
    scene.camera.fov_deg = 40;
    scene.objects.push_back(render::Object{"blob", &mesh, render::Material{}, true});
    render::RenderSettings settings;
    settings.width = 1920;
    settings.height = 1080;
    settings.samples = 1;
    settings.path_trace = false;  // the clay view: shaded camera rays only
    render::EmbreeBackend backend;
    backend.render(scene, settings);  // warm-up: device, threads, page faults
    double trace = 0, build = 0;
    std::uint64_t rays = 0;
    int frames = 0;
    while (frames < 3 || trace < 2.0) {
        backend.render(scene, settings);
        const auto& st = backend.stats();
        trace += st.seconds - st.build_seconds;
        build += st.build_seconds;
        rays += st.rays;
        ++frames;
    }
    const Image& img = backend.render(scene, settings);
    long hits = 0;  // pixels not showing the sky
    const Vec3 sky = scene.background * scene.environment_intensity;
    for (std::size_t p = 0; p < img.rgba.size() / 4; ++p)
        hits += std::abs(img.rgba[p * 4 + 2] - render::ToneCurve(settings)(float(sky.z()))) > 1;
    Result r;
    r.name = "embree_primary";
    r.size = long(mesh.triangles.size());
    r.wall_s = trace / frames;
    r.throughput = double(rays) / trace;
    r.unit = "rays/s";
    r.extra["hit_fraction"] = double(hits) / double(img.rgba.size() / 4);
    r.extra["bvh_build_s"] = build / frames;
    r.extra["frames"] = frames;
    return r;
}

/// A ball_in_tank_final frame without its simulation (tank_frame), with the preset's camera,
/// lights and materials.
struct TankShot {
    TankFrame f = tank_frame();
    render::RenderParams p = preset_render("ball_in_tank_final");
    render::RenderScene scene = p.scene();
    TankShot(const TankShot&) = delete;  // (the scene points into the meshes)
    TankShot() {
        scene.objects.push_back({"liquid", &f.water, p.material_for("liquid", false), true});
        scene.objects.push_back({"ball", &f.ball, p.material_for("ball", false), true});
        scene.objects.push_back({"tank", &f.tank, p.material_for("tank", true), true});
    }
    std::size_t triangles() const {
        return f.water.triangles.size() + f.ball.triangles.size() + f.tank.triangles.size();
    }
};

/// A viscous_drip_final frame without its simulation: honey spread on the shelf, a thread
/// over the edge and a pile on the floor, on viscous_drip's lattice; the preset's camera,
/// lights and film (1920x1080).
struct DripShot {
    static constexpr Real d0 = 0.01;
    std::vector<Vec3> honey = make_honey();
    pipelines::Scene preset = pipelines::load_scene("viscous_drip");
    ObstacleSet obstacles = read_preset_obstacles(preset);
    ImplicitLiquid field{honey, d0 / 2, ImplicitParams{}, &obstacles};
    TriangleMesh shelf = box_mesh(Vec3f(0.05f, 0.3f, 0.1f), Vec3f(0.35f, 0.34f, 0.5f));
    render::RenderParams p = preset_render("viscous_drip_final");
    render::RenderScene scene = p.scene();
    DripShot(const DripShot&) = delete;  // (the scene points into the honey and shelf)
    DripShot() {
        std::vector<Vec3f> points;
        for (const Vec3& x : honey) points.push_back(x.cast<float>());
        scene.implicits.push_back({"honey", &field, points, p.material_for("honey", false)});
        scene.objects.push_back({"shelf", &shelf, p.material_for("shelf", true), true});
    }
    static std::vector<Vec3> make_honey() {
        std::vector<Vec3> honey;
        for (Real x = 0.22; x <= 0.36; x += d0)  // the puddle, its lip over the edge
            for (Real z = 0.22; z <= 0.38; z += d0)
                for (Real y = 0.345; y <= 0.37; y += d0) honey.emplace_back(x, y, z);
        for (Real y = 0.05; y <= 0.34; y += d0) honey.emplace_back(0.365, y, 0.3);  // the thread
        for (Real x = 0.32; x <= 0.41; x += d0)                                     // the pile
            for (Real z = 0.26; z <= 0.34; z += d0)
                for (Real y = 0.006; y <= 0.05 - 0.4 * std::hypot(x - 0.365, z - 0.3); y += d0)
                    honey.emplace_back(x, y, z);
        return honey;
    }
    static ObstacleSet read_preset_obstacles(const pipelines::Scene& preset) {
        JsonReader ob(preset.doc, preset.file.string());
        return ObstacleSet(read_obstacles(ob, preset.dir));
    }
};

Result bench_embree_frame(const Args& args) {
    // (--size: samples; by default the preset's own, denoised as the preset is)
    const TankShot shot;
    render::RenderSettings settings = shot.p.settings;
    if (args.size > 0) settings.samples = int(args.size);
    render::EmbreeBackend backend;
    backend.render(shot.scene, settings);
    const auto& st = backend.stats();
    Result r;
    r.name = "embree_frame";
    r.size = settings.samples;
    r.wall_s = st.seconds;
    r.throughput = double(st.rays) / st.seconds;
    r.unit = "rays/s";
    r.extra["width"] = settings.width;
    r.extra["height"] = settings.height;
    r.extra["samples"] = settings.samples;
    r.extra["max_specular_bounces"] = settings.max_specular_bounces;
    r.extra["triangles"] = double(shot.triangles());
    r.extra["bvh_build_s"] = st.build_seconds;
    r.extra["denoise_s"] = st.denoise_seconds;  // (within wall_s: the preset denoises)
    return r;
}

Result bench_implicit_frame(const Args& args) {
    // (--size: samples)
    const DripShot shot;
    render::RenderSettings settings = shot.p.settings;
    settings.samples = args.size > 0 ? int(args.size) : 16;
    render::EmbreeBackend backend;
    backend.render(shot.scene, settings);
    const auto& st = backend.stats();
    Result r;
    r.name = "implicit_frame";
    r.size = long(shot.honey.size());
    r.wall_s = st.seconds;
    r.throughput = double(st.rays) / st.seconds;
    r.unit = "rays/s";
    r.extra["particles"] = double(shot.honey.size());
    r.extra["bricks"] = double(shot.field.bricks().size());
    r.extra["samples"] = settings.samples;
    return r;
}

Result bench_denoise(const Args& args) {
    // The denoiser judged on a ball_in_tank_final and a viscous_drip frame (the frames of
    // embree_frame and implicit_frame) at a quarter of 1920x1080 each way (--size: the
    // divisor; 1 = full size), against 1024 samples: relMSE (render/denoise.h) of 16 samples
    // denoised and of 64 samples as they are, over all pixels and over the 5 % on the
    // reference's sharpest edges (the tank's rim, the ball's silhouette, the thread); then
    // the filter's time on a full 1920x1080 film of 16 samples.
    const int divisor = args.size > 0 ? int(args.size) : 4;
    Timer total;
    Result r;
    r.name = "denoise";
    r.size = divisor;
    r.unit = "Mpixel/s";
    auto judge = [&](const render::RenderScene& scene, render::RenderSettings settings,
                     const std::string& name) {
        settings.width /= divisor, settings.height /= divisor;
        auto film = [&](int samples, bool denoised, int fresnel_splits = -1) {
            render::RenderSettings s = settings;
            s.samples = samples, s.denoise = denoised, s.seed = std::uint64_t(samples) + 7;
            if (fresnel_splits >= 0) s.fresnel_splits = fresnel_splits;
            render::EmbreeBackend backend;
            backend.render(scene, s);
            return *backend.linear();
        };
        const render::LinearImage reference = film(1024, false);
        const render::LinearImage denoised = film(16, true), noisy = film(16, false),
                                  better = film(64, false);
        const std::vector<char> edges = render::edge_pixels(reference, 0.05);
        r.extra["error_16spp_" + name] = render::relative_mse(noisy, reference);
        r.extra["error_16spp_denoised_" + name] = render::relative_mse(denoised, reference);
        r.extra["error_64spp_" + name] = render::relative_mse(better, reference);
        r.extra["edge_error_16spp_denoised_" + name] =
            render::relative_mse(denoised, reference, &edges);
        r.extra["edge_error_64spp_" + name] = render::relative_mse(better, reference, &edges);
        // The preset's own samples denoised, against 16 samples that choose one way at each
        // glass surface (the renderer before fresnel_splits).
        r.extra["error_preset_denoised_" + name] =
            render::relative_mse(film(settings.samples, true), reference);
        r.extra["error_16spp_unsplit_" + name] =
            render::relative_mse(film(16, false, 0), reference);
    };
    const TankShot tank;
    judge(tank.scene, tank.p.settings, "tank");
    {
        const DripShot drip;
        judge(drip.scene, drip.p.settings, "drip");
    }
    // The headline fields: the two frames' mean.
    for (const char* field : {"error_16spp_denoised", "error_64spp"})
        r.extra[field] =
            (r.extra[std::string(field) + "_tank"] + r.extra[std::string(field) + "_drip"]) / 2;
    render::RenderSettings full = tank.p.settings;
    full.samples = 16, full.denoise = true;
    render::EmbreeBackend backend;
    backend.render(tank.scene, full);
    const double seconds = backend.stats().denoise_seconds;
    r.extra["denoise_ms"] = 1000 * seconds;
    r.extra["render_16spp_s"] = backend.stats().seconds - seconds;
    r.throughput = double(full.width) * double(full.height) * 1e-6 / seconds;
    r.wall_s = total.seconds();
    return r;
}

Result bench_bvh_build(const Args& args) {
    const long target = args.size > 0 ? args.size : 1'000'000;
    const TriangleMesh mesh = blob(target);
    double total = 0;
    int builds = 0;
    while (builds < 3 || total < 2.0) {
        Timer t;
        render::embree::Scene bvh;
        bvh.add(mesh);
        bvh.commit();
        total += t.seconds();
        ++builds;
    }
    Result r;
    r.name = "bvh_build";
    r.size = long(mesh.triangles.size());
    r.wall_s = total / builds;
    r.throughput = double(mesh.triangles.size()) * builds / total;
    r.unit = "triangles/s";
    r.extra["s_per_1M_triangles"] = total / builds / (double(mesh.triangles.size()) * 1e-6);
    return r;
}

}  // namespace tide::bench
#endif
