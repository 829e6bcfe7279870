#pragma once
/// Obstacles as the SPH solver's walls: the particle lattice continued inside each obstacle.
///
/// The sites of a lattice of the particle spacing dp that lie within the support of an
/// obstacle's surface, inside it, are moved along the normal onto the offset surfaces at
/// depths dp/2, 3dp/2, 5dp/2 (each site onto the one of its own layer), so that the first
/// layer is where the next row of a lattice resting against the wall would be. Each site
/// stands for one particle's volume, as the domain box's continued lattice does. A flat wall
/// is then the half-space tables' wall; a convex edge holds fewer sites than a plane through
/// its nearest point (which read a particle beside a piston's edge 10 % compressed and threw
/// it out at 14 m/s), and a crease holds both of its faces' (the nearest surface alone is one
/// wall of two in the fold of a bending knee).
///
/// Like Akinci et al. 2012's boundary particles (Versatile rigid-fluid coupling for
/// incompressible SPH, SIGGRAPH), but in layers of the fluid's own lattice instead of one
/// layer with normalised volumes.
///
/// A rigidly moving obstacle is sampled once in its own frame and posed each step; an
/// animated mesh is sampled again at each pose; a static one once. Sites outside the domain
/// box are left to the box's own continued lattice.
#include <cstdint>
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

    /// Moves the sites to the obstacles' current time (a no-op when none moves).
    void pose(const ObstacleSet& obstacles);

    /// Of the sites within the support of x: sum W, sum grad W (the gradient with respect to
    /// the site, pointing into the fluid, as the walls' push) and sum v.grad W with each site's
    /// velocity (the density rate the motion adds), per unit particle mass.
    struct Sums {
        Real density = 0;
        Vec3 push = Vec3::Zero();
        Real rate = 0;
    };
    Sums sums(const Vec3& x, const CubicKernel& W) const;

    std::size_t size() const { return x_.size(); }
    const std::vector<Vec3>& sites() const { return x_; }

  private:
    /// The lattice sites inside `o` within `layers` spacings of its surface, projected onto
    /// their layers' offset surfaces, within `region`; the lattice has a site at `anchor`.
    std::vector<Vec3> sample(const Obstacle& o, const Aabb& region, const Vec3& anchor,
                             Real spacing) const;
    void collect(const ObstacleSet& obstacles);

    struct Body {
        std::size_t obstacle = 0;
        /// rigid motion: the sites in the body's frame, posed each step
        bool rigid = false;
        std::vector<Vec3> local;
    };
    std::vector<Body> bodies_;
    Aabb domain_;
    Real spacing_ = 0, support_ = 0;
    int layers_ = 0;
    bool moves_ = false;
    std::vector<Vec3> x_, v_;  ///< the sites and their velocities, in the grid's order
    NeighborGrid grid_;
};

}  // namespace tide::solvers
