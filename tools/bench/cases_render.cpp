/// Render bench: one 1920x1080 preview frame of a ~1M-triangle liquid-like blob.
#include <sys/resource.h>

#include <Eigen/Geometry>
#include <chrono>
#include <cmath>

#include "render/render.h"
#include "tools/bench/bench.h"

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
