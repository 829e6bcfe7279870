#pragma once
/// The implicit surface layer of Kim 2000 over a particle system (PHYSICS.md §3.3-3.4): each
/// particle is a point skeleton with a field K(r) of compact support, the liquid is where
/// their sum plus the propagation bulges beside rigid obstacles exceeds the iso-value c, and
/// nothing is liquid inside a rigid obstacle. Any stage can evaluate it; the path tracer ray
/// traces it by stepping and bisection.
///
/// @see M. P. Gascuel, An implicit formulation for precise contact modeling between flexible
///      solids, SIGGRAPH 1993 (the field functions and the contact terms).
/// @see K. Kim, Animating highly viscous liquids with particle system and implicit surface
///      modeling, 2000.
#include <vector>

#include "core/neighbors.h"
#include "core/obstacles.h"
#include "core/types.h"

namespace tide {

/// K(r): c + k (e - r) + a_nl (e - r)^2 inside the thickness e; a cubic Hermite from (e, c,
/// slope -k) to (R, 0, slope 0) out to the scope R; 0 beyond. Admissible (monotone,
/// non-negative) iff k (R - e) <= 3 c. The gradient at the rest surface r = e is the
/// stiffness k (Gascuel's linear radial elasticity).
struct FieldProfile {
    Real thickness = 0.6;  ///< e [m]: skeleton to rest surface
    Real scope = 2.0;      ///< R [m]: support radius
    Real stiffness = 0;    ///< k [1/m]; 0 takes 2 c / (R - e)
    Real nonlinear = 0;    ///< a_nl [1/m^2]: 0 is linear stiffness
    Real iso = 1;          ///< c

    Real k() const { return stiffness > 0 ? stiffness : 2 * iso / (scope - thickness); }
    Real value(Real r) const;
    Real derivative(Real r) const;  ///< dK/dr
    /// k (R - e) <= 3 c (and e < R).
    bool admissible() const;
};

/// h(x) of the propagation zone beside a rigid obstacle, x the distance from it: rises from 0
/// with slope k to its peak a0 and falls back to 0 with zero slope at the width w (C1).
struct Attenuation {
    Real k = 1;       ///< slope at the obstacle surface (the field's stiffness)
    Real width = 1;   ///< w [m]
    Real peak = 0.1;  ///< a0 (reduced to k w / 4 when the rise would pass w / 2)

    Real value(Real x) const;
    Real derivative(Real x) const;
    Real rise_end() const;  ///< x_m, where h reaches its peak
};

struct ImplicitParams {
    Real thickness_scale = 1.2;  ///< e as a multiple of the particle radius (0.6 d0)
    Real scope_scale = 4.0;      ///< R as a multiple of the particle radius (2 d0)
    Real stiffness = 0;          ///< k [1/m]; 0 = 2 c / (R - e)
    Real nonlinear = 0;          ///< a_nl [1/m^2]
    Real bulge_width_scale = 2;  ///< w as a multiple of the particle radius; 0: no bulge
    Real attenuation = 0.5;      ///< a: peak of h over the deepest compression [-]
};

class ImplicitLiquid {
  public:
    /// The liquid of these particles (all of one radius, the mean of `radii`), clipped by
    /// `obstacles` (may be null).
    ImplicitLiquid(std::vector<Vec3> particles, Real radius, const ImplicitParams& params,
                   const ObstacleSet* obstacles);

    /// Phi(P) - c: positive inside the liquid, -inf inside a rigid obstacle.
    Real field(const Vec3& p) const;
    /// Grad Phi by central differences (epsilon = 1e-3 d0); points into the liquid.
    Vec3 gradient(const Vec3& p) const;

    /// Axis-aligned boxes of side R that together hold every point where the field can be
    /// positive (they do not overlap: each is one cell of a grid).
    const std::vector<Aabb>& bricks() const { return bricks_; }
    /// The first t in [t0, t1] where the field along o + t d changes sign from its value at
    /// t0, by steps of step() and bisection to tolerance(); false when it does not, or when
    /// the ray meets a rigid obstacle first (there the obstacle's surface is the boundary).
    bool first_crossing(const Vec3& o, const Vec3& d, Real t0, Real t1, Real& t) const;

    const FieldProfile& profile() const { return profile_; }
    Real step() const { return step_; }
    Real tolerance() const { return tolerance_; }
    std::size_t size() const { return particles_.size(); }

  private:
    Real particles_field(const Vec3& p) const;

    std::vector<Vec3> particles_;
    FieldProfile profile_;
    const ObstacleSet* obstacles_;
    std::vector<int> bulging_;        ///< obstacles the undeformed liquid penetrates
    std::vector<Attenuation> bulge_;  ///< one per entry of bulging_
    NeighborGrid grid_;
    std::vector<Aabb> bricks_;
    Real step_ = 0, tolerance_ = 0, epsilon_ = 0;
};

}  // namespace tide
