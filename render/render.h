#pragma once
/// The render interface every backend implements: a scene of meshes with materials, a ground
/// plane, lights and a camera in, an RGBA8 image out.
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "core/image.h"
#include "core/implicit_field.h"
#include "core/mesh.h"
#include "core/types.h"

namespace tide::render {

struct Camera {
    Vec3 eye{2.0, 1.5, 2.5};
    Vec3 look_at{0.5, 0.3, 0.5};
    Vec3 up{0, 1, 0};
    Real fov_deg = 40;        ///< vertical field of view
    Real aperture = 0;        ///< lens radius [m]; 0 is a pinhole (everything sharp)
    Real focus_distance = 0;  ///< [m]; 0 focuses on look_at
    /// A fluid or solid the camera follows: eye and look_at move with its centroid (smoothed),
    /// so the first frame shows the view as written. Empty = a fixed camera.
    std::string track;
    /// Half-width of the centred moving average of the tracked centroid [s].
    Real track_smoothing = 0.25;
};

/// Whether any of the points is inside the camera's view for an image of width / height
/// aspect (in front of the eye, within the vertical and horizontal field of view).
bool any_in_view(const Camera& camera, Real aspect, const std::vector<Vec3f>& points);

/// Point lights are what the preview draws; the path tracer also has soft lights. Every type
/// casts shadows in the path tracer; the preview shadows the first light only.
enum class LightType { point, area, directional };

struct Light {
    LightType type = LightType::point;
    Vec3 position{2, 4, 3};  ///< point: the light; area: the rectangle's centre [m]
    Vec3 color{1, 1, 1};
    /// point: radiant intensity [W/sr] per colour channel; area: emitted power [W];
    /// directional: irradiance on a surface facing the light [W/m^2].
    Real intensity = 1;
    Vec3 direction{0, -1, 0};    ///< area and directional: the way the light travels
    Real width = 1, height = 1;  ///< area: the rectangle [m]
    Real angle_deg = 0.5;        ///< directional: the sun's angular diameter (soft shadows)
};

enum class MaterialType { diffuse, glossy, dielectric };

/// One material serves both backends: the preview reads colour, specular, shininess and
/// opacity; the path tracer reads the type and its physical parameters.
struct Material {
    MaterialType type = MaterialType::glossy;
    Vec3 color{0.2, 0.45, 0.85};  ///< diffuse albedo, linear RGB in [0, 1]
    Real specular = 0.3;          ///< preview highlight; glossy: coat reflectance is specular/10
    Real shininess = 64;          ///< preview Blinn-Phong exponent
    Real opacity = 1;             ///< preview only: < 1 blends
    Real roughness = 0.15;        ///< glossy coat roughness (0 mirror, 1 matte)
    Real ior = 1.5;               ///< dielectric index of refraction (water 1.33, glass 1.5)
    /// Dielectric Beer-Lambert absorption: the colour white light takes after travelling
    /// `absorption_depth` metres inside (1, 1, 1 is clear).
    Vec3 absorption_color{1, 1, 1};
    Real absorption_depth = 1;
    /// Where dielectrics overlap (water pressed into a glass wall), the higher priority owns
    /// the overlap (Schmidt & Budge 2002 nested dielectrics).
    int priority = 0;
    bool visible = true;  ///< false leaves the object out of the image (a solids-only view)
};

/// Named materials an artist can use instead of a block ("liquid": "water").
/// Throws ConfigError listing the names for an unknown one.
Material named_material(const std::string& name);
std::vector<std::string> material_names();

struct Object {
    std::string name;
    const TriangleMesh* mesh = nullptr;  ///< not owned
    Material material;
    /// The mesh is closed and outward-oriented, so its back faces are never seen: backends
    /// may cull them (about half the raster work). false draws both sides (open surfaces).
    bool closed = false;
};

/// Linear RGB radiance, rows top to bottom (the path tracer's film before tone mapping).
struct LinearImage {
    int width = 0, height = 0;
    std::vector<float> rgb;  ///< width * height * 3
};

/// The path tracer's feature layers (RenderSettings::features), per pixel, rows top to
/// bottom, averaged over the pixel's samples. Albedo and normal are those of the first
/// diffuse or glossy surface each path reaches, through any glass and water in front of it
/// (the denoiser's guides, as OIDN and Cycles define them: what a ball behind a tank's wall
/// is, not the wall); depth and object are those of the first surface a camera ray meets.
struct FeatureLayers {
    std::vector<float> albedo;  ///< 3 a pixel, in [0, 1]; a path leaving to the sky: its colour
    std::vector<float> normal;  ///< 3 a pixel, world space, unit or 0 (the sky)
    /// 1 a pixel: distance from the camera plane along the view axis [m] (OpenEXR's Z); the
    /// sky: infinity
    std::vector<float> depth;
    /// 1 a pixel: 1 + the index of the object (RenderScene::objects, then sphere sets and
    /// implicit surfaces, in order) the centre sample's camera ray meets; 0 the sky, -1 the
    /// ground, -2 an area light
    std::vector<float> object_id;
    /// 2 a pixel: where the first surface of the centre sample moves on the film over one
    /// frame interval, in pixels, u to the right and v up (Nuke's motion.u, motion.v); 0 for
    /// the sky, the ground and anything at rest
    std::vector<float> motion;
    /// 1 a pixel: variance of the pixel's mean luminance, from its samples [radiance^2]
    std::vector<float> variance;
    /// 1 a pixel each: how far the guides themselves are noise, as the variance of their
    /// pixel means, summed over the channels (a pixel whose paths split between the sky and
    /// the floor at a water surface has a noisy albedo and normal); the denoiser lets
    /// differences of that size pass
    std::vector<float> albedo_variance, normal_variance;

    bool empty() const { return albedo.empty(); }
};

/// Particles drawn as spheres (a debug view of a simulation, no surfacing).
struct SphereSet {
    std::string name;
    std::vector<Vec3f> centers;
    std::vector<float> radii;  ///< one per center
    Material material;
    /// One per center [m/s] for motion blur, or empty (at rest)
    std::vector<Vec3f> velocities;
};

/// A liquid given as an implicit field (Kim 2000's layer over its particles), ray traced by
/// the path tracer; the preview draws its particles as spheres of the layer's thickness.
struct ImplicitObject {
    std::string name;
    const ImplicitLiquid* field = nullptr;  ///< not owned
    std::vector<Vec3f> particles;           ///< for the preview
    Material material;
};

struct RenderScene {
    Camera camera;
    std::vector<Light> lights;
    std::vector<Object> objects;
    std::vector<SphereSet> spheres;
    std::vector<ImplicitObject> implicits;
    bool ground = true;
    Real ground_height = 0;
    Vec3 ground_color{0.75, 0.75, 0.72};
    Vec3 background{0.82, 0.87, 0.93};  ///< the preview's sky; the path tracer's environment
    Real environment_intensity = 1;     ///< path tracer: sky radiance = background * this
    /// Path tracer: an equirectangular sky (linear RGB, +y up, the image centre looking
    /// towards -z) in place of `background`, times environment_intensity; not owned.
    const LinearImage* environment = nullptr;
    Real environment_rotation_deg = 0;  ///< turns the sky image about +y
    Real ambient = 0.25;                ///< preview only
};

enum class ToneMap { filmic, linear };

struct RenderSettings {
    int width = 640;
    int height = 360;
    int samples = 4;  ///< samples per pixel (anti-aliasing; the path tracer's noise level)
    int threads = 0;  ///< 0: backend default
    /// Path tracer: reflections and refractions at dielectrics per path. Water in a glass tank
    /// takes 6 to cross; internal reflections take more, and a path cut short renders black.
    int max_specular_bounces = 24;
    int max_diffuse_bounces = 3;  ///< path tracer: diffuse or glossy scattering per path
    /// path tracer: a camera path's first this many glass or water surfaces trace both the
    /// reflection and the refraction (0: one of them, by the Fresnel odds)
    int fresnel_splits = 1;
    std::uint64_t seed = 1;  ///< path tracer: the same seed renders the same image
    Real exposure = 0;       ///< path tracer: stops (EV) before the tone map
    ToneMap tone_map = ToneMap::filmic;
    /// Path tracer: false renders the clay preview (camera rays only, shaded by how each
    /// surface faces the eye), for framing and layout at a fraction of the cost.
    bool path_trace = true;
    /// Path tracer: how long the shutter is open, centred on the frame's time [s]; meshes
    /// with vertex velocities move over it (motion blur). 0: frozen.
    Real shutter_seconds = 0;
    /// Path tracer: the time from one frame to the next [s], for the motion layer.
    Real frame_seconds = 1.0 / 24;
    /// Path tracer: also keep the feature layers (FeatureLayers), for AOV output.
    bool features = false;
    /// Path tracer: filter the noise out of the film, guided by the feature layers (which it
    /// implies): render/denoise.h.
    bool denoise = false;
};

/// Top-to-bottom rows of RGBA8 pixels (core/image.h, which also writes PNG).
using tide::Image;

class Backend {
  public:
    virtual ~Backend() = default;
    virtual Image render(const RenderScene& scene, const RenderSettings& settings) = 0;
    /// The last frame's linear radiance, for backends that have it (EXR output).
    virtual const LinearImage* linear() const { return nullptr; }
    /// The last frame's feature layers, for backends that keep them (settings.features).
    virtual const FeatureLayers* features() const { return nullptr; }
    /// One line about the last frame (rays per second, build time), or empty.
    virtual std::string summary() const { return {}; }
};

/// Names of the backends this build has (e.g. "osmesa").
std::vector<std::string> backend_names();
/// Creates a backend by name; an unknown name throws ConfigError listing the valid ones.
std::unique_ptr<Backend> make_backend(const std::string& name);

}  // namespace tide::render
