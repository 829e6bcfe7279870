#pragma once
/// The one place tide talks to Embree (3.13 here): a process-wide device with its error
/// callback, and a scene of triangle meshes owned in RAII. Everything else in the path tracer
/// sees only Ray and Hit, so a move to Embree 4 changes this adapter alone.
#include <cstdint>
#include <limits>
#include <vector>

#include "core/mesh.h"
#include "core/types.h"

struct RTCGeometryTy;  // Embree's geometry handle, without its header

namespace tide::render::embree {

struct Ray {
    Vec3f origin;
    Vec3f direction;  ///< need not be unit; t is in units of its length
    float t_near = 0;
    float t_far = std::numeric_limits<float>::infinity();
    float time = 0;  ///< within the shutter, [0, 1]: where moving meshes are (motion blur)
};

struct Hit {
    static constexpr unsigned kNone = ~0u;
    float t = std::numeric_limits<float>::infinity();
    unsigned geometry = kNone;  ///< index of the mesh in the order added
    unsigned primitive = 0;     ///< triangle index
    float u = 0, v = 0;         ///< barycentrics of vertices 1 and 2
    Vec3f normal{0, 0, 0};      ///< geometric normal, unnormalised, outward for CCW triangles
    bool hit() const { return geometry != kNone; }
};

/// Primitives Embree knows only by their bounds and a ray query (user geometry): an implicit
/// field cut into bricks. Queries run concurrently.
class UserGeometry {
  public:
    virtual ~UserGeometry() = default;
    virtual std::size_t size() const = 0;
    virtual void bounds(std::size_t primitive, Vec3f& lo, Vec3f& hi) const = 0;
    /// The nearest surface crossing of the ray within (t_near, t_far) inside the primitive:
    /// its t and outward geometric normal; false when there is none.
    virtual bool intersect(std::size_t primitive, const Ray& ray, float& t,
                           Vec3f& normal) const = 0;
};

/// How much build time to spend for faster traversal: meshes rebuilt every frame want less.
enum class BuildQuality { low, medium, high };

class Scene {
  public:
    explicit Scene(BuildQuality quality = BuildQuality::medium);
    ~Scene();
    Scene(const Scene&) = delete;
    Scene& operator=(const Scene&) = delete;

    /// Adds a copy of the mesh; returns its geometry index (0, 1, ... in call order). With
    /// vertex velocities and a shutter open `shutter` seconds, the mesh moves linearly over
    /// it (Embree's motion blur, two time steps: x -+ v shutter / 2 at ray times 0 and 1).
    unsigned add(const TriangleMesh& mesh, float shutter = 0);
    /// Adds spheres (Embree's sphere points); a hit's primitive is the sphere's index. With
    /// `velocities` (one per sphere) and an open `shutter` [s] they move as add() moves a mesh.
    unsigned add_spheres(const std::vector<Vec3f>& centers, const std::vector<float>& radii,
                         const std::vector<Vec3f>& velocities = {}, float shutter = 0);
    /// Adds user geometry (kept by reference: it must outlive the scene).
    unsigned add_user(const UserGeometry& geometry);
    /// Builds the BVH; call once after the last add(). Throws Error on an Embree failure.
    void commit();

    Hit intersect(const Ray& ray) const;
    bool occluded(const Ray& ray) const;
    /// Traces 16 coherent rays (camera rays through a 4 x 4 block of pixels) as one packet;
    /// `active[i]` false skips lane i.
    void intersect16(const Ray* rays, const bool* active, Hit* hits) const;

  private:
    unsigned attach(::RTCGeometryTy* geometry, const char* what);
    struct Handles;
    Handles* h_;
    unsigned count_ = 0;
    BuildQuality quality_;
};

/// Embree's version and the ISA it dispatches to, for logs and the benchmark.
const char* version();

}  // namespace tide::render::embree
