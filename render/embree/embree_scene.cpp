#include "render/embree/embree_scene.h"

#include <embree3/rtcore.h>

#include <algorithm>
#include <cstring>
#include <mutex>
#include <string>

#include "core/error.h"
#include "core/log.h"
#include "core/parallel.h"

namespace tide::render::embree {
namespace {

/// Embree reports errors through this callback (on any of its threads), which must not throw
/// across the C API: the message is kept and raised by check() after the call that failed.
std::mutex g_error_mutex;
std::string g_error;

void on_error(void*, RTCError code, const char* message) {
    std::lock_guard lock(g_error_mutex);
    if (g_error.empty())
        g_error = "Embree error " + std::to_string(int(code)) + ": " + (message ? message : "");
}

void check(const char* what) {
    std::lock_guard lock(g_error_mutex);
    if (g_error.empty()) return;
    std::string e = std::move(g_error);
    g_error.clear();
    throw Error(std::string(what) + ": " + e);
}

/// One device per process: it owns Embree's worker threads, sized to tide's thread limit
/// when the first scene is made.
RTCDevice device() {
    static RTCDevice dev = [] {
        const int threads = ThreadLimit::active();
        const std::string config = "threads=" + std::to_string(threads) + ",start_threads=1";
        RTCDevice d = rtcNewDevice(config.c_str());
        if (!d)
            throw Error("Embree: cannot create a device (error " +
                        std::to_string(int(rtcGetDeviceError(nullptr))) + ")");
        rtcSetDeviceErrorFunction(d, on_error, nullptr);
        return d;
    }();
    return dev;
}

RTCBuildQuality rtc_quality(BuildQuality q) {
    switch (q) {
        case BuildQuality::low:
            return RTC_BUILD_QUALITY_LOW;
        case BuildQuality::medium:
            return RTC_BUILD_QUALITY_MEDIUM;
        case BuildQuality::high:
            return RTC_BUILD_QUALITY_HIGH;
    }
    return RTC_BUILD_QUALITY_MEDIUM;
}

void to_rtc(const Ray& r, RTCRayHit& rh) {
    rh.ray.org_x = r.origin.x();
    rh.ray.org_y = r.origin.y();
    rh.ray.org_z = r.origin.z();
    rh.ray.dir_x = r.direction.x();
    rh.ray.dir_y = r.direction.y();
    rh.ray.dir_z = r.direction.z();
    rh.ray.tnear = r.t_near;
    rh.ray.tfar = r.t_far;
    rh.ray.time = r.time;
    rh.ray.mask = 0xFFFFFFFFu;  // Debian builds Embree with ray masks on: set it or miss all
    rh.ray.id = 0;
    rh.ray.flags = 0;
    rh.hit.geomID = RTC_INVALID_GEOMETRY_ID;
    rh.hit.instID[0] = RTC_INVALID_GEOMETRY_ID;
}

void user_bounds(const RTCBoundsFunctionArguments* args) {
    const auto* g = static_cast<const UserGeometry*>(args->geometryUserPtr);
    Vec3f lo, hi;
    g->bounds(args->primID, lo, hi);
    args->bounds_o->lower_x = lo.x();
    args->bounds_o->lower_y = lo.y();
    args->bounds_o->lower_z = lo.z();
    args->bounds_o->upper_x = hi.x();
    args->bounds_o->upper_y = hi.y();
    args->bounds_o->upper_z = hi.z();
}

/// The N-wide callback of Embree 3, written once for single rays and packets alike.
void user_intersect(const RTCIntersectFunctionNArguments* args) {
    const auto* g = static_cast<const UserGeometry*>(args->geometryUserPtr);
    RTCRayHitN* rayhit = args->rayhit;
    RTCRayN* rays = RTCRayHitN_RayN(rayhit, args->N);
    RTCHitN* hits = RTCRayHitN_HitN(rayhit, args->N);
    for (unsigned i = 0; i < args->N; ++i) {
        if (args->valid[i] != -1) continue;
        Ray r{{RTCRayN_org_x(rays, args->N, i), RTCRayN_org_y(rays, args->N, i),
               RTCRayN_org_z(rays, args->N, i)},
              {RTCRayN_dir_x(rays, args->N, i), RTCRayN_dir_y(rays, args->N, i),
               RTCRayN_dir_z(rays, args->N, i)},
              RTCRayN_tnear(rays, args->N, i),
              RTCRayN_tfar(rays, args->N, i)};
        float t;
        Vec3f n;
        if (!g->intersect(args->primID, r, t, n)) continue;
        RTCRayN_tfar(rays, args->N, i) = t;
        RTCHitN_Ng_x(hits, args->N, i) = n.x();
        RTCHitN_Ng_y(hits, args->N, i) = n.y();
        RTCHitN_Ng_z(hits, args->N, i) = n.z();
        RTCHitN_u(hits, args->N, i) = 0;
        RTCHitN_v(hits, args->N, i) = 0;
        RTCHitN_primID(hits, args->N, i) = args->primID;
        RTCHitN_geomID(hits, args->N, i) = args->geomID;
        RTCHitN_instID(hits, args->N, i, 0) = args->context->instID[0];
    }
}

void user_occluded(const RTCOccludedFunctionNArguments* args) {
    const auto* g = static_cast<const UserGeometry*>(args->geometryUserPtr);
    for (unsigned i = 0; i < args->N; ++i) {
        if (args->valid[i] != -1) continue;
        Ray r{{RTCRayN_org_x(args->ray, args->N, i), RTCRayN_org_y(args->ray, args->N, i),
               RTCRayN_org_z(args->ray, args->N, i)},
              {RTCRayN_dir_x(args->ray, args->N, i), RTCRayN_dir_y(args->ray, args->N, i),
               RTCRayN_dir_z(args->ray, args->N, i)},
              RTCRayN_tnear(args->ray, args->N, i),
              RTCRayN_tfar(args->ray, args->N, i)};
        float t;
        Vec3f n;
        if (g->intersect(args->primID, r, t, n))
            RTCRayN_tfar(args->ray, args->N, i) = -std::numeric_limits<float>::infinity();
    }
}

}  // namespace

struct Scene::Handles {
    RTCScene scene = nullptr;
};

Scene::Scene(BuildQuality quality) : h_(new Handles), quality_(quality) {
    h_->scene = rtcNewScene(device());
    check("rtcNewScene");
    rtcSetSceneBuildQuality(h_->scene, rtc_quality(quality));
    // Robust traversal: no ray slips between two triangles that share an edge, which a
    // refracting path would turn into a light leak.
    rtcSetSceneFlags(h_->scene, RTC_SCENE_FLAG_ROBUST);
}

Scene::~Scene() {
    if (h_->scene) rtcReleaseScene(h_->scene);
    delete h_;
}

/// Commits a filled geometry into the scene (its index is the next in call order).
unsigned Scene::attach(RTCGeometry g, const char* what) {
    rtcSetGeometryBuildQuality(g, rtc_quality(quality_));
    rtcSetGeometryMask(g, 0xFFFFFFFFu);  // explicit: Embree 4's default is 1
    rtcCommitGeometry(g);
    const unsigned id = rtcAttachGeometry(h_->scene, g);
    rtcReleaseGeometry(g);
    check(what);
    if (id != count_) throw Error("Embree: geometry ids are not sequential");
    return count_++;
}

unsigned Scene::add(const TriangleMesh& mesh, float shutter) {
    RTCGeometry g = rtcNewGeometry(device(), RTC_GEOMETRY_TYPE_TRIANGLE);
    const std::size_t n = mesh.positions.size();
    const bool moves = shutter > 0 && mesh.velocities.size() == n && n > 0;
    // More than two steps where the mesh carries them (a turning body), all of n positions.
    const bool stepped = shutter > 0 && mesh.shutter_positions.size() > 2 &&
                         std::all_of(mesh.shutter_positions.begin(), mesh.shutter_positions.end(),
                                     [n](const auto& step) { return step.size() == n; });
    const unsigned steps = stepped ? unsigned(mesh.shutter_positions.size()) : moves ? 2u : 1u;
    static_assert(sizeof(Vec3f) == 3 * sizeof(float) && sizeof(Tri) == 3 * sizeof(std::int32_t));
    if (steps > 1) rtcSetGeometryTimeStepCount(g, steps);
    for (unsigned step = 0; step < steps; ++step) {
        auto* v = static_cast<Vec3f*>(rtcSetNewGeometryBuffer(
            g, RTC_BUFFER_TYPE_VERTEX, step, RTC_FORMAT_FLOAT3, 3 * sizeof(float), n));
        check("rtcSetNewGeometryBuffer");
        if (steps == 1 || stepped) {
            const auto& from = stepped ? mesh.shutter_positions[step] : mesh.positions;
            std::memcpy(static_cast<void*>(v), from.data(), n * sizeof(Vec3f));
            continue;
        }
        const float along = (step == 0 ? -0.5f : 0.5f) * shutter;
        for (std::size_t i = 0; i < n; ++i) v[i] = mesh.positions[i] + along * mesh.velocities[i];
    }
    auto* t = static_cast<std::uint32_t*>(
        rtcSetNewGeometryBuffer(g, RTC_BUFFER_TYPE_INDEX, 0, RTC_FORMAT_UINT3,
                                3 * sizeof(std::uint32_t), mesh.triangles.size()));
    check("rtcSetNewGeometryBuffer");
    std::memcpy(t, mesh.triangles.data(), mesh.triangles.size() * sizeof(Tri));
    return attach(g, "adding a triangle mesh");
}

unsigned Scene::add_spheres(const std::vector<Vec3f>& centers, const std::vector<float>& radii,
                            const std::vector<Vec3f>& velocities, float shutter) {
    RTCGeometry g = rtcNewGeometry(device(), RTC_GEOMETRY_TYPE_SPHERE_POINT);
    const bool moves = shutter > 0 && velocities.size() == centers.size() && !centers.empty();
    if (moves) rtcSetGeometryTimeStepCount(g, 2);
    for (unsigned step = 0; step < (moves ? 2u : 1u); ++step) {
        auto* v = static_cast<float*>(rtcSetNewGeometryBuffer(
            g, RTC_BUFFER_TYPE_VERTEX, step, RTC_FORMAT_FLOAT4, 4 * sizeof(float), centers.size()));
        check("rtcSetNewGeometryBuffer");
        const float along = moves ? (step == 0 ? -0.5f : 0.5f) * shutter : 0.0f;
        for (std::size_t i = 0; i < centers.size(); ++i) {
            const Vec3f c = moves ? Vec3f(centers[i] + along * velocities[i]) : centers[i];
            v[4 * i + 0] = c.x();
            v[4 * i + 1] = c.y();
            v[4 * i + 2] = c.z();
            v[4 * i + 3] = radii[i];
        }
    }
    return attach(g, "adding spheres");
}

unsigned Scene::add_user(const UserGeometry& geometry) {
    RTCGeometry g = rtcNewGeometry(device(), RTC_GEOMETRY_TYPE_USER);
    rtcSetGeometryUserPrimitiveCount(g, unsigned(geometry.size()));
    rtcSetGeometryUserData(g, const_cast<UserGeometry*>(&geometry));
    rtcSetGeometryBoundsFunction(g, user_bounds, nullptr);
    rtcSetGeometryIntersectFunction(g, user_intersect);
    rtcSetGeometryOccludedFunction(g, user_occluded);
    return attach(g, "adding user geometry");
}

void Scene::commit() {
    rtcCommitScene(h_->scene);
    check("building the BVH");
}

Hit Scene::intersect(const Ray& ray) const {
    RTCIntersectContext ctx;
    rtcInitIntersectContext(&ctx);
    RTCRayHit rh;
    to_rtc(ray, rh);
    rtcIntersect1(h_->scene, &ctx, &rh);
    Hit hit;
    if (rh.hit.geomID == RTC_INVALID_GEOMETRY_ID) return hit;
    hit.t = rh.ray.tfar;
    hit.geometry = rh.hit.geomID;
    hit.primitive = rh.hit.primID;
    hit.u = rh.hit.u;
    hit.v = rh.hit.v;
    hit.normal = {rh.hit.Ng_x, rh.hit.Ng_y, rh.hit.Ng_z};
    return hit;
}

bool Scene::occluded(const Ray& ray) const {
    RTCIntersectContext ctx;
    rtcInitIntersectContext(&ctx);
    RTCRayHit rh;
    to_rtc(ray, rh);
    rtcOccluded1(h_->scene, &ctx, &rh.ray);
    return rh.ray.tfar < 0;  // Embree marks an occluded ray with tfar = -inf
}

void Scene::intersect16(const Ray* rays, const bool* active, Hit* hits) const {
    alignas(64) int valid[16];
    alignas(64) RTCRayHit16 rh;
    for (int i = 0; i < 16; ++i) {
        valid[i] = active[i] ? -1 : 0;
        const Ray& r = rays[i];
        rh.ray.org_x[i] = r.origin.x();
        rh.ray.org_y[i] = r.origin.y();
        rh.ray.org_z[i] = r.origin.z();
        rh.ray.dir_x[i] = r.direction.x();
        rh.ray.dir_y[i] = r.direction.y();
        rh.ray.dir_z[i] = r.direction.z();
        rh.ray.tnear[i] = r.t_near;
        rh.ray.tfar[i] = r.t_far;
        rh.ray.time[i] = r.time;
        rh.ray.mask[i] = 0xFFFFFFFFu;
        rh.ray.id[i] = unsigned(i);
        rh.ray.flags[i] = 0;
        rh.hit.geomID[i] = RTC_INVALID_GEOMETRY_ID;
        rh.hit.instID[0][i] = RTC_INVALID_GEOMETRY_ID;
    }
    RTCIntersectContext ctx;
    rtcInitIntersectContext(&ctx);
    ctx.flags = RTC_INTERSECT_CONTEXT_FLAG_COHERENT;
    rtcIntersect16(valid, h_->scene, &ctx, &rh);
    for (int i = 0; i < 16; ++i) {
        Hit& hit = hits[i];
        hit = Hit{};
        if (!active[i] || rh.hit.geomID[i] == RTC_INVALID_GEOMETRY_ID) continue;
        hit.t = rh.ray.tfar[i];
        hit.geometry = rh.hit.geomID[i];
        hit.primitive = rh.hit.primID[i];
        hit.u = rh.hit.u[i];
        hit.v = rh.hit.v[i];
        hit.normal = {rh.hit.Ng_x[i], rh.hit.Ng_y[i], rh.hit.Ng_z[i]};
    }
}

const char* version() { return RTC_VERSION_STRING; }

}  // namespace tide::render::embree
