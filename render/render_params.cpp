#include "render/render_params.h"

#include <cmath>
#include <numbers>

namespace tide::render {
namespace {

const std::vector<std::string> kMaterialTypes = {"diffuse", "glossy", "dielectric"};
const std::vector<std::string> kLightTypes = {"point", "area", "directional"};

/// A material block: optionally `base` (a named material) and then any key overriding it.
Material read_material(JsonReader& m) {
    std::string base;
    m.read_choice("base", base, material_names(), "start from a named material");
    Material mat = base.empty() ? Material{} : named_material(base);
    std::string type = kMaterialTypes[std::size_t(mat.type)];
    m.read_choice("type", type, kMaterialTypes,
                  "path tracer: diffuse, glossy (coated) or dielectric");
    mat.type = MaterialType(std::find(kMaterialTypes.begin(), kMaterialTypes.end(), type) -
                            kMaterialTypes.begin());
    m.read("color", mat.color, Range::closed(0, 1), "diffuse albedo, linear RGB [0-1]");
    m.read("specular", mat.specular, Range::closed(0, 1),
           "highlight strength [0-1]; glossy coat reflectance is specular/10");
    m.read("shininess", mat.shininess, Range::closed(1, 4096), "preview Blinn-Phong exponent [-]");
    m.read("opacity", mat.opacity, Range::closed(0, 1), "preview: 1 opaque, < 1 blended [0-1]");
    m.read("roughness", mat.roughness, Range::closed(0, 1), "glossy coat roughness [0-1]");
    m.read("ior", mat.ior, Range::closed(1, 4), "dielectric index of refraction [-]");
    m.read("absorption_color", mat.absorption_color, Range::closed(1e-4, 1),
           "dielectric: colour of white light after absorption_depth inside, linear RGB");
    m.read("absorption_depth", mat.absorption_depth, Range::positive(),
           "dielectric: depth at which absorption_color is reached [m]");
    m.read("priority", mat.priority, Range::closed(-100, 100),
           "dielectric overlaps: the higher priority owns the overlap");
    m.read("visible", mat.visible, "false leaves the object out of the image");
    m.finish();
    return mat;
}

Light read_light(JsonReader& l) {
    Light light;
    std::string type = "point";
    l.read_choice("type", type, kLightTypes, "point, area (a rectangle) or directional (the sun)");
    light.type =
        LightType(std::find(kLightTypes.begin(), kLightTypes.end(), type) - kLightTypes.begin());
    l.read("position", light.position, Range{}, "point: position; area: centre [m]");
    l.read("color", light.color, Range::closed(0, 1), "light colour, linear RGB [0-1]");
    l.read("intensity", light.intensity, Range::non_negative(),
           "point: radiant intensity [W/sr]; area: power [W]; directional: irradiance [W/m^2]");
    l.read("direction", light.direction, Range{}, "area, directional: the way light travels");
    l.read("width", light.width, Range::positive(), "area: rectangle width [m]");
    l.read("height", light.height, Range::positive(), "area: rectangle height [m]");
    l.read("angle_deg", light.angle_deg, Range::closed(0, 20),
           "directional: angular diameter of the source [deg] (0.53 for the sun)");
    l.finish();
    if (light.direction.norm() < 1e-9) l.fail("direction", "must not be zero");
    light.direction.normalize();
    return light;
}

}  // namespace

bool any_in_view(const Camera& camera, Real aspect, const std::vector<Vec3f>& points) {
    const Vec3 forward = (camera.look_at - camera.eye).normalized();
    const Vec3 right = forward.cross(camera.up).normalized();
    const Vec3 up = right.cross(forward);
    const Real half_height = std::tan(camera.fov_deg * std::numbers::pi_v<Real> / 360);
    const Real half_width = half_height * aspect;
    for (const Vec3f& q : points) {
        const Vec3 d = q.cast<Real>() - camera.eye;
        const Real depth = d.dot(forward);
        if (!(depth > 0)) continue;
        if (std::abs(d.dot(right)) <= half_width * depth &&
            std::abs(d.dot(up)) <= half_height * depth)
            return true;
    }
    return false;
}

RenderScene RenderParams::scene() const {
    RenderScene s;
    s.camera = camera;
    s.lights = lights;
    s.ground = ground;
    s.ground_height = ground_height;
    s.ground_color = ground_color;
    s.background = background;
    s.environment_intensity = environment_intensity;
    s.environment_rotation_deg = environment_rotation_deg;
    s.ambient = ambient;
    return s;
}

Material RenderParams::material_for(const std::string& name, bool obstacle) const {
    if (auto it = materials.find(name); it != materials.end()) return it->second;
    return obstacle ? named_material("glass") : Material{};
}

const std::vector<std::string>& aov_names() {
    static const std::vector<std::string> names{"albedo", "normal", "depth", "object_id", "motion"};
    return names;
}

RenderParams read_render_params(JsonReader& b) {
    RenderParams p;
    b.read_choice("backend", p.backend, backend_names(), "render backend");
    std::array<int, 2> resolution{p.settings.width, p.settings.height};
    b.read("resolution", resolution, Range::closed(16, 16384), "image width and height [pixels]");
    p.settings.width = resolution[0];
    p.settings.height = resolution[1];
    b.read("samples", p.settings.samples, Range::closed(1, 4096),
           "samples per pixel (the preview caps them at 64)");
    b.read("max_specular_bounces", p.settings.max_specular_bounces, Range::closed(0, 256),
           "path tracer: reflections and refractions at dielectrics per path");
    b.read("max_diffuse_bounces", p.settings.max_diffuse_bounces, Range::closed(0, 64),
           "path tracer: diffuse or glossy scattering events per path");
    b.read("fresnel_splits", p.settings.fresnel_splits, Range::closed(0, 4),
           "path tracer: a camera path's first glass or water surfaces that trace both the "
           "reflection and the refraction (each doubles those paths; 0 picks one by Fresnel)");
    int seed = int(p.settings.seed);
    b.read("seed", seed, Range::closed(0, 2147483647), "path tracer: random seed");
    p.settings.seed = std::uint64_t(seed);
    b.read("exposure", p.settings.exposure, Range::closed(-20, 20),
           "path tracer: exposure before the tone map [EV]");
    std::string tone = p.settings.tone_map == ToneMap::filmic ? "filmic" : "linear";
    b.read_choice("tone_map", tone, {"filmic", "linear"},
                  "path tracer: filmic (ACES fit) or linear (clipped)");
    p.settings.tone_map = tone == "filmic" ? ToneMap::filmic : ToneMap::linear;
    std::string view = p.settings.path_trace ? "path" : "clay";
    b.read_choice("view", view, {"path", "clay"},
                  "path tracer: path (the final image) or clay (camera rays only, for layout)");
    p.settings.path_trace = view == "path";
    b.read("exr", p.exr, "path tracer: also write linear render/frame_NNNN.exr");
    b.read_choices("aovs", p.aovs, aov_names(),
                   "path tracer: layers written with the beauty into render/frame_NNNN.exr "
                   "(albedo.RGB, N.XYZ, Z, id, motion.uv; docs/render.md)");
    b.read("shutter", p.shutter, Range::closed(0, 1),
           "path tracer: how long the shutter is open, centred on each frame's time, as a "
           "fraction of the frame interval (motion blur of liquids and moving obstacles; 0 = "
           "frozen; the preview ignores it) [-]");
    b.read("denoise", p.settings.denoise,
           "path tracer: filter the film's noise, guided by albedo and normal (an "
           "edge-avoiding a-trous wavelet filter, docs/render.md)");
    p.settings.features = !p.aovs.empty() || p.settings.denoise;
    JsonReader cam = b.object("camera", "pinhole camera");
    cam.read("eye", p.camera.eye, Range{}, "camera position [m]");
    cam.read("look_at", p.camera.look_at, Range{}, "point the camera looks at [m]");
    cam.read("up", p.camera.up, Range{}, "up direction");
    cam.read("fov_deg", p.camera.fov_deg, Range::closed(1, 170), "vertical field of view [deg]");
    cam.read("aperture", p.camera.aperture, Range::non_negative(),
             "path tracer: lens radius [m]; 0 is a pinhole");
    cam.read("focus_distance", p.camera.focus_distance, Range::non_negative(),
             "path tracer: distance in focus [m]; 0 focuses on look_at");
    cam.read("track", p.camera.track,
             "a fluid or solid the camera follows (eye and look_at move with its smoothed "
             "centroid; frame 1 shows the view as written); empty = fixed");
    cam.read("track_smoothing", p.camera.track_smoothing, Range::non_negative(),
             "half-width of the moving average of the tracked centroid [s]");
    cam.finish();
    if ((p.camera.eye - p.camera.look_at).norm() < 1e-9) cam.fail("look_at", "equals eye");
    if (b.has("lights")) p.lights.clear();
    for (auto& l : b.objects("lights", "lights; the preview shadows the first one"))
        p.lights.push_back(read_light(l));
    JsonReader g = b.object("ground", "ground plane");
    g.read("enabled", p.ground, "draw the ground plane");
    g.read("height", p.ground_height, Range{}, "height of the ground plane [m]");
    g.read("color", p.ground_color, Range::closed(0, 1), "ground albedo, linear RGB [0-1]");
    g.finish();
    b.read("background", p.background, Range::closed(0, 1), "sky colour, linear RGB");
    b.read("environment_intensity", p.environment_intensity, Range::non_negative(),
           "path tracer: sky radiance is background times this [W/(m^2 sr)]");
    b.read("environment_image", p.environment_image,
           "path tracer: equirectangular sky image (PNG, sRGB), relative to the scene file");
    b.read("environment_rotation_deg", p.environment_rotation_deg, Range::closed(-360, 360),
           "path tracer: turns the sky image about +y [deg]");
    b.read("particles", p.particles,
           "draw the simulation's particles as spheres instead of the surfaces (a debug view)");
    b.read("ambient", p.ambient, Range::closed(0, 1), "preview: ambient light level [0-1]");
    b.read("draw_obstacles", p.draw_obstacles, "draw the scene's obstacles");
    JsonReader mats =
        b.object("materials", "material per object name: a named material or a block");
    for (const auto& [name, value] : mats.node().items()) {
        if (value.is_string()) {
            std::string named;
            mats.read_choice(name, named, material_names(), "named material");
            p.materials[name] = named_material(named);
            continue;
        }
        JsonReader m = mats.object(name);
        p.materials[name] = read_material(m);
    }
    b.finish();
    return p;
}

}  // namespace tide::render
