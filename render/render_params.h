#pragma once
/// The scene's `render` block: backend, image size, camera, lights, ground and a material per
/// object name (fluids by their name, obstacles by theirs).
#include <map>
#include <string>

#include "core/json_reader.h"
#include "render/render.h"

namespace tide::render {

struct RenderParams {
    std::string backend = "osmesa";
    RenderSettings settings;
    Camera camera;
    std::vector<Light> lights{Light{}};
    bool ground = true;
    Real ground_height = 0;
    Vec3 ground_color{0.75, 0.75, 0.72};
    Vec3 background{0.82, 0.87, 0.93};
    Real environment_intensity = 1;
    Real ambient = 0.25;
    bool exr = false;
    /// Path tracer: the shutter's open time, a fraction of the frame interval (motion blur).
    Real shutter = 0.5;
    /// Feature layers written with the beauty into render/frame_NNNN.exr (aov_names()).
    std::vector<std::string> aovs;
    std::string environment_image;  ///< PNG path as written (relative: to the scene file)
    Real environment_rotation_deg = 0;
    bool particles = false;  ///< draw the simulation's particles as spheres, not surfaces
    std::map<std::string, Material> materials;
    bool draw_obstacles = true;

    /// A scene with this block's camera, lights, ground and sky and no objects yet.
    RenderScene scene() const;
    /// The material of `name`, or a default: fluids blue plastic, obstacles glass.
    Material material_for(const std::string& name, bool obstacle) const;
};

/// The layers `render.aovs` may list: albedo, normal, depth, object_id, motion.
const std::vector<std::string>& aov_names();

/// Reads the block strictly (finishes it: unknown keys throw ConfigError).
RenderParams read_render_params(JsonReader& block);

}  // namespace tide::render
