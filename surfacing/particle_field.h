#pragma once
/// Particle-to-grid rasterisation for surfacing: an implicit field on a node grid whose
/// {value > iso} region is the liquid. Both fields use the compact kernel
/// k(s) = max(0, 1 - s^2)^3, s = |x - x_i| / R_i, with support R_i = kernel_scale * r_i (the
/// kernel of Zhu & Bridson 2005, the shape of Mueller et al. 2003's poly6).
///
/// The grid covers the particles' bounds padded by the largest support plus two voxels, so
/// its boundary nodes are outside. Rasterisation gathers: particles are sorted into cells of
/// the support size, and each slab of voxel layers sums, in that fixed sorted order, the
/// particles of the cell layers that can reach it. Results do not depend on the thread count.
#include <string>
#include <vector>

#include "core/grid.h"
#include "core/particles.h"

namespace tide::surfacing {

struct FieldParams {
    Real voxel_size = 0;       ///< node spacing [m]; must be > 0
    Real kernel_scale = 2.5;   ///< kernel support R as a multiple of the particle radius [-], > 1
    Real iso = 1;              ///< surface radius of an isolated particle / its radius [-]
    int smoothing_passes = 1;  ///< Laplacian smoothing passes (zhu_bridson2005, marker_field)
    // yu_turk2013 only:
    Real anisotropy_scale = 8;  ///< neighbourhood radius for the kernel's shape / radius [-]
    Real max_stretch = 4;       ///< largest ratio of a kernel's axes' eigenvalues, k_r [-]
    Real centre_smoothing = 1;  ///< kernel centre: particle + this * neighbours' mean [-]
    Real min_neighbours = 25;   ///< fewer neighbours blend to the isotropic kernel, N_eps [-]
};

struct ParticleField {
    ScalarGrid<float> grid;
    float iso = 0;  ///< inside is grid value > iso
    /// Where each particle's kernel is centred, when that is not the particle itself
    /// (yu_turk2013's smoothed centres); empty otherwise.
    std::vector<Vec3> centres;
};

/// Per-particle radii [m]: the scalar attribute "radius" when present, else default_radius.
/// Throws Error naming the first particle with a non-positive or non-finite radius.
std::vector<Real> particle_radii(const ParticleSet& particles, Real default_radius);

/// Blobby sum f(x) = sum_i k(|x - x_i| / R_i), dimensionless (Blinn 1982, "A Generalization
/// of Algebraic Surface Drawing"). iso = k(params.iso / kernel_scale), so an isolated particle
/// gives a sphere of params.iso times its radius; neighbours merge smoothly.
ParticleField metaball_field(const ParticleSet& particles, Real default_radius,
                             const FieldParams& params);

/// Zhu & Bridson 2005 ("Animating Sand as a Fluid", SIGGRAPH 2005, §6.1): with normalised
/// weights w_i = k_i / sum_j k_j, the averaged centre x_bar = sum w_i x_i and radius
/// r_bar = sum w_i r_i give f(x) = iso * r_bar - |x - x_bar| [m] (minus their signed distance,
/// so inside is f > 0 = the returned iso). An isolated particle is an exact sphere; a flat
/// layer of particles has its surface one radius out, unlike the metaball sum. The field is
/// then smoothed by `smoothing_passes` explicit Laplacian steps f += 1/2 (mean6(f) - f), to
/// damp the bumps and small spurious blobs the averaged centre leaves in concave regions
/// (an artefact Zhu & Bridson point out; level-set smoothing of the skin is the usual remedy,
/// cf. Bhattacharya, Gao & Bargteil, SCA 2011). Each pass moves a surface of curvature
/// radius rho inward by about voxel^2 / (6 rho); flat surfaces do not move.
ParticleField zhu_bridson_field(const ParticleSet& particles, Real default_radius,
                                const FieldParams& params);

/// Yu & Turk 2013 ("Reconstructing Surfaces of Particle-Based Fluids Using Anisotropic
/// Kernels", ACM TOG 32(1)): the metaball sum of metaball_field with each kernel centred on
/// its particle's smoothed position (eq. 6, centre_smoothing = lambda) and stretched along the
/// principal axes of its neighbourhood (eq. 7-15): flattened across a sheet, along a jet, round
/// where the neighbourhood is. Each kernel keeps the isotropic support's volume, so a body's
/// interior sums as metaball_field does and iso keeps its meaning; a lone particle is the
/// same sphere. Neighbourhoods are found within anisotropy_scale times the largest radius.
ParticleField anisotropic_field(const ParticleSet& particles, Real default_radius,
                                const FieldParams& params);

/// Genevaux, Habibi & Dischler 2003, §2.3 (PHYSICS.md §1.7): markers counted per voxel
/// (each marker to its nearest node), divided by the count of a voxel full of markers at
/// spacing 2r, then `smoothing_passes` Laplacian passes; iso = 1/2, half full. Cheap and
/// faithful to the paper, with its known artefact: droplets of a few markers fall below the
/// level and disappear, and the surface is only as smooth as the smoothing makes it.
ParticleField marker_count_field(const ParticleSet& particles, Real default_radius,
                                 const FieldParams& params);

}  // namespace tide::surfacing
