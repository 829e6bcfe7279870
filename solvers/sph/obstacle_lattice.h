#pragma once
/// Obstacles as the SPH solver's walls: the particle lattice continued inside each obstacle,
/// as sites that each stand for a share of one particle's volume.
///
/// The solid within the kernel's support of its surface is cut into layers one spacing dp
/// thick, and each layer is sampled on its middle surface, at depths dp/2, 3dp/2, 5dp/2: the
/// first layer is where the next row of a lattice resting against the wall would be. A flat
/// wall is then the half-space tables' wall; a convex edge holds fewer sites than a plane
/// through its nearest point (which read a particle beside a piston's edge 10 % compressed
/// and threw it out at 14 m/s), and a crease holds both of its faces' (the nearest surface
/// alone is one wall of two in the fold of a bending knee). Like Akinci et al. 2012's
/// boundary particles (Versatile rigid-fluid coupling for incompressible SPH, SIGGRAPH),
/// but in layers with volumes from the geometry instead of one layer with volumes from the
/// particles' own crowding.
///
/// - Boxes, tanks, cylinders, capsules: the lattice points of spacing dp inside, each moved
///   along the normal onto its layer's surface, of one particle's volume. Exact where a face
///   runs along the lattice (a moving body's lattice is its own, so a turned box is exact
///   too); across it the points crowd and thin out (beside a floor tilted 25 degrees a
///   particle read 0.82-1.25 of a level floor's share, beside a sphere 0.5-1.5). A plane is
///   sampled in its own frame: exact. A sphere is sampled as a fine mesh (below).
/// - Triangle meshes: each layer is the mesh moved inwards by its depth along the vertex
///   normals, each triangle cut into sub-triangles under 2/3 dp across, a site at each one's
///   centre with its area times dp as volume (a quadrature of the layer, even on any surface).
///   A site farther than a quarter spacing from its depth (a layer past a thin wall's middle)
///   is left out.
///
/// A rigidly moving obstacle is sampled and indexed once in its own frame, and a query is
/// carried into that frame (nothing is rebuilt per step). An animated mesh's sites keep
/// their triangle and barycentric place and are laid out again on each pose, with the skin's
/// velocity. Sites outside the domain box are left to the box's own continued lattice.
#include <array>
#include <cstdint>
#include <optional>
#include <vector>

#include "core/neighbors.h"
#include "core/obstacles.h"
#include "core/types.h"
#include "solvers/sph/kernel.h"

namespace tide::solvers {

class ObstacleLattice {
  public:
    /// Samples every obstacle of `obstacles` at its current time.
    ObstacleLattice(const ObstacleSet& obstacles, const Aabb& domain, Real spacing, Real support);

    /// Moves the sites to the obstacles' current time: a rigid body takes its pose, an
    /// animated mesh's sites are laid out again (a no-op when none moves).
    void pose(const ObstacleSet& obstacles);

    /// Of the sites within the support of x, each weighted by its volume in particles: sum W,
    /// sum grad W (the gradient with respect to the site, pointing into the fluid, as the
    /// walls' push) and sum v.grad W with each site's velocity (the density rate the motion
    /// adds), per unit particle mass.
    struct Sums {
        Real density = 0;
        Vec3 push = Vec3::Zero();
        Real rate = 0;
    };
    Sums sums(const Vec3& x, const CubicKernel& W) const;

    /// Sites of all obstacles (a rigid body's, whether in the domain or not).
    std::size_t size() const;
    /// The moving obstacles' sites in the domain, where their current pose puts them.
    std::vector<Vec3> moving_sites() const;

  private:
    /// A site on a mesh's layer: barycentric place on a triangle, depth, and its share of the
    /// triangle's area.
    struct MeshSite {
        std::uint32_t triangle = 0;
        Real b0 = 0, b1 = 0;
        Real depth = 0, share = 0;
    };
    /// The lattice points (spacing, one at `anchor`) within `region` inside `o` within the
    /// support's layers of its surface, each moved onto its layer's middle surface.
    std::vector<Vec3> shape_sites(const Obstacle& o, const Aabb& region, const Vec3& anchor,
                                  Real spacing) const;
    /// A plane's layers: the lattice in its own frame, within the domain.
    std::vector<Vec3> plane_sites(const PlaneObstacle& plane, Real spacing) const;
    /// The layers under a mesh's surface, in its current pose (see the header's comment), of
    /// the triangles within reach of `region`, the sites off their depth left out; without a
    /// region, every site of every triangle.
    std::vector<MeshSite> mesh_sites(const MeshObstacle& mesh, const std::optional<Aabb>& region,
                                     Real spacing) const;
    /// Where a mesh's sites lie in its current pose, their volumes and velocities.
    void lay_out(const MeshObstacle& mesh, const std::vector<MeshSite>& sites, Real spacing,
                 std::vector<Vec3>& x, std::vector<Real>& volume, std::vector<Vec3>* v) const;
    /// The animated meshes' sites in their current pose.
    void collect_skinned(const ObstacleSet& obstacles);

    enum class Kind { fixed, rigid, skinned };
    struct Body {
        std::size_t obstacle = 0;
        Kind kind = Kind::fixed;
        /// (fixed: the sites, kept in still_) rigid: the sites in the body's frame
        std::vector<Vec3> local;
        std::vector<Real> volume;
        std::vector<MeshSite> skin;  ///< skinned: laid out at each pose
        /// rigid: the pose's scale when sampled, the sites indexed in the body's frame and
        /// their bounds there; the current pose, the sites' volume growth under its scale,
        /// and where in the world a query can reach a site
        Real scale = 1;
        NeighborGrid grid;
        Aabb local_bounds;
        Pose pose;
        Real grown = 1;
        Aabb reach;
    };
    /// A rigid body's part of sums(x).
    void add_rigid(const Body& body, const Vec3& x, const CubicKernel& W, Sums& s) const;
    std::vector<Body> bodies_;
    Aabb domain_;
    Real spacing_ = 0, support_ = 0;
    int layers_ = 0;
    bool moves_ = false;
    /// Sites with their velocities and volumes, indexed for the queries.
    struct Sites {
        std::vector<Vec3> x, v;
        std::vector<Real> volume;
        NeighborGrid grid;
        void clear() { x.clear(), v.clear(), volume.clear(); }
    };
    bool in_domain(const Vec3& x) const {
        return (x.array() > domain_.min.array()).all() && (x.array() < domain_.max.array()).all();
    }
    void keep(Sites& sites, const Vec3& x, const Vec3& v, Real volume) const;
    /// The still obstacles' sites, sampled and indexed once; the animated meshes', at each
    /// pose.
    Sites still_, skinned_;
    std::vector<std::size_t> rigid_;  ///< bodies_ that move rigidly
};

}  // namespace tide::solvers
