#include "render/render_params.h"

namespace tide::render {
namespace {

Material read_material(JsonReader& m) {
    Material mat;
    m.read("color", mat.color, Range::closed(0, 1), "diffuse albedo, linear RGB [0-1]");
    m.read("specular", mat.specular, Range::closed(0, 1), "highlight strength [0-1]");
    m.read("shininess", mat.shininess, Range::closed(1, 4096), "Blinn-Phong exponent [-]");
    m.read("opacity", mat.opacity, Range::closed(0, 1), "1 opaque, < 1 blended [0-1]");
    m.read("visible", mat.visible, "false leaves the object out of the image");
    m.finish();
    return mat;
}

}  // namespace

Material RenderParams::material_for(const std::string& name, bool obstacle) const {
    if (auto it = materials.find(name); it != materials.end()) return it->second;
    Material m;
    if (obstacle) {
        m.color = Vec3(0.6, 0.62, 0.65);
        m.opacity = 0.35;
    }
    return m;
}

RenderParams read_render_params(JsonReader& b) {
    RenderParams p;
    b.read_choice("backend", p.backend, backend_names(), "render backend");
    std::array<int, 2> resolution{p.settings.width, p.settings.height};
    b.read("resolution", resolution, Range::closed(16, 16384), "image width and height [pixels]");
    p.settings.width = resolution[0];
    p.settings.height = resolution[1];
    b.read("samples", p.settings.samples, Range::closed(1, 64), "anti-aliasing samples per pixel");
    JsonReader cam = b.object("camera", "pinhole camera");
    cam.read("eye", p.camera.eye, Range{}, "camera position [m]");
    cam.read("look_at", p.camera.look_at, Range{}, "point the camera looks at [m]");
    cam.read("up", p.camera.up, Range{}, "up direction");
    cam.read("fov_deg", p.camera.fov_deg, Range::closed(1, 170), "vertical field of view [deg]");
    cam.finish();
    if ((p.camera.eye - p.camera.look_at).norm() < 1e-9) cam.fail("look_at", "equals eye");
    if (b.has("lights")) p.lights.clear();
    for (auto& l : b.objects("lights", "point lights; the first casts shadows")) {
        Light light;
        l.read("position", light.position, Range{}, "light position [m]");
        l.read("color", light.color, Range::closed(0, 1), "light colour, linear RGB [0-1]");
        l.read("intensity", light.intensity, Range::non_negative(), "relative intensity [-]");
        l.finish();
        p.lights.push_back(light);
    }
    JsonReader g = b.object("ground", "ground plane");
    g.read("enabled", p.ground, "draw the ground plane");
    g.read("height", p.ground_height, Range{}, "height of the ground plane [m]");
    g.read("color", p.ground_color, Range::closed(0, 1), "ground albedo, linear RGB [0-1]");
    g.finish();
    b.read("background", p.background, Range::closed(0, 1), "background colour, linear RGB");
    b.read("ambient", p.ambient, Range::closed(0, 1), "ambient light level [0-1]");
    b.read("draw_obstacles", p.draw_obstacles, "draw the scene's obstacles");
    JsonReader mats = b.object("materials", "material per object name (fluid or obstacle)");
    for (const auto& [name, value] : mats.node().items()) {
        JsonReader m = mats.object(name);
        p.materials[name] = read_material(m);
    }
    b.finish();
    return p;
}

}  // namespace tide::render
