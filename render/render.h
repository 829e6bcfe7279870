#pragma once
/// The render interface every backend implements: a scene of meshes with materials, a ground
/// plane, lights and a camera in, an RGBA8 image out.
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "core/image.h"
#include "core/mesh.h"
#include "core/types.h"

namespace tide::render {

struct Camera {
    Vec3 eye{2.0, 1.5, 2.5};
    Vec3 look_at{0.5, 0.3, 0.5};
    Vec3 up{0, 1, 0};
    Real fov_deg = 40;  ///< vertical field of view
};

struct Light {
    Vec3 position{2, 4, 3};  ///< a point light (the shadow caster)
    Vec3 color{1, 1, 1};
    Real intensity = 1;
};

struct Material {
    Vec3 color{0.2, 0.45, 0.85};  ///< diffuse albedo, linear RGB in [0, 1]
    Real specular = 0.3;          ///< strength of the Blinn-Phong highlight
    Real shininess = 64;
    Real opacity = 1;     ///< < 1 blends (a preview of transparency only)
    bool visible = true;  ///< false leaves the object out of the image (a solids-only view)
};

struct Object {
    std::string name;
    const TriangleMesh* mesh = nullptr;  ///< not owned
    Material material;
    /// The mesh is closed and outward-oriented, so its back faces are never seen: backends
    /// may cull them (about half the raster work). false draws both sides (open surfaces).
    bool closed = false;
};

struct RenderScene {
    Camera camera;
    std::vector<Light> lights;
    std::vector<Object> objects;
    bool ground = true;
    Real ground_height = 0;
    Vec3 ground_color{0.75, 0.75, 0.72};
    Vec3 background{0.82, 0.87, 0.93};
    Real ambient = 0.25;
};

struct RenderSettings {
    int width = 640;
    int height = 360;
    int samples = 4;  ///< anti-aliasing samples per pixel
    int threads = 0;  ///< 0: backend default
};

/// Top-to-bottom rows of RGBA8 pixels (core/image.h, which also writes PNG).
using tide::Image;

class Backend {
  public:
    virtual ~Backend() = default;
    virtual Image render(const RenderScene& scene, const RenderSettings& settings) = 0;
};

/// Names of the backends this build has (e.g. "osmesa").
std::vector<std::string> backend_names();
/// Creates a backend by name; an unknown name throws ConfigError listing the valid ones.
std::unique_ptr<Backend> make_backend(const std::string& name);

}  // namespace tide::render
