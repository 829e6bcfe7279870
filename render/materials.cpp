/// Named materials: measured indices of refraction and absorption colours an artist can start
/// from. Each also carries a preview look, so the same preset reads well in both backends.
#include <map>

#include "core/error.h"
#include "render/render.h"

namespace tide::render {
namespace {

Material dielectric(Real ior, Vec3 preview, Real opacity, Vec3 absorption, Real depth,
                    int priority) {
    Material m;
    m.type = MaterialType::dielectric;
    m.ior = ior;
    m.color = preview;
    m.opacity = opacity;
    m.specular = 0.6;
    m.shininess = 128;
    m.absorption_color = absorption;
    m.absorption_depth = depth;
    m.priority = priority;
    return m;
}

const std::map<std::string, Material>& table() {
    static const std::map<std::string, Material> t = [] {
        std::map<std::string, Material> m;
        // Water: n = 1.333 (visible light, 20 C); pure water turns faintly blue over metres.
        m["water"] = dielectric(1.333, {0.15, 0.4, 0.85}, 0.8, {0.7, 0.88, 0.95}, 1.0, 0);
        // Soda-lime glass n = 1.52, a slight green over 10 cm (the edge colour of a pane).
        // Priority 1: a wall owns any liquid the surfacer pushed into it.
        m["glass"] = dielectric(1.52, {0.7, 0.75, 0.8}, 0.25, {0.92, 0.97, 0.94}, 0.1, 1);
        // Honey: n = 1.49 (about 18 % water), amber over a few centimetres.
        m["honey"] = dielectric(1.49, {0.85, 0.55, 0.1}, 0.9, {0.9, 0.6, 0.2}, 0.04, 0);
        // Egg white: n = 1.36, nearly clear, faint yellow.
        m["egg_white"] = dielectric(1.36, {0.9, 0.9, 0.8}, 0.5, {0.95, 0.93, 0.8}, 0.02, 0);
        Material yolk;
        yolk.type = MaterialType::glossy;
        yolk.color = {0.9, 0.5, 0.05};
        yolk.specular = 0.5;
        yolk.roughness = 0.1;
        m["yolk"] = yolk;
        Material plastic;
        plastic.color = {0.8, 0.8, 0.8};
        m["plastic"] = plastic;
        Material matte;
        matte.type = MaterialType::diffuse;
        matte.color = {0.8, 0.8, 0.8};
        matte.specular = 0;
        m["matte"] = matte;
        return m;
    }();
    return t;
}

}  // namespace

std::vector<std::string> material_names() {
    std::vector<std::string> names;
    for (const auto& [name, m] : table()) names.push_back(name);
    return names;
}

Material named_material(const std::string& name) {
    if (auto it = table().find(name); it != table().end()) return it->second;
    std::string valid;
    for (const auto& n : material_names()) valid += (valid.empty() ? "" : ", ") + n;
    throw ConfigError("unknown material '" + name + "'; named materials: " + valid);
}

}  // namespace tide::render
