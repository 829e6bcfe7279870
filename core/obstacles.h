#pragma once
/// Signed-distance obstacles: analytic primitives and closed triangle meshes.
///
/// Convention used by every solver: distance(p) is NEGATIVE inside the solid material and
/// positive in free space (metres); normal(p) is the unit outward gradient, pointing from the
/// solid into free space. All queries are const, so they may be called concurrently from
/// parallel_for; only set_time, which poses a moving obstacle, changes one, between a
/// solver's passes. The up axis is +y (gravity points along -y).
#include <array>
#include <cstdint>
#include <filesystem>
#include <limits>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "core/mesh.h"
#include "core/mesh_animation.h"
#include "core/motion.h"
#include "core/types.h"

namespace tide {

class JsonReader;

/// Coefficients of a collision response, used by solvers that resolve contacts impulsively
/// or with penalties: after a contact the normal velocity is reflected and scaled by
/// `restitution`, and the tangential velocity is reduced Coulomb-style by `friction`.
struct ContactParams {
    Real restitution = 0.3;  ///< e in [0, 1]: 0 = inelastic (stops), 1 = elastic bounce [-]
    Real friction = 0.2;     ///< mu >= 0, Coulomb coefficient, tangential/normal impulse [-]
};

/// Damping ratio of a linear spring-dashpot contact that rebounds at `restitution` e:
/// zeta = -ln e / sqrt(pi^2 + ln^2 e) (a damped linear oscillator's half period); the
/// dashpot is then c = 2 zeta sqrt(m k) for effective mass m and stiffness k.
Real restitution_damping_ratio(Real restitution);

/// Velocity boundary condition imposed on the liquid at the obstacle surface.
enum class BoundaryCondition {
    free_slip,  ///< u.n = v_obstacle.n; tangential velocity is left free
    no_slip,    ///< u = v_obstacle
};

/// A rigid solid described by its signed distance.
class Obstacle {
  public:
    explicit Obstacle(std::string name) : name_(std::move(name)) {}
    virtual ~Obstacle() = default;
    Obstacle(const Obstacle&) = delete;
    Obstacle& operator=(const Obstacle&) = delete;

    /// Signed distance [m]: < 0 inside the solid, > 0 in free space.
    virtual Real distance(const Vec3& p) const = 0;
    /// Unit outward gradient of distance(). The default uses central differences; primitives
    /// override it with the analytic gradient.
    virtual Vec3 normal(const Vec3& p) const;
    /// Bounds of the solid material; unbounded axes are +-infinity (a plane, a tank).
    virtual Aabb bounds() const = 0;
    /// The scene-file type name: "plane", "box", "sphere", ...
    virtual const char* type() const = 0;
    /// Velocity of the solid material at p [m/s]: zero but for a MovingObstacle.
    virtual Vec3 velocity(const Vec3& p) const { return Vec3::Zero(); }
    /// Poses a moving obstacle at time t [s] (a static one ignores it). Not thread-safe:
    /// called between a solver's parallel passes, never during one.
    virtual void set_time(Real t) {}
    /// True when the obstacle has a motion whose keys differ.
    virtual bool moves() const { return false; }
    /// The fastest surface speed now, over the drawn bounds [m/s].
    virtual Real max_surface_speed() const { return 0; }

    /// What a renderer draws: by default the solid itself; a tank, whose solid is unbounded,
    /// draws its finite walls instead.
    virtual Aabb display_bounds() const { return bounds(); }
    virtual Real display_distance(const Vec3& p) const { return distance(p); }

    const std::string& name() const { return name_; }
    bool inside(const Vec3& p) const { return distance(p) < 0; }
    /// The point on the surface nearest to p (p - distance * normal).
    Vec3 closest_point(const Vec3& p) const { return p - distance(p) * normal(p); }

    BoundaryCondition boundary = BoundaryCondition::free_slip;
    ContactParams contact;

  private:
    std::string name_;
};

/// Half-space below a plane: solid where n.(p - point) < 0.
class PlaneObstacle : public Obstacle {
  public:
    /// `normal` points into free space and need not be unit length (it must be non-zero).
    PlaneObstacle(std::string name, const Vec3& point, const Vec3& normal);
    Real distance(const Vec3& p) const override;
    Vec3 normal(const Vec3& p) const override { return normal_; }
    Aabb bounds() const override;
    const char* type() const override { return "plane"; }

  private:
    Vec3 point_, normal_;
};

/// Solid axis-aligned box.
class BoxObstacle : public Obstacle {
  public:
    BoxObstacle(std::string name, const Vec3& min, const Vec3& max);
    Real distance(const Vec3& p) const override;
    Vec3 normal(const Vec3& p) const override;
    Aabb bounds() const override { return {min_, max_}; }
    const char* type() const override { return "box"; }

  private:
    Vec3 min_, max_;
};

/// A tank: the free space is the inner box [min, max]; everything outside it is solid (the
/// walls and all space beyond them), so a particle can never leave. `wall` is the thickness
/// of the walls that renderers draw (wall_bounds()); it does not change distance(). With
/// `open_top` the free space extends upwards (+y) without bound: a splash above the rim falls
/// back into the tank.
class BoxContainerObstacle : public Obstacle {
  public:
    BoxContainerObstacle(std::string name, const Vec3& min, const Vec3& max, Real wall,
                         bool open_top);
    Real distance(const Vec3& p) const override;
    Vec3 normal(const Vec3& p) const override;
    /// Unbounded: the solid includes everything beyond the walls.
    Aabb bounds() const override;
    /// The drawn walls: the inner box padded by `wall` (up to the rim when the top is open).
    Aabb wall_bounds() const;
    /// Signed distance of the finite walls only (the solid clipped to wall_bounds()), for
    /// drawing the tank; solvers use distance().
    Real wall_distance(const Vec3& p) const;
    Aabb display_bounds() const override { return wall_bounds(); }
    Real display_distance(const Vec3& p) const override { return wall_distance(p); }
    const char* type() const override { return "box_container"; }

    const Vec3& inner_min() const { return min_; }
    const Vec3& inner_max() const { return max_; }
    Real wall() const { return wall_; }
    bool open_top() const { return open_top_; }

  private:
    Vec3 min_, max_, free_max_;  // free_max_.y() = +inf with an open top
    Real wall_;
    bool open_top_;
};

class SphereObstacle : public Obstacle {
  public:
    SphereObstacle(std::string name, const Vec3& center, Real radius);
    Real distance(const Vec3& p) const override;
    Vec3 normal(const Vec3& p) const override;
    Aabb bounds() const override;
    const char* type() const override { return "sphere"; }

  private:
    Vec3 center_;
    Real radius_;
};

/// Finite capped cylinder between the cap centres `start` and `end`.
class CylinderObstacle : public Obstacle {
  public:
    CylinderObstacle(std::string name, const Vec3& start, const Vec3& end, Real radius);
    Real distance(const Vec3& p) const override;
    Vec3 normal(const Vec3& p) const override;
    Aabb bounds() const override;
    const char* type() const override { return "cylinder"; }

  private:
    Vec3 center_, axis_;  // unit axis
    Real half_length_, radius_;
};

/// Points within `radius` of the segment [start, end].
class CapsuleObstacle : public Obstacle {
  public:
    CapsuleObstacle(std::string name, const Vec3& start, const Vec3& end, Real radius);
    Real distance(const Vec3& p) const override;
    Vec3 normal(const Vec3& p) const override;
    Aabb bounds() const override;
    const char* type() const override { return "capsule"; }

  private:
    Vec3 closest_on_segment(const Vec3& p) const;
    Vec3 start_, end_;
    Real radius_;
};

/// A closed, consistently oriented triangle mesh. The unsigned distance is exact (closest
/// triangle through a bounding-volume hierarchy, O(log n) per query); the sign comes from
/// the angle-weighted pseudo-normal of the closest feature (face, edge or vertex), which is
/// exact for a closed manifold also at points next to edges and vertices. Computed in double
/// precision whatever Real is.
/// @see J. A. Baerentzen, H. Aanaes, Signed distance computation using the angle weighted
///      pseudonormal, IEEE TVCG 2005.
class MeshObstacle : public Obstacle {
  public:
    /// Throws IoError naming `source` when the mesh has no triangles or is not closed and
    /// consistently oriented. An inside-out mesh (negative volume) is flipped with a warning.
    /// Vertices at identical positions are welded first.
    MeshObstacle(std::string name, const std::vector<Eigen::Vector3d>& vertices,
                 const std::vector<Tri>& triangles, const std::string& source);
    MeshObstacle(std::string name, const TriangleMesh& mesh, const std::string& source);
    ~MeshObstacle() override;

    Real distance(const Vec3& p) const override;
    /// (p - c) / distance for the closest point c; the pseudo-normal on the surface itself.
    Vec3 normal(const Vec3& p) const override;
    Aabb bounds() const override;
    const char* type() const override { return "mesh"; }
    /// The vertex velocities of the last refit, interpolated over the closest triangle.
    Vec3 velocity(const Vec3& p) const override;

    /// The closest surface point to p within `reach` [m] (none when the surface is farther):
    /// its signed distance, the unit outward normal there, and its triangle's vertices (as
    /// given to the constructor; of welded ones the first) with the point's barycentric
    /// weights, which sum to 1. A force at the point spread by them keeps its sum.
    struct SurfacePoint {
        Real distance = 0;
        Vec3 normal = Vec3::UnitY();
        std::array<std::uint32_t, 3> vertices{};
        std::array<Real, 3> weights{};
    };
    std::optional<SurfacePoint> closest_point(const Vec3& p, Real reach) const;

    /// Moves the vertices, given in the order the constructor took them (before welding),
    /// and refits the pseudo-normals and the hierarchy's boxes over the same tree: O(n), no
    /// rebuild. `velocities` [m/s], in the same order, are the surface's from then on.
    void refit(const std::vector<Eigen::Vector3d>& positions,
               const std::vector<Eigen::Vector3d>& velocities);

    /// Generalized winding number (1 inside, 0 outside a closed mesh), exact sum of solid
    /// angles in O(n): a diagnostic and cross-check of the sign, not for inner loops.
    /// @see A. Jacobson, L. Kavan, O. Sorkine-Hornung, Robust inside-outside segmentation
    ///      using generalized winding numbers, SIGGRAPH 2013.
    double winding_number(const Vec3& p) const;

    std::size_t triangle_count() const;
    /// The mesh as used (welded, outward-oriented), e.g. for drawing, with the vertices'
    /// velocities of the last refit (none at rest).
    TriangleMesh triangle_mesh() const;
    /// The same mesh in double precision, its triangles in a fixed order (the hierarchy's;
    /// a refit keeps it), with per vertex the velocity of the last refit (empty: at rest).
    const std::vector<Eigen::Vector3d>& vertices() const;
    const std::vector<Tri>& triangles() const;
    const std::vector<Eigen::Vector3d>& vertex_velocities() const;

  private:
    struct Impl;
    std::unique_ptr<Impl> impl_;
};

/// An obstacle carried by a keyframed Motion. Queries are mapped into the body's own frame
/// (the obstacle as written in the scene), so nothing is rebuilt as it moves: distance is
/// s d_body(q) for q = pose.to_body(p), the normal R n_body(q), the velocity the pose's
/// exact surface velocity at p.
class MovingObstacle : public Obstacle {
  public:
    MovingObstacle(std::unique_ptr<Obstacle> body, Motion motion);

    Real distance(const Vec3& p) const override {
        return pose_.scale * body_->distance(pose_.to_body(p));
    }
    Vec3 normal(const Vec3& p) const override {
        return pose_.rotation * body_->normal(pose_.to_body(p));
    }
    Aabb bounds() const override { return posed(body_->bounds()); }
    const char* type() const override { return body_->type(); }
    Vec3 velocity(const Vec3& p) const override { return pose_.velocity_at(p); }
    Aabb display_bounds() const override { return posed(body_->display_bounds()); }
    Real display_distance(const Vec3& p) const override {
        return pose_.scale * body_->display_distance(pose_.to_body(p));
    }
    void set_time(Real t) override { pose_ = motion_.at(t); }
    bool moves() const override { return motion_.moves(); }
    Real max_surface_speed() const override;

    const Obstacle& body() const { return *body_; }
    const Motion& motion() const { return motion_; }
    const Pose& pose() const { return pose_; }

  private:
    /// The box around a body box's posed corners (unbounded when it is and it turns).
    Aabb posed(const Aabb& body) const;
    std::unique_ptr<Obstacle> body_;
    Motion motion_;
    Pose pose_;
};

/// A mesh obstacle that plays an animation clip stored in its file (node, skinned and morph
/// animation: MeshAnimation). set_time samples the clip at time_offset + time_scale t and
/// refits the mesh; the vertex velocities are the clip's central difference over +-0.1 ms of
/// clip time (one-sided at the clip's ends, zero where it holds a pose), which is exact
/// between keys for the linear keys of a sampled export.
class AnimatedMeshObstacle : public Obstacle {
  public:
    struct Placement {
        int clip = 0;
        Real time_offset = 0;  ///< clip time at the shot's t = 0 [s]
        Real time_scale = 1;   ///< clip seconds per shot second [-]
        Real scale = 1;        ///< the file's units to metres
        Vec3 translate = Vec3::Zero();
    };
    /// Throws IoError naming `source` when the clip's first pose is not a closed mesh.
    AnimatedMeshObstacle(std::string name, std::shared_ptr<const MeshAnimation> animation,
                         const Placement& placement, const std::string& source);

    Real distance(const Vec3& p) const override { return mesh_->distance(p); }
    Vec3 normal(const Vec3& p) const override { return mesh_->normal(p); }
    Aabb bounds() const override { return mesh_->bounds(); }
    const char* type() const override { return "mesh"; }
    Vec3 velocity(const Vec3& p) const override { return mesh_->velocity(p); }
    void set_time(Real t) override;
    bool moves() const override { return true; }
    Real max_surface_speed() const override { return max_speed_; }

    /// The mesh in its current pose, e.g. for drawing.
    const MeshObstacle& mesh() const { return *mesh_; }

  private:
    /// The vertices in the scene's frame at clip time `t` [s].
    void sample(double t, std::vector<Eigen::Vector3d>& positions) const;

    std::shared_ptr<const MeshAnimation> animation_;
    Placement placement_;
    std::unique_ptr<MeshObstacle> mesh_;
    Real max_speed_ = 0;
    Real posed_time_ = std::numeric_limits<Real>::quiet_NaN();  ///< of the last set_time
    std::vector<Eigen::Vector3d> positions_, before_, after_, velocities_;  // reused
};

/// Loads a closed mesh (OBJ, PLY, STL, ... anything assimp reads) and maps each vertex x to
/// scale * x + translation. Throws IoError naming the file when it is missing, unreadable,
/// has no triangles or is not closed.
std::unique_ptr<MeshObstacle> load_mesh_obstacle(std::string name,
                                                 const std::filesystem::path& file, Real scale = 1,
                                                 const Vec3& translation = Vec3::Zero());

/// Reads one obstacle object, e.g. `{"type": "sphere", "center": [0.5, 0.2, 0.5],
/// "radius": 0.1}`. Mesh files are relative to `scene_dir`. Calls r.finish() at the end (the
/// obstacle block belongs to this function), so an unknown key throws ConfigError naming its
/// JSON path. `default_name` is used when the block has no "name" (empty: the type name).
std::unique_ptr<Obstacle> read_obstacle(JsonReader& r, const std::filesystem::path& scene_dir,
                                        const std::string& default_name = "");

/// Reads the array `key` of `parent` (absent: no obstacles). Unnamed obstacles are named
/// "<type>_<index>"; duplicate names throw ConfigError.
std::vector<std::unique_ptr<Obstacle>> read_obstacles(JsonReader& parent,
                                                      const std::filesystem::path& scene_dir,
                                                      const std::string& key = "obstacles");

/// Result of ObstacleSet::closest.
struct ObstacleHit {
    Real distance = std::numeric_limits<Real>::infinity();  ///< signed [m]; +inf: no obstacle
    Vec3 normal = Vec3::UnitY();                            ///< unit outward normal
    int index = -1;                                         ///< obstacle index, -1: none
};

/// The union of all obstacles: distance is the minimum over them (exact outside the union).
class ObstacleSet {
  public:
    ObstacleSet() = default;
    explicit ObstacleSet(std::vector<std::unique_ptr<Obstacle>> obstacles);

    void add(std::unique_ptr<Obstacle> obstacle);
    std::size_t size() const { return obstacles_.size(); }
    bool empty() const { return obstacles_.empty(); }
    const Obstacle& operator[](std::size_t i) const { return *obstacles_[i]; }
    /// Index of the obstacle called `name`, or -1.
    int find(const std::string& name) const;

    /// Minimum signed distance [m]; +inf when empty. Obstacles whose bounds are farther than
    /// the best distance so far are skipped.
    Real distance(const Vec3& p) const;
    /// The obstacle with the smallest signed distance, its distance and its outward normal.
    ObstacleHit closest(const Vec3& p) const;
    /// Union of the obstacles' bounds.
    Aabb bounds() const;

    /// Poses every moving obstacle at time t [s]: the solvers' substep time, a frame's time
    /// for the surface and render stages.
    void set_time(Real t);
    /// True when some obstacle moves.
    bool moves() const;
    /// The fastest surface speed of any obstacle now [m/s]: a solver's step bound counts it.
    Real max_surface_speed() const;

  private:
    std::vector<std::unique_ptr<Obstacle>> obstacles_;
    std::vector<Aabb> bounds_;
};

}  // namespace tide
