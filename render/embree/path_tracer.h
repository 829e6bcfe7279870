#pragma once
/// A unidirectional path tracer over an Embree scene: diffuse, coated (glossy) and dielectric
/// materials with Beer-Lambert absorption and nested-dielectric priorities; point, area and
/// directional lights sampled at every diffuse vertex; a constant sky; an analytic ground.
///
/// Shadow rays pass through dielectrics, attenuated by Fresnel transmission and absorption,
/// so a floor under water is lit; the caustics those surfaces would focus are not traced (as
/// with "caustics off" in production renderers). docs/render.md has the equations.
#include <array>
#include <cstdint>
#include <limits>
#include <memory>
#include <vector>

#include "render/embree/embree_scene.h"
#include "render/render.h"

namespace tide::render::embree {

/// PCG32 (O'Neill 2014): small, fast, and seeded per pixel so frames are reproducible
/// whatever the thread schedule.
class Rng {
  public:
    Rng() : Rng(0, 0) {}
    Rng(std::uint64_t seed, std::uint64_t stream) : inc_((stream << 1u) | 1u) {
        next();
        state_ += seed;
        next();
    }
    std::uint32_t next() {
        std::uint64_t old = state_;
        state_ = old * 6364136223846793005ULL + inc_;
        auto xorshifted = std::uint32_t(((old >> 18u) ^ old) >> 27u);
        auto rot = std::uint32_t(old >> 59u);
        return (xorshifted >> rot) | (xorshifted << ((-rot) & 31));
    }
    /// Uniform in [0, 1).
    float uniform() { return float(next() >> 8) * 0x1p-24f; }

  private:
    std::uint64_t state_ = 0, inc_;
};

/// The dielectrics a path is inside, for nested dielectrics (Schmidt & Budge 2002).
struct MediumStack {
    std::array<int, 4> object{};
    int size = 0;
};

/// Counters of one render, summed over threads.
struct TraceStats {
    std::uint64_t rays = 0;         ///< every Embree query: camera, bounce and shadow rays
    std::uint64_t bad_samples = 0;  ///< non-finite radiance, dropped
};

/// What one path records for the feature layers (FeatureLayers in render.h).
struct PathFeatures {
    Vec3f albedo{0, 0, 0}, normal{0, 0, 0};  ///< at the first diffuse or glossy vertex
    float depth = std::numeric_limits<float>::infinity();  ///< first hit, along the view axis
    int object = 0;      ///< first hit: 1 + object index, 0 sky, -1 ground, -2 an area light
    Vec2f motion{0, 0};  ///< first hit: its move on the film over a frame [pixels, u right, v up]
};

class PathTracer {
  public:
    /// Builds the BVH over every object's mesh. The scene must outlive the tracer.
    PathTracer(const RenderScene& scene, const RenderSettings& settings);

    /// The radiance arriving at the camera along one primary ray (a path from the eye), and
    /// what the path meets for the feature layers if `features` is given.
    Vec3f radiance(const Ray& primary, Rng& rng, TraceStats& stats,
                   PathFeatures* features = nullptr) const;
    /// The camera ray through film position (x, y) in pixels (top-left origin), with a lens
    /// sample in [0, 1)^2 for depth of field, at `time` within the shutter ([0, 1]).
    Ray camera_ray(float x, float y, float lens_u, float lens_v, float time = 0.5f) const;
    /// Where a point projects on the film, in pixels (top-left origin), as camera_ray's
    /// pinhole sees it.
    Vec2f project(const Vec3f& point) const;

    /// The clay view: 16 coherent camera rays traced as one packet and clay-shaded (albedo
    /// by the facing ratio), no light or secondary rays. Lanes with active[i] false are left.
    void preview16(const Ray* rays, const bool* active, Vec3f* out, TraceStats& stats) const;

    /// First hit of a ray against meshes and ground, as the integrator sees it (for tests).
    struct SurfacePoint {
        bool hit = false;
        float t = 0;
        Vec3f position{0, 0, 0};
        int object = -1;  ///< index into RenderScene::objects; -1 ground, -2 an area light
    };
    SurfacePoint first_hit(const Ray& ray) const;
    /// Follows a ray through dielectrics always choosing refraction (never reflection), for
    /// up to `events` surfaces; returns each surface point it passes (for tests).
    std::vector<Vec3f> refraction_chain(Ray ray, int events) const;

    double build_seconds() const { return build_seconds_; }

  private:
    struct Object {
        Material material;
        const TriangleMesh* mesh;  ///< null for spheres and implicit surfaces
        Vec3f sigma_a;             ///< absorption coefficient [1/m] (Beer-Lambert)
        float slack;               ///< implicit surfaces: twice the bisection tolerance [m]
        const std::vector<Vec3f>* point_velocities;  ///< spheres: one per sphere, or null
    };
    struct Intersection;
    struct Crossing {
        bool real = true;
        float n1 = 1, n2 = 1;  ///< indices of refraction before and beyond the surface
        MediumStack after;     ///< the media once through
    };
    Crossing crossing(int object, bool entering, const MediumStack& media) const;

    Intersection intersect(const Ray& ray, TraceStats& stats) const;
    Intersection mesh_hit(const Ray& ray, const Hit& hit) const;
    static Vec3f leave(const Intersection& x, const Vec3f& n);
    Vec3f sky(const Vec3f& direction) const;
    Vec3f ground_albedo(const Vec3f& p) const;
    /// A coated surface's glossy lobe: chosen with probability `weight`, then a Phong lobe
    /// of `exponent` about `mirror`; a direction below the surface is absorbed.
    struct CoatLobe {
        float weight = 0, exponent = 0;
        Vec3f mirror{0, 0, 1}, geometric_normal{0, 0, 1};
        /// The lobe's density of w times `weight`: also its reflectance times cos, as the
        /// sampled lobe carries the path's weight unchanged.
        float value(const Vec3f& w) const;
    };
    /// The lights seen from p: returns sum_l E_l cos (for the diffuse lobe: times albedo / pi)
    /// and sets `glossy` to the coat's reflected radiance from them.
    Vec3f direct_light(const Vec3f& p, const Vec3f& n, const CoatLobe& coat, float time,
                       const MediumStack& media, Rng& rng, TraceStats& stats, Vec3f& glossy) const;
    Vec3f transmittance(Vec3f origin, const Vec3f& target, float time, bool to_infinity,
                        MediumStack media, TraceStats& stats) const;
    int top_medium(const MediumStack& media) const;
    float medium_ior(const MediumStack& media) const;

    const RenderScene& scene_;
    RenderSettings settings_;
    std::vector<std::unique_ptr<UserGeometry>> bricks_;  ///< before bvh_: it must outlive it
    Scene bvh_;
    std::vector<Object> objects_;
    std::vector<unsigned> object_of_geometry_;
    // Camera frame
    Vec3f eye_, forward_, right_, up_;
    float tan_half_fov_ = 0, focus_distance_ = 1, aperture_ = 0;
    float checker_cell_ = 0.1f, sky_rotation_ = 0;
    double build_seconds_ = 0;
};

}  // namespace tide::render::embree
