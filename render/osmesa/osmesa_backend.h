#pragma once
/// Preview renderer on OSMesa (Mesa llvmpipe, OpenGL 4.5 core): a shadow-mapped Blinn-Phong
/// rasteriser that turns a RenderScene into an RGBA8 image without a display or a GPU.
///
/// Frame outline (OsmesaBackend::render):
///   1. upload every object's mesh (its per-vertex normals, or flat normals computed here);
///   2. shadow pass: depth of all objects seen from lights[0] into a depth texture, with a
///      perspective frustum fitted to the casters and the ground they shadow;
///      @see Williams, Casting Curved Shadows on Curved Surfaces, SIGGRAPH 1978
///   3. main pass into a multisampled FBO: opaque objects, the ground plane, then objects
///      with opacity < 1, blended back to front; lighting is linear, sRGB-encoded at the end;
///      @see Blinn, Models of Light Reflection for Computer Synthesized Pictures, SIGGRAPH 1977
///   4. resolve (glBlitFramebuffer), glReadPixels, flip to top-to-bottom rows.
///
/// All scene colours (material, ground, background, light) are linear RGB in [0, 1]. Lights
/// are point lights without distance falloff (intensity is a plain scale); only lights[0]
/// casts shadows, and every object casts an opaque shadow whatever its opacity.
///
/// Threads: llvmpipe reads LP_NUM_THREADS once per process, when the first GL context of the
/// process is created. settings.threads > 0 sets it (never overriding a user-set value) before
/// this backend creates its context, so it takes effect only if no OSMesa context existed yet.
///
/// One OsmesaBackend owns one GL context, created at the first render() and destroyed with
/// the backend; render() makes it current on the calling thread and releases it on return,
/// so a backend may move between threads but must not be used by two threads at once.
#include <memory>

#include "render/render.h"

namespace tide::render {

struct OsmesaRenderContext;  ///< the GL context and its objects (defined in osmesa_backend.cpp)

class OsmesaBackend final : public Backend {
  public:
    OsmesaBackend();
    ~OsmesaBackend() override;
    OsmesaBackend(const OsmesaBackend&) = delete;
    OsmesaBackend& operator=(const OsmesaBackend&) = delete;

    /// Throws ConfigError for invalid settings or scene values, Error for GL failures.
    Image render(const RenderScene& scene, const RenderSettings& settings) override;

  private:
    std::unique_ptr<OsmesaRenderContext> context_;
};

}  // namespace tide::render
