#include "render/embree/path_tracer.h"

#include <algorithm>
#include <cmath>
#include <cstring>

#include "core/error.h"
#include "core/timer.h"
#include "render/embree/implicit_geometry.h"

namespace tide::render::embree {
namespace {

constexpr float kPi = 3.14159265358979f;
constexpr float kFar = std::numeric_limits<float>::infinity();

Vec3f to_f(const Vec3& v) { return v.cast<float>(); }

/// An orthonormal basis around unit n (Duff et al. 2017, branchless).
void basis(const Vec3f& n, Vec3f& t, Vec3f& b) {
    const float s = std::copysign(1.0f, n.z());
    const float a = -1.0f / (s + n.z());
    const float c = n.x() * n.y() * a;
    t = Vec3f(1 + s * n.x() * n.x() * a, s * c, -s * n.x());
    b = Vec3f(c, s + n.y() * n.y() * a, -n.y());
}

/// Cosine-weighted direction around unit n (Malley's method).
Vec3f cosine_sample(const Vec3f& n, float u, float v) {
    Vec3f t, b;
    basis(n, t, b);
    const float r = std::sqrt(u), phi = 2 * kPi * v;
    return (t * (r * std::cos(phi)) + b * (r * std::sin(phi)) +
            n * std::sqrt(std::max(0.0f, 1 - u)))
        .normalized();
}

/// A direction within angle acos(cos_max) of unit axis a, uniform in solid angle.
Vec3f cone_sample(const Vec3f& a, float cos_max, float u, float v) {
    Vec3f t, b;
    basis(a, t, b);
    const float c = 1 - u * (1 - cos_max), s = std::sqrt(std::max(0.0f, 1 - c * c));
    const float phi = 2 * kPi * v;
    return (t * (s * std::cos(phi)) + b * (s * std::sin(phi)) + a * c).normalized();
}

/// Unpolarised Fresnel reflectance of a smooth dielectric interface (n1 -> n2), with cos_i
/// the cosine on the incident side; 1 under total internal reflection. cos_t is returned.
float fresnel(float cos_i, float n1, float n2, float& cos_t) {
    const float eta = n1 / n2;
    const float k = 1 - eta * eta * (1 - cos_i * cos_i);
    if (k <= 0) {
        cos_t = 0;
        return 1;
    }
    cos_t = std::sqrt(k);
    const float rs = (n1 * cos_i - n2 * cos_t) / (n1 * cos_i + n2 * cos_t);
    const float rp = (n1 * cos_t - n2 * cos_i) / (n1 * cos_t + n2 * cos_i);
    return 0.5f * (rs * rs + rp * rp);
}

/// The power heuristic's weight (beta = 2) of a sample drawn with density a, against a second
/// strategy's density b for the same direction.
float power_heuristic(float a, float b) { return a * a / (a * a + b * b); }

float schlick(float f0, float cos) {
    const float m = std::clamp(1 - cos, 0.0f, 1.0f);
    return f0 + (1 - f0) * m * m * m * m * m;
}

float max_component(const Vec3f& v) { return v.maxCoeff(); }

Vec3f exp_neg(const Vec3f& sigma, float d) {
    return Vec3f(std::exp(-sigma.x() * d), std::exp(-sigma.y() * d), std::exp(-sigma.z() * d));
}

bool contains(const MediumStack& m, int o) {
    for (int i = 0; i < m.size; ++i)
        if (m.object[std::size_t(i)] == o) return true;
    return false;
}
void push(MediumStack& m, int o) {
    if (m.size < int(m.object.size())) m.object[std::size_t(m.size++)] = o;
}
void remove(MediumStack& m, int o) {
    for (int i = 0; i < m.size; ++i)
        if (m.object[std::size_t(i)] == o) {
            for (int j = i + 1; j < m.size; ++j)
                m.object[std::size_t(j - 1)] = m.object[std::size_t(j)];
            --m.size;
            return;
        }
}

/// A ray origin just off the surface at p on the side of n, by a few ulps of p's coordinates
/// (Wächter & Binder 2019, Ray Tracing Gems ch. 6): no self-intersection at any scale,
/// and no measurable shortening of paths (Beer-Lambert stays exact).
Vec3f offset(const Vec3f& p, const Vec3f& n) {
    constexpr float kOrigin = 1.0f / 32.0f, kFloatScale = 1.0f / 65536.0f, kIntScale = 256.0f;
    Vec3f out;
    for (int c = 0; c < 3; ++c) {
        const int of = int(kIntScale * n[c]);
        std::int32_t bits;
        std::memcpy(&bits, &p[c], 4);
        bits += (p[c] < 0) ? -of : of;
        float moved;
        std::memcpy(&moved, &bits, 4);
        out[c] = std::abs(p[c]) < kOrigin ? p[c] + kFloatScale * n[c] : moved;
    }
    return out;
}

/// 1, 2 or 5 times a power of ten, at most x (a checker cell a person reads as a scale).
float nice_floor(float x) {
    const float p = std::pow(10.0f, std::floor(std::log10(x)));
    const float m = x / p;
    return p * (m >= 5 ? 5 : m >= 2 ? 2 : 1);
}

}  // namespace

struct PathTracer::Intersection {
    enum class Kind { none, mesh, ground, light } kind = Kind::none;
    float t = 0;
    Vec3f p{0, 0, 0};
    Vec3f ng{0, 1, 0};        ///< unit geometric normal, outward
    Vec3f ns{0, 1, 0};        ///< unit shading normal, outward
    int index = -1;           ///< object (mesh) or light (light)
    Vec3f velocity{0, 0, 0};  ///< of a moving mesh's surface there [m/s]
    float slack = 0;          ///< how far a path must leave the point to be off the surface
};

/// A path's next origin off the surface point x on the side of n.
Vec3f PathTracer::leave(const Intersection& x, const Vec3f& n) {
    return offset(x.slack > 0 ? Vec3f(x.p + n * x.slack) : x.p, n);
}

PathTracer::PathTracer(const RenderScene& scene, const RenderSettings& settings)
    : scene_(scene), settings_(settings) {
    Timer timer;
    for (std::size_t i = 0; i < scene.objects.size(); ++i) {
        const auto& o = scene.objects[i];
        if (!o.mesh || o.mesh->empty()) continue;
        bvh_.add(*o.mesh, float(settings.shutter_seconds));
        object_of_geometry_.push_back(unsigned(i));
    }
    for (std::size_t i = 0; i < scene.spheres.size(); ++i) {
        const SphereSet& set = scene.spheres[i];
        if (set.centers.empty()) continue;
        bvh_.add_spheres(set.centers, set.radii, set.velocities, float(settings.shutter_seconds));
        object_of_geometry_.push_back(unsigned(scene.objects.size() + i));
    }
    for (std::size_t i = 0; i < scene.implicits.size(); ++i) {
        const ImplicitObject& imp = scene.implicits[i];
        if (!imp.field || imp.field->bricks().empty()) continue;
        bricks_.push_back(std::make_unique<ImplicitBricks>(*imp.field));
        bvh_.add_user(*bricks_.back());
        object_of_geometry_.push_back(unsigned(scene.objects.size() + scene.spheres.size() + i));
    }
    bvh_.commit();
    build_seconds_ = timer.seconds();
    struct Source {
        const Material* material;
        const TriangleMesh* mesh;
        float slack;
        const std::vector<Vec3f>* velocities;
    };
    std::vector<Source> all;
    for (const auto& o : scene.objects) all.push_back({&o.material, o.mesh, 0, nullptr});
    for (const auto& set : scene.spheres)
        all.push_back({&set.material, nullptr, 0, &set.velocities});
    // An implicit hit is only known to the bisection tolerance: paths leave it by twice that.
    for (const auto& imp : scene.implicits)
        all.push_back(
            {&imp.material, nullptr, imp.field ? float(2 * imp.field->tolerance()) : 0, nullptr});
    for (const auto& [material, mesh, slack, velocities] : all) {
        Vec3f sigma = Vec3f::Zero();
        const Material& m = *material;
        if (m.type == MaterialType::dielectric)
            for (int c = 0; c < 3; ++c)
                sigma[c] = float(-std::log(std::max(m.absorption_color[c], Real(1e-4))) /
                                 m.absorption_depth);
        objects_.push_back({m, mesh, sigma, slack, velocities});
    }
    const Camera& cam = scene.camera;
    eye_ = to_f(cam.eye);
    forward_ = to_f(cam.look_at - cam.eye).normalized();
    right_ = forward_.cross(to_f(cam.up)).normalized();
    up_ = right_.cross(forward_);
    tan_half_fov_ = float(std::tan(cam.fov_deg * M_PI / 360));
    const float look = float((cam.look_at - cam.eye).norm());
    focus_distance_ = cam.focus_distance > 0 ? float(cam.focus_distance) : look;
    aperture_ = float(cam.aperture);
    checker_cell_ = nice_floor(look / 20);
    sky_rotation_ = float(scene.environment_rotation_deg * M_PI / 180);
}

Ray PathTracer::camera_ray(float x, float y, float lens_u, float lens_v, float time) const {
    const float aspect = float(settings_.width) / float(settings_.height);
    const float sx = (2 * x / float(settings_.width) - 1) * tan_half_fov_ * aspect;
    const float sy = (1 - 2 * y / float(settings_.height)) * tan_half_fov_;
    Vec3f dir = (forward_ + right_ * sx + up_ * sy).normalized();
    Ray ray{eye_, dir, 0, kFar, time};
    if (aperture_ > 0) {
        const Vec3f focus = eye_ + dir * (focus_distance_ / dir.dot(forward_));
        const float r = aperture_ * std::sqrt(lens_u), phi = 2 * kPi * lens_v;
        ray.origin = eye_ + right_ * (r * std::cos(phi)) + up_ * (r * std::sin(phi));
        ray.direction = (focus - ray.origin).normalized();
    }
    return ray;
}

Vec2f PathTracer::project(const Vec3f& point) const {
    const float aspect = float(settings_.width) / float(settings_.height);
    const Vec3f d = point - eye_;
    const float z = d.dot(forward_);
    const float sx = d.dot(right_) / (z * tan_half_fov_ * aspect),
                sy = d.dot(up_) / (z * tan_half_fov_);
    return {(sx + 1) / 2 * float(settings_.width), (1 - sy) / 2 * float(settings_.height)};
}

PathTracer::Intersection PathTracer::mesh_hit(const Ray& ray, const Hit& h) const {
    Intersection x;
    if (!h.hit()) return x;
    x.kind = Intersection::Kind::mesh;
    x.t = h.t;
    x.index = int(object_of_geometry_[h.geometry]);
    // Embree's normal and distance: the triangle's vertices stay out of the cache.
    x.ng = h.normal.normalized();
    x.p = ray.origin + ray.direction * h.t;
    x.ns = x.ng;
    x.slack = objects_[std::size_t(x.index)].slack;
    const TriangleMesh* mesh = objects_[std::size_t(x.index)].mesh;  // null: spheres
    if (mesh && !mesh->normals.empty()) {
        const Tri& tri = mesh->triangles[h.primitive];
        const Vec3f n = mesh->normals[std::size_t(tri[0])] * (1 - h.u - h.v) +
                        mesh->normals[std::size_t(tri[1])] * h.u +
                        mesh->normals[std::size_t(tri[2])] * h.v;
        const float len = n.norm();
        if (len > 1e-12f) x.ns = n / len;
        if (x.ns.dot(x.ng) < 0) x.ns = x.ng;  // a flipped normal: trust the geometry
    }
    const std::vector<Vec3f>* points = objects_[std::size_t(x.index)].point_velocities;
    if (points && !points->empty()) x.velocity = (*points)[h.primitive];
    if (mesh && !mesh->velocities.empty()) {
        const Tri& tri = mesh->triangles[h.primitive];
        x.velocity = mesh->velocities[std::size_t(tri[0])] * (1 - h.u - h.v) +
                     mesh->velocities[std::size_t(tri[1])] * h.u +
                     mesh->velocities[std::size_t(tri[2])] * h.v;
    }
    return x;
}

PathTracer::Intersection PathTracer::intersect(const Ray& ray, TraceStats& stats) const {
    ++stats.rays;
    const Hit h = bvh_.intersect(ray);
    Intersection x = mesh_hit(ray, h);
    float best = h.hit() ? h.t : ray.t_far;
    if (scene_.ground && ray.direction.y() < 0) {
        const float h0 = float(scene_.ground_height);
        const float t = (h0 - ray.origin.y()) / ray.direction.y();
        if (ray.origin.y() > h0 && t > ray.t_near && t < best) {
            best = t;
            x.kind = Intersection::Kind::ground;
            x.t = t;
            x.p = ray.origin + ray.direction * t;
            x.p.y() = h0;
            x.ng = x.ns = Vec3f(0, 1, 0);
            x.index = -1;
        }
    }
    for (std::size_t k = 0; k < scene_.lights.size(); ++k) {
        const Light& l = scene_.lights[k];
        if (l.type != LightType::area) continue;
        const Vec3f n = to_f(l.direction);
        const float denom = ray.direction.dot(n);
        if (denom >= 0) continue;  // only the emitting face is seen
        const float t = (to_f(l.position) - ray.origin).dot(n) / denom;
        if (t <= ray.t_near || t >= best) continue;
        Vec3f u, v;
        basis(n, u, v);
        const Vec3f q = ray.origin + ray.direction * t - to_f(l.position);
        if (std::abs(q.dot(u)) > 0.5f * float(l.width) ||
            std::abs(q.dot(v)) > 0.5f * float(l.height))
            continue;
        best = t;
        x.kind = Intersection::Kind::light;
        x.t = t;
        x.index = int(k);
    }
    return x;
}

Vec3f PathTracer::sky(const Vec3f& d) const {
    const float k = float(scene_.environment_intensity);
    const LinearImage* env = scene_.environment;
    if (!env) return to_f(scene_.background) * k;
    // Equirectangular: longitude 0 (the image centre) looks towards -z, +y is the top row.
    float u = (std::atan2(d.x(), -d.z()) + sky_rotation_) / (2 * kPi) + 0.5f;
    u -= std::floor(u);
    const float v = std::acos(std::clamp(d.y(), -1.0f, 1.0f)) / kPi;
    const float fx = u * float(env->width) - 0.5f,
                fy = std::clamp(v * float(env->height) - 0.5f, 0.0f, float(env->height - 1));
    const int x0 = int(std::floor(fx)), y0 = int(fy);
    const float ax = fx - float(x0), ay = fy - float(y0);
    auto texel = [&](int x, int y) {
        x = (x % env->width + env->width) % env->width;  // wraps around in longitude
        y = std::min(y, env->height - 1);
        const float* p = &env->rgb[(std::size_t(y) * std::size_t(env->width) + std::size_t(x)) * 3];
        return Vec3f(p[0], p[1], p[2]);
    };
    const Vec3f top = texel(x0, y0) * (1 - ax) + texel(x0 + 1, y0) * ax;
    const Vec3f bottom = texel(x0, y0 + 1) * (1 - ax) + texel(x0 + 1, y0 + 1) * ax;
    return (top * (1 - ay) + bottom * ay) * k;
}

Vec3f PathTracer::ground_albedo(const Vec3f& p) const {
    const long cx = long(std::floor(p.x() / checker_cell_));
    const long cz = long(std::floor(p.z() / checker_cell_));
    const float checker = float((cx + cz) & 1);
    return to_f(scene_.ground_color) * (1 - 0.12f * checker);
}

int PathTracer::top_medium(const MediumStack& media) const {
    int top = -1;
    for (int i = 0; i < media.size; ++i) {
        const int o = media.object[std::size_t(i)];
        if (top < 0 || objects_[std::size_t(o)].material.priority >=
                           objects_[std::size_t(top)].material.priority)
            top = o;
    }
    return top;
}

float PathTracer::medium_ior(const MediumStack& media) const {
    const int top = top_medium(media);
    return top < 0 ? 1.0f : float(objects_[std::size_t(top)].material.ior);
}

float PathTracer::CoatLobe::value(const Vec3f& w) const {
    if (weight <= 0 || w.dot(geometric_normal) <= 0) return 0;  // (below: absorbed)
    const float c = std::max(0.0f, w.dot(mirror));
    return weight * (exponent + 1) / (2 * kPi) * std::pow(c, exponent);
}

/// Light from every source reaching p, times the cosine at p (the diffuse BRDF is the
/// caller's); the coat's share in `glossy`.
Vec3f PathTracer::direct_light(const Vec3f& p, const Vec3f& n, const CoatLobe& coat, float time,
                               const MediumStack& media, Rng& rng, TraceStats& stats,
                               Vec3f& glossy) const {
    Vec3f sum = Vec3f::Zero();
    glossy = Vec3f::Zero();
    for (const Light& l : scene_.lights) {
        const Vec3f color = to_f(l.color) * float(l.intensity);
        const float u = rng.uniform(), v = rng.uniform();
        if (l.type == LightType::directional) {
            const float half = float(l.angle_deg * M_PI / 360);
            const Vec3f wi = half > 0 ? cone_sample(-to_f(l.direction), std::cos(half), u, v)
                                      : Vec3f(-to_f(l.direction));
            const float cos = n.dot(wi);
            if (cos <= 0) continue;
            const Vec3f light =
                color.cwiseProduct(transmittance(p, p + wi, time, true, media, stats));
            sum += light * cos;
            // (a path never meets the sun: its highlight in the coat is this sample's alone)
            glossy += light * coat.value(wi);
            continue;
        }
        Vec3f q = to_f(l.position);
        float geometry = 1;  // point: 1/d^2 below; area: cos_l * A / (pi A) / d^2
        if (l.type == LightType::area) {
            Vec3f a, b;
            const Vec3f ln = to_f(l.direction);
            basis(ln, a, b);
            q += a * ((u - 0.5f) * float(l.width)) + b * ((v - 0.5f) * float(l.height));
            const Vec3f d = (q - p).normalized();
            const float cos_l = -d.dot(ln);
            if (cos_l <= 0) continue;
            geometry = cos_l / kPi;  // radiance P / (pi A) times the area A of the sample
        }
        const Vec3f wi = q - p;
        const float d2 = wi.squaredNorm();
        const float cos = n.dot(wi) / std::sqrt(d2);
        if (cos <= 0) continue;
        const Vec3f light =
            color.cwiseProduct(transmittance(p, q, time, false, media, stats)) * (geometry / d2);
        sum += light * cos;
        if (coat.weight <= 0) continue;
        const Vec3f w = wi / std::sqrt(d2);
        const float f = coat.value(w);
        if (l.type != LightType::area) {  // a point: the coat's sampling never finds it
            glossy += light * f;
            continue;
        }
        // An area light is also found by the coat's own sampling: the power heuristic
        // (Veach & Guibas 1995) between the light's density d^2 / (A cos_l) and the coat's.
        const float pdf_light = d2 / (float(l.width * l.height) * (-w.dot(to_f(l.direction))));
        glossy += light * (f * power_heuristic(pdf_light, f));
    }
    return sum;
}

/// The fraction of light that travels the straight segment origin -> target: zero behind an
/// opaque surface, Fresnel transmission and Beer-Lambert absorption through dielectrics.
Vec3f PathTracer::transmittance(Vec3f origin, const Vec3f& target, float time, bool to_infinity,
                                MediumStack media, TraceStats& stats) const {
    Vec3f dir = target - origin;
    float remaining = to_infinity ? std::numeric_limits<float>::infinity() : dir.norm();
    dir.normalize();
    Vec3f T = Vec3f::Ones();
    for (int surfaces = 0; surfaces < 16; ++surfaces) {
        Ray r{origin, dir, 0, remaining * (1 - 1e-4f), time};
        const Intersection x = intersect(r, stats);
        const int top = top_medium(media);
        if (x.kind == Intersection::Kind::none || x.kind == Intersection::Kind::light) {
            if (top >= 0 && !to_infinity)
                T = T.cwiseProduct(exp_neg(objects_[std::size_t(top)].sigma_a, remaining));
            return T;
        }
        if (x.kind == Intersection::Kind::ground) return Vec3f::Zero();
        const Object& obj = objects_[std::size_t(x.index)];
        if (obj.material.type != MaterialType::dielectric) return Vec3f::Zero();
        if (top >= 0) T = T.cwiseProduct(exp_neg(objects_[std::size_t(top)].sigma_a, x.t));
        const bool entering = dir.dot(x.ng) < 0;
        const Crossing c = crossing(x.index, entering, media);
        if (c.real) {
            float cos_t;
            T *= 1 - fresnel(std::abs(dir.dot(x.ns)), c.n1, c.n2, cos_t);
        }
        if (max_component(T) < 1e-4f) return Vec3f::Zero();
        media = c.after;
        origin = leave(x, entering ? Vec3f(-x.ng) : x.ng);
        remaining -= x.t;
        if (remaining <= 0) return T;
    }
    return T;
}

/// Nested dielectrics (Schmidt & Budge 2002): a surface met inside a medium of higher
/// priority is not there (a false hit: only the stack changes). A real one separates the
/// current medium from the one beyond.
PathTracer::Crossing PathTracer::crossing(int object, bool entering,
                                          const MediumStack& media) const {
    Crossing c;
    c.after = media;
    const int top = top_medium(media);
    const Material& m = objects_[std::size_t(object)].material;
    if (entering) {
        push(c.after, object);
        c.real = top < 0 || m.priority >= objects_[std::size_t(top)].material.priority;
        c.n1 = medium_ior(media);
        c.n2 = float(m.ior);
    } else {
        remove(c.after, object);
        // Leaving what we were not known to be in (an open mesh, a camera inside): real.
        c.real = object == top || !contains(media, object);
        c.n1 = float(m.ior);
        c.n2 = medium_ior(c.after);
    }
    return c;
}

Vec3f PathTracer::radiance(const Ray& primary, Rng& rng, TraceStats& stats,
                           PathFeatures* features) const {
    Vec3f L = Vec3f::Zero();
    // A path and the branches split off it at its first glass and water surfaces.
    struct Branch {
        Ray ray;
        Vec3f beta = Vec3f::Ones();
        MediumStack media;           // the camera is in air
        bool count_emission = true;  // false after a vertex whose lights were sampled directly
        /// After a coat's sampled reflection: its density there (for the power heuristic
        /// against the light's own sampling when the path meets an area light); 0 otherwise
        float coat_pdf = 0;
        int specular_events = 0, diffuse_events = 0, passes = 0;
    };
    std::array<Branch, 4> pending;
    int pending_count = 0;
    Branch branch;
    branch.ray = primary;
    const int max_passes = settings_.max_specular_bounces + settings_.max_diffuse_bounces + 16;
    const int split_events = settings_.fresnel_splits;
    // The feature vertex: the first that is not glass or water (features->albedo, normal).
    bool featured = features == nullptr;
    auto feature = [&](const Vec3f& albedo, const Vec3f& normal) {
        if (featured) return;
        features->albedo = albedo.cwiseMax(0.0f).cwiseMin(1.0f), features->normal = normal;
        featured = true;
    };
    for (bool first = true;; first = false) {
        if (!first) {
            if (pending_count == 0) break;
            branch = pending[std::size_t(--pending_count)];
        }
        Ray& ray = branch.ray;
        Vec3f& beta = branch.beta;
        MediumStack& media = branch.media;
        bool& count_emission = branch.count_emission;
        float& coat_pdf = branch.coat_pdf;
        int& specular_events = branch.specular_events;
        int& diffuse_events = branch.diffuse_events;
        int& passes = branch.passes;
        while (passes < max_passes) {
            ++passes;
            const Intersection x = intersect(ray, stats);
            if (features && first && passes == 1) {
                using K = Intersection::Kind;
                features->object = x.kind == K::mesh     ? x.index + 1
                                   : x.kind == K::ground ? -1
                                   : x.kind == K::light  ? -2
                                                         : 0;
                if (x.kind != K::none) features->depth = x.t * ray.direction.dot(forward_);
                if (x.kind == K::mesh && x.velocity != Vec3f::Zero()) {
                    const Vec2f from = project(x.p),
                                to = project(x.p + x.velocity * float(settings_.frame_seconds));
                    features->motion = Vec2f(to.x() - from.x(), from.y() - to.y());
                }
            }
            const int top = top_medium(media);
            if (top >= 0 && x.kind != Intersection::Kind::none)
                beta = beta.cwiseProduct(exp_neg(objects_[std::size_t(top)].sigma_a, x.t));
            if (x.kind == Intersection::Kind::none) {
                L += beta.cwiseProduct(sky(ray.direction));
                feature(sky(ray.direction), Vec3f::Zero());
                break;
            }
            if (x.kind == Intersection::Kind::light) {
                feature(Vec3f::Ones(), -ray.direction);
                if (count_emission) {
                    const Light& l = scene_.lights[std::size_t(x.index)];
                    const float area = float(l.width * l.height);
                    float weight = 1;
                    if (coat_pdf > 0)
                        weight = power_heuristic(
                            coat_pdf,
                            x.t * x.t / (area * std::abs(ray.direction.dot(to_f(l.direction)))));
                    L += beta.cwiseProduct(to_f(l.color) * float(l.intensity / (M_PI * area))) *
                         weight;
                }
                break;
            }
            const Vec3f d = ray.direction;
            const bool front = d.dot(x.ng) < 0;
            const Vec3f ng = front ? x.ng : Vec3f(-x.ng);  // both facing the incoming ray
            const Vec3f ns = front ? x.ns : Vec3f(-x.ns);
            const Material* mat = x.index >= 0 ? &objects_[std::size_t(x.index)].material : nullptr;

            if (mat && mat->type == MaterialType::dielectric) {
                const Crossing c = crossing(x.index, front, media);
                if (!c.real) {  // a surface inside a higher-priority medium is not there
                    media = c.after;
                    ray = Ray{leave(x, -ng), d, 0, kFar, primary.time};
                    continue;
                }
                if (++specular_events > settings_.max_specular_bounces) break;
                const float n1 = c.n1, n2 = c.n2;
                Vec3f n = ns;
                float cos_i = -d.dot(n);
                if (cos_i <= 0) {  // the shading normal faces away: use the true surface
                    n = ng;
                    cos_i = -d.dot(n);
                }
                float cos_t;
                const float F = fresnel(cos_i, n1, n2, cos_t);
                const float eta = n1 / n2;
                const Vec3f refracted = (d * eta + n * (eta * cos_i - cos_t)).normalized();
                // (no refraction under total internal reflection, nor where the shading
                // normal bends it back out)
                const bool refracts = F < 1 && refracted.dot(ng) < 0;
                Vec3f mirror = (d + n * (2 * cos_i)).normalized();
                if (mirror.dot(ng) <= 0) mirror = (d + ng * (-2 * d.dot(ng))).normalized();
                const Ray reflection{leave(x, ng), mirror, 0, kFar, primary.time};
                // The first few glass and water surfaces of a camera path are split: the
                // reflection goes on as a branch of weight F and the refraction with 1 - F, in
                // place of choosing one with those odds (the noise of that choice, a bright sky
                // against the tank's inside, is most of a glass frame's).
                const bool split = refracts && F > 0 && diffuse_events == 0 &&
                                   specular_events <= split_events &&
                                   pending_count < int(pending.size());
                if (split) {
                    Branch reflected = branch;
                    reflected.beta = beta * F;
                    reflected.ray = reflection;
                    pending[std::size_t(pending_count++)] = reflected;
                    beta *= 1 - F;
                }
                if (split || (rng.uniform() >= F && refracts)) {
                    media = c.after;
                    ray = Ray{leave(x, -ng), refracted, 0, kFar, primary.time};
                } else {
                    ray = reflection;
                }
                continue;
            }

            // Diffuse or coated surface (the ground is diffuse).
            const Vec3f albedo = mat ? to_f(mat->color) : ground_albedo(x.p);
            feature(albedo, ns);
            if (diffuse_events >= settings_.max_diffuse_bounces) break;
            ++diffuse_events;
            const bool coated = mat && mat->type == MaterialType::glossy;
            const float cos_o = std::max(0.0f, -d.dot(ns));
            const float coat = coated ? schlick(float(mat->specular) / 10, cos_o) : 0.0f;
            const Vec3f origin = leave(x, ng);
            // The coat: a Phong lobe about the mirror direction, chosen with probability `coat`.
            CoatLobe lobe;
            if (coated) {
                const float r = std::max(float(mat->roughness), 0.01f);
                lobe = CoatLobe{coat, 2 / (r * r) - 2, (d + ns * (2 * cos_o)).normalized(), ng};
            }
            // Both lobes take their light by sampling the lights (next-event estimation); the
            // coat's is weighted against its own sampling below.
            Vec3f glossy;
            const Vec3f diffuse =
                direct_light(origin, ns, lobe, primary.time, media, rng, stats, glossy);
            L += beta.cwiseProduct(albedo.cwiseProduct(diffuse) * ((1 - coat) / kPi) + glossy);
            Vec3f next;
            coat_pdf = 0;
            if (coated && rng.uniform() < coat) {
                const float c = std::pow(rng.uniform(), 1 / (lobe.exponent + 1));
                Vec3f t, b;
                basis(lobe.mirror, t, b);
                const float s = std::sqrt(std::max(0.0f, 1 - c * c)), phi = 2 * kPi * rng.uniform();
                next = (t * (s * std::cos(phi)) + b * (s * std::sin(phi)) + lobe.mirror * c)
                           .normalized();
                if (next.dot(ng) <= 0) break;  // scattered into the surface: absorbed
                count_emission = true;
                coat_pdf = lobe.value(next);
            } else {
                next = cosine_sample(ns, rng.uniform(), rng.uniform());
                if (next.dot(ng) <= 0) next = cosine_sample(ng, rng.uniform(), rng.uniform());
                beta = beta.cwiseProduct(albedo);
                count_emission = false;
            }
            ray = Ray{origin, next, 0, kFar, primary.time};
            if (diffuse_events >= 3) {  // Russian roulette keeps long paths unbiased and cheap
                const float q = std::min(0.95f, max_component(beta));
                if (rng.uniform() >= q) break;
                beta /= q;
            }
        }
    }
    return L;
}

void PathTracer::preview16(const Ray* rays, const bool* active, Vec3f* out,
                           TraceStats& stats) const {
    Hit hits[16];
    bvh_.intersect16(rays, active, hits);
    for (int i = 0; i < 16; ++i) {
        if (!active[i]) continue;
        ++stats.rays;
        const Ray& r = rays[i];
        const Intersection x = mesh_hit(r, hits[i]);
        float t_ground = std::numeric_limits<float>::infinity();
        if (scene_.ground && r.direction.y() < 0 && r.origin.y() > float(scene_.ground_height))
            t_ground = (float(scene_.ground_height) - r.origin.y()) / r.direction.y();
        if (x.kind == Intersection::Kind::mesh && x.t < t_ground) {
            // Clay shading: albedo lit from the eye, so shape reads without any light rays.
            const float facing = std::abs(x.ns.dot(r.direction));
            out[i] = to_f(objects_[std::size_t(x.index)].material.color) * (0.15f + 0.85f * facing);
        } else if (t_ground < std::numeric_limits<float>::infinity()) {
            out[i] = ground_albedo(r.origin + r.direction * t_ground) * 0.8f;
        } else {
            out[i] = sky(r.direction);
        }
    }
}

PathTracer::SurfacePoint PathTracer::first_hit(const Ray& ray) const {
    TraceStats stats;
    const Intersection x = intersect(ray, stats);
    SurfacePoint s;
    s.hit = x.kind != Intersection::Kind::none;
    s.t = x.t;
    s.position = x.p;
    s.object = x.kind == Intersection::Kind::mesh     ? x.index
               : x.kind == Intersection::Kind::ground ? -1
                                                      : -2;
    return s;
}

std::vector<Vec3f> PathTracer::refraction_chain(Ray ray, int events) const {
    std::vector<Vec3f> points;
    MediumStack media;
    TraceStats stats;
    for (int pass = 0; pass < events + 16 && int(points.size()) < events; ++pass) {
        const Intersection x = intersect(ray, stats);
        if (x.kind != Intersection::Kind::mesh) break;
        const Object& obj = objects_[std::size_t(x.index)];
        if (obj.material.type != MaterialType::dielectric) break;
        const Vec3f d = ray.direction;
        const bool entering = d.dot(x.ng) < 0;
        const Vec3f n = entering ? x.ng : Vec3f(-x.ng);
        const Crossing c = crossing(x.index, entering, media);
        media = c.after;
        if (!c.real) {
            ray = Ray{leave(x, -n), d};
            continue;
        }
        points.push_back(x.p);
        const float cos_i = -d.dot(n);
        float cos_t;
        if (fresnel(cos_i, c.n1, c.n2, cos_t) >= 1) break;  // total internal reflection
        const float eta = c.n1 / c.n2;
        ray = Ray{leave(x, -n), (d * eta + n * (eta * cos_i - cos_t)).normalized()};
    }
    return points;
}

}  // namespace tide::render::embree
