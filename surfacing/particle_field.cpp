#include "surfacing/particle_field.h"

#include <tbb/enumerable_thread_specific.h>

#include <Eigen/Eigenvalues>
#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstdint>
#include <limits>
#include <string>

#include "core/error.h"
#include "core/neighbors.h"
#include "core/parallel.h"

namespace tide::surfacing {
namespace {

/// One particle in grid units: position in voxels from the grid origin, support in voxels,
/// radius in metres. Kept in float and in cell order for a cache-friendly gather.
struct Splat {
    float x, y, z;
    float support;
    float radius;
};

/// One anisotropic kernel in grid units: its (smoothed) centre in voxels, the quadratic form
/// q(d) = d^T Q d of its ellipsoid (1 at the support's edge; d in voxels) and the half-extents
/// of the ellipsoid's bounding box in voxels.
struct EllipsoidSplat {
    float x, y, z;
    float qxx, qyy, qzz, qxy, qxz, qyz;
    float ex, ey, ez;
};

/// The grid and the splats sorted by cell (z-major), with the start of each cell layer.
template <class S>
struct Layout {
    ScalarGrid<float> grid;
    std::vector<S> sorted;
    std::vector<std::uint32_t> layer_start;  ///< cell layer cz: sorted[layer_start[cz] ..)
    int cell = 1;                            ///< cell edge in voxels, >= every support
};

/// Particles in cell layers [cz0 - 1, cz1] can reach the voxel layers of cells [cz0, cz1).
constexpr int kSlabVoxels = 8;

void check_params(const FieldParams& p) {
    if (!(p.voxel_size > 0) || !std::isfinite(p.voxel_size))
        throw ConfigError("particle field: voxel_size " + std::to_string(p.voxel_size) +
                          " m must be positive");
    if (!(p.kernel_scale > 1) || !std::isfinite(p.kernel_scale))
        throw ConfigError("particle field: kernel_scale " + std::to_string(p.kernel_scale) +
                          " must be > 1");
    if (!(p.iso > 0) || !(p.iso < p.kernel_scale))
        throw ConfigError("particle field: iso " + std::to_string(p.iso) +
                          " must be in (0, kernel_scale = " + std::to_string(p.kernel_scale) + ")");
    if (p.smoothing_passes < 0)
        throw ConfigError("particle field: smoothing_passes " + std::to_string(p.smoothing_passes) +
                          " must be >= 0");
}

/// Validated radii, read in place: the "radius" attribute, else the default.
class Radii {
  public:
    Radii(const ParticleSet& particles, Real default_radius) : default_(default_radius) {
        if (particles.has_scalar("radius")) {
            particle_radii(particles, default_radius);  // validates
            attr_ = &particles.scalar("radius");
        } else if (!(default_radius > 0) || !std::isfinite(default_radius)) {
            throw ConfigError("particle field: particle radius " + std::to_string(default_radius) +
                              " m must be positive");
        }
    }
    Real operator[](std::size_t i) const { return attr_ ? (*attr_)[i] : default_; }

  private:
    const std::vector<Real>* attr_ = nullptr;
    Real default_;
};

/// Bounds of the particles; throws naming the first non-finite position.
Aabb particle_bounds(const ParticleSet& particles) {
    const std::size_t np = particles.size();
    if (np >= std::size_t(std::numeric_limits<std::uint32_t>::max()))
        throw Error("particle field: " + std::to_string(np) + " particles exceed 32-bit indices");
    Aabb bounds;
    for (std::size_t i = 0; i < np; ++i) {
        const Vec3& p = particles.position[i];
        if (!p.allFinite())
            throw NumericalError("particle field: particle " + std::to_string(i) +
                                 " has a non-finite position");
        bounds.extend(p);
    }
    return bounds;
}

/// A grid of spacing h over `bounds` padded by `reach` (the largest support) plus two voxels,
/// so that its boundary nodes are outside every kernel.
ScalarGrid<float> padded_grid(const Aabb& bounds, Real reach, Real h, float fill) {
    const Real pad = reach + 2 * h;
    const Vec3 origin = bounds.min - Vec3::Constant(pad);
    Vec3i dims;
    double nodes = 1;
    for (int a = 0; a < 3; ++a) {
        double n = std::floor((bounds.max[a] - bounds.min[a] + 2 * pad) / h) + 2;
        nodes *= n;
        if (n > 1e9 || nodes > 2e9)
            throw ConfigError("particle field: voxel_size " + std::to_string(h) +
                              " m over particle bounds of " + std::to_string(bounds.size()[a]) +
                              " m gives more than 2e9 grid nodes; increase voxel_size");
        dims[a] = int(n);
    }
    return ScalarGrid<float>(dims, origin, h, fill);
}

/// Sorts `splats` (positions in voxels of L.grid) into cells of `cell` voxels, z-major, by a
/// stable counting sort (deterministic), recording where each cell layer starts.
template <class S>
void sort_splats(Layout<S>& L, const std::vector<S>& splats, int cell) {
    const std::size_t np = splats.size();
    L.cell = std::max(1, cell);
    const Vec3i ncell = L.grid.dims() / L.cell + Vec3i::Ones();
    const std::size_t ncells = std::size_t(ncell.x()) * ncell.y() * ncell.z();
    std::vector<std::uint32_t> key(np);
    parallel_for_ranges(0, np, [&](std::size_t b, std::size_t e) {
        for (std::size_t i = b; i < e; ++i) {
            const S& s = splats[i];
            Vec3i c(int(std::floor(s.x / L.cell)), int(std::floor(s.y / L.cell)),
                    int(std::floor(s.z / L.cell)));
            c = c.cwiseMax(0).cwiseMin(ncell - Vec3i::Ones());
            key[i] = std::uint32_t((std::size_t(c.z()) * ncell.y() + c.y()) * ncell.x() + c.x());
        }
    });
    std::vector<std::uint32_t> start(ncells + 1, 0);
    for (std::uint32_t k : key) ++start[k + 1];
    for (std::size_t c = 0; c < ncells; ++c) start[c + 1] += start[c];
    L.layer_start.resize(ncell.z() + 1);
    for (int cz = 0; cz <= ncell.z(); ++cz)
        L.layer_start[cz] = start[std::size_t(cz) * ncell.y() * ncell.x()];
    L.sorted.resize(np);
    for (std::size_t i = 0; i < np; ++i) L.sorted[start[key[i]]++] = splats[i];
}

Layout<Splat> build_layout(const ParticleSet& particles, Real default_radius,
                           const FieldParams& params, float fill) {
    check_params(params);
    const Radii radius(particles, default_radius);
    Layout<Splat> L;
    const Real h = params.voxel_size;
    const std::size_t np = particles.size();
    if (np == 0) {
        L.grid = ScalarGrid<float>(Vec3i(2, 2, 2), Vec3::Zero(), h, fill);
        L.layer_start.assign(2, 0);
        return L;
    }
    const Aabb bounds = particle_bounds(particles);
    Real max_radius = 0;
    for (std::size_t i = 0; i < np; ++i) max_radius = std::max(max_radius, radius[i]);
    const Real max_support = params.kernel_scale * max_radius;
    L.grid = padded_grid(bounds, max_support, h, fill);
    std::vector<Splat> splats(np);
    parallel_for_ranges(0, np, [&](std::size_t b, std::size_t e) {
        for (std::size_t i = b; i < e; ++i) {
            const Vec3 g = (particles.position[i] - L.grid.origin()) / h;
            const Real r = radius[i];
            splats[i] = {float(g.x()), float(g.y()), float(g.z()),
                         float(params.kernel_scale * r / h), float(r)};
        }
    });
    sort_splats(L, splats, int(std::ceil(max_support / h)));
    return L;
}

/// Calls body(z0, z1, first, last) for each slab of voxel layers [z0, z1), in parallel, with
/// the sorted particles that can reach it.
template <class S, class Body>
void for_each_slab(const Layout<S>& L, Body&& body) {
    const int nz = L.grid.dims().z();
    const int ncz = int(L.layer_start.size()) - 1;
    const int cells_per_slab = std::max(1, kSlabVoxels / L.cell);
    const int nslabs = (ncz + cells_per_slab - 1) / cells_per_slab;
    parallel_for(
        0, std::size_t(nslabs),
        [&](std::size_t s) {
            const int cz0 = int(s) * cells_per_slab;
            const int cz1 = std::min(cz0 + cells_per_slab, ncz);
            const int z0 = std::min(cz0 * L.cell, nz), z1 = std::min(cz1 * L.cell, nz);
            if (z0 >= z1) return;
            const std::size_t first = L.layer_start[std::max(cz0 - 1, 0)];
            const std::size_t last = L.layer_start[std::min(cz1 + 1, ncz)];
            body(z0, z1, L.sorted.data() + first, L.sorted.data() + last);
        },
        1);
}

/// Calls f(offset, w, dx, dy, dz) for every node of layers [z0, z1) inside the support of
/// `s`, offset counted from node (0, 0, z0), w = (1 - d^2 / R^2)^3, (dx, dy, dz) = particle
/// minus node in voxels.
template <class F>
inline void splat_kernel(const Splat& s, int z0, int z1, const Vec3i& n, F&& f) {
    const float R = s.support, R2 = R * R, inv_R2 = 1.f / R2;
    const int xa = std::max(int(std::ceil(s.x - R)), 0), xb = std::min(int(s.x + R), n.x() - 1);
    const int ya = std::max(int(std::ceil(s.y - R)), 0), yb = std::min(int(s.y + R), n.y() - 1);
    const int za = std::max(int(std::ceil(s.z - R)), z0), zb = std::min(int(s.z + R), z1 - 1);
    for (int z = za; z <= zb; ++z) {
        const float dz = s.z - z, dz2 = dz * dz;
        for (int y = ya; y <= yb; ++y) {
            const float dy = s.y - y, dyz2 = dz2 + dy * dy;
            if (dyz2 >= R2) continue;
            const std::size_t row = (std::size_t(z - z0) * n.y() + y) * n.x();
            const float half = std::sqrt(R2 - dyz2);
            const int xlo = std::max(int(std::ceil(s.x - half)), xa);
            const int xhi = std::min(int(s.x + half), xb);
            for (int x = xlo; x <= xhi; ++x) {
                const float dx = s.x - x, d2 = dyz2 + dx * dx;
                if (d2 < R2) {
                    const float q = 1.f - d2 * inv_R2;
                    f(row + x, q * q * q, dx, dy, dz);
                }
            }
        }
    }
}

/// Explicit Laplacian smoothing with zero-flux boundaries: f += 1/2 (mean of 6 neighbours - f).
void smooth(ScalarGrid<float>& grid, int passes) {
    if (passes <= 0) return;
    const Vec3i n = grid.dims();
    std::vector<float> out(grid.size());
    for (int pass = 0; pass < passes; ++pass) {
        const float* in = grid.data();
        parallel_for(
            0, std::size_t(n.z()),
            [&](std::size_t zs) {
                const int z = int(zs);
                const std::size_t sx = 1, sy = n.x(), sz = std::size_t(n.x()) * n.y();
                for (int y = 0; y < n.y(); ++y)
                    for (int x = 0; x < n.x(); ++x) {
                        const std::size_t i = grid.index(x, y, z);
                        const float c = in[i];
                        float sum = (x > 0 ? in[i - sx] : c) + (x + 1 < n.x() ? in[i + sx] : c) +
                                    (y > 0 ? in[i - sy] : c) + (y + 1 < n.y() ? in[i + sy] : c) +
                                    (z > 0 ? in[i - sz] : c) + (z + 1 < n.z() ? in[i + sz] : c);
                        out[i] = c + 0.5f * (sum / 6.f - c);
                    }
            },
            1);
        grid.values().swap(out);
    }
}

}  // namespace

std::vector<Real> particle_radii(const ParticleSet& particles, Real default_radius) {
    std::vector<Real> r;
    if (particles.has_scalar("radius")) {
        r = particles.scalar("radius");
        for (std::size_t i = 0; i < r.size(); ++i)
            if (!(r[i] > 0) || !std::isfinite(r[i]))
                throw Error("particle field: particle " + std::to_string(i) + " has radius " +
                            std::to_string(r[i]) + " m; radii must be positive");
    } else {
        if (!(default_radius > 0) || !std::isfinite(default_radius))
            throw ConfigError("particle field: particle radius " + std::to_string(default_radius) +
                              " m must be positive");
        r.assign(particles.size(), default_radius);
    }
    return r;
}

ParticleField metaball_field(const ParticleSet& particles, Real default_radius,
                             const FieldParams& params) {
    Layout<Splat> L = build_layout(particles, default_radius, params, 0.f);
    const Vec3i n = L.grid.dims();
    float* data = L.grid.data();
    for_each_slab(L, [&](int z0, int z1, const Splat* first, const Splat* last) {
        float* slab = data + L.grid.index(0, 0, z0);
        for (const Splat* s = first; s != last; ++s)
            splat_kernel(*s, z0, z1, n,
                         [&](std::size_t i, float w, float, float, float) { slab[i] += w; });
    });
    const double q = 1 - (params.iso / params.kernel_scale) * (params.iso / params.kernel_scale);
    return {std::move(L.grid), float(q * q * q), {}};
}

ParticleField zhu_bridson_field(const ParticleSet& particles, Real default_radius,
                                const FieldParams& params) {
    Layout<Splat> L = build_layout(particles, default_radius, params, 0.f);
    const float iso = float(params.iso);
    // Outside every support: the value an isolated particle of the largest radius has at the
    // edge of its support (negative, since iso < kernel_scale).
    float max_radius = 0;
    for (const Splat& s : L.sorted) max_radius = std::max(max_radius, s.radius);
    const float outside = max_radius > 0 ? float(params.iso - params.kernel_scale) * max_radius
                                         : -float(params.voxel_size);
    const Vec3i n = L.grid.dims();
    const float h = float(params.voxel_size);
    float* data = L.grid.data();
    struct Acc {
        float w, x, y, z, r;
    };
    // One accumulator buffer per thread, reused across slabs (reset for each slab, so the
    // result does not depend on which thread runs which slab).
    tbb::enumerable_thread_specific<std::vector<Acc>> buffers;
    for_each_slab(L, [&](int z0, int z1, const Splat* first, const Splat* last) {
        const std::size_t count = std::size_t(z1 - z0) * n.y() * n.x();
        std::vector<Acc>& acc = buffers.local();
        acc.assign(count, Acc{0, 0, 0, 0, 0});
        for (const Splat* s = first; s != last; ++s) {
            const float r = s->radius;
            splat_kernel(*s, z0, z1, n, [&](std::size_t i, float w, float dx, float dy, float dz) {
                Acc& a = acc[i];
                a.w += w;
                a.x += w * dx;  // offsets from the node keep float precision
                a.y += w * dy;
                a.z += w * dz;
                a.r += w * r;
            });
        }
        float* slab = data + L.grid.index(0, 0, z0);
        for (std::size_t i = 0; i < count; ++i) {
            const Acc& a = acc[i];
            if (a.w > 0) {
                const float inv = 1.f / a.w;
                const float dist = h * std::sqrt((a.x * a.x + a.y * a.y + a.z * a.z)) * inv;
                slab[i] = iso * a.r * inv - dist;
            } else {
                slab[i] = outside;
            }
        }
    });
    smooth(L.grid, params.smoothing_passes);
    return {std::move(L.grid), 0.f, {}};
}

namespace {

/// A particle's kernel: an ellipsoid about its (smoothed) centre, whose unit ball is the
/// support.
struct Anisotropy {
    Vec3 centre;
    Eigen::Matrix3d axes;  ///< columns: unit axes of the ellipsoid
    Eigen::Vector3d half;  ///< the ellipsoid's half-lengths along them [m]
};

/// Weighted moments of a particle's neighbours' offsets, summed batch by batch in scalars
/// (this loop is the method's cost).
struct Moments {
    double w = 0, mx = 0, my = 0, mz = 0, xx = 0, yy = 0, zz = 0, xy = 0, xz = 0, yz = 0;
    std::uint32_t count = 0;

    void add(const Vec3* sorted, const Vec3& x, const std::uint32_t* slot, const Real* dist2,
             std::uint32_t n, double inv_reach2) {
        for (std::uint32_t k = 0; k < n; ++k) {
            const double q2 = double(dist2[k]) * inv_reach2;
            const double wk = 1 - q2 * std::sqrt(q2);
            const Vec3 d = sorted[slot[k]] - x;
            const double dx = d.x(), dy = d.y(), dz = d.z();
            w += wk;
            mx += wk * dx, my += wk * dy, mz += wk * dz;
            xx += wk * dx * dx, yy += wk * dy * dy, zz += wk * dz * dz;
            xy += wk * dx * dy, xz += wk * dx * dz, yz += wk * dy * dz;
        }
        count += n;
    }
};

/// Yu & Turk 2013 (§4, eq. 6-7; §5, eq. 11-15) for the particle at x, from the moments of
/// its neighbours within the reach (itself included): the smoothed
/// centre x_i + lambda * (weighted mean of d_j), and the world-from-unit map M of its kernel,
/// whose unit ball is the support. Weights w = 1 - (|d| / reach)^3. The covariance's
/// eigenvalues, clamped to at least 1/max_stretch of the largest, set the axes' lengths as in
/// Yu & Turk's G = R diag(1/sigma) R^T, here normalised to the isotropic support's volume (so
/// a neighbourhood of any shape keeps the isotropic kernel's mass, and the iso level keeps its
/// meaning). Particles with fewer than min_neighbours neighbours blend to the isotropic kernel
/// on the particle itself (at half of them fully), so the kernel does not jump as a neighbour
/// comes or goes, and a few scattered drops are not pulled together.
Anisotropy anisotropy(const Vec3& x, const Moments& m, Real support, const FieldParams& p) {
    const double wsum = m.w;
    const std::uint32_t count = m.count;
    Eigen::Vector3d mean(m.mx, m.my, m.mz);
    Eigen::Matrix3d second;
    second << m.xx, m.xy, m.xz, m.xy, m.yy, m.yz, m.xz, m.yz, m.zz;
    mean /= wsum;
    const Eigen::Matrix3d cov = second / wsum - mean * mean.transpose();
    const double neighbours = double(count) - 1;  // without the particle itself
    const double blend = std::clamp(2 * neighbours / p.min_neighbours - 1, 0.0, 1.0);
    Anisotropy a{x + Real(blend * p.centre_smoothing) * mean.cast<Real>(),
                 Eigen::Matrix3d::Identity(), Eigen::Vector3d::Constant(support)};
    if (blend <= 0) return a;
    Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eig;
    eig.computeDirect(cov);
    const Eigen::Vector3d ev = eig.eigenvalues();  // ascending
    if (!(ev[2] > 0)) return a;
    const Eigen::Vector3d sigma = ev.cwiseMax(ev[2] / p.max_stretch);
    const double mean_sigma = std::cbrt(sigma.prod());
    a.axes = eig.eigenvectors();
    for (int k = 0; k < 3; ++k) a.half[k] = support * std::pow(sigma[k] / mean_sigma, blend);
    return a;
}

/// Which particles lie deep inside the liquid: every cell of reach/2 within two cells of
/// theirs (so everything within `reach` of them) holds at least 3/4 of the particles a full
/// cell of particles 2 r_mean apart would. Their neighbourhood is round and full, so their
/// kernel is the round one on the particle itself, and the field there lies far above iso:
/// they skip the neighbour query, the method's cost (most of a tank's particles are deep).
std::vector<std::uint8_t> deep_inside(const ParticleSet& particles, const Aabb& bounds, Real reach,
                                      Real mean_radius) {
    const Real cell = reach / 2;
    const Vec3i dims = ((bounds.size() / cell).array().floor().cast<int>() + 1).matrix();
    auto cell_of = [&](const Vec3& p) {
        return ((p - bounds.min) / cell)
            .array()
            .floor()
            .cast<int>()
            .matrix()
            .cwiseMin(dims - Vec3i::Ones());
    };
    auto index = [&](const Vec3i& c) {
        return (std::size_t(c.z()) * dims.y() + c.y()) * dims.x() + c.x();
    };
    const std::size_t ncells = std::size_t(dims.x()) * dims.y() * dims.z();
    std::vector<std::uint8_t> deep(particles.size(), 0);
    if (ncells > 64 * particles.size() + 1024) return deep;  // sparse spray: none is deep
    std::vector<std::uint32_t> count(ncells, 0);
    for (const Vec3& p : particles.position) ++count[index(cell_of(p))];
    const double full = 0.75 * std::pow(double(cell) / (2 * mean_radius), 3);
    std::vector<std::uint8_t> ok(ncells), next(ncells);
    for (std::size_t c = 0; c < ncells; ++c) ok[c] = count[c] >= full;
    // Erosion by the 5^3 block, one axis at a time; cells beyond the bounds are not full.
    for (int axis = 0; axis < 3; ++axis) {
        for (int z = 0; z < dims.z(); ++z)
            for (int y = 0; y < dims.y(); ++y)
                for (int x = 0; x < dims.x(); ++x) {
                    const Vec3i c(x, y, z);
                    std::uint8_t all = 1;
                    for (int d = -2; d <= 2 && all; ++d) {
                        Vec3i q = c;
                        q[axis] += d;
                        all = q[axis] >= 0 && q[axis] < dims[axis] && ok[index(q)];
                    }
                    next[index(c)] = all;
                }
        ok.swap(next);
    }
    parallel_for_ranges(0, particles.size(), [&](std::size_t b, std::size_t e) {
        for (std::size_t i = b; i < e; ++i) deep[i] = ok[index(cell_of(particles.position[i]))];
    });
    return deep;
}

/// Calls f(offset, q) for every node of layers [z0, z1) inside ellipsoid `s`, offset counted
/// from node (0, 0, z0), q = d^T Q d < 1 with d = node - centre in voxels.
template <class F>
inline void splat_ellipsoid(const EllipsoidSplat& s, int z0, int z1, const Vec3i& n, F&& f) {
    const int ya = std::max(int(std::ceil(s.y - s.ey)), 0),
              yb = std::min(int(std::floor(s.y + s.ey)), n.y() - 1);
    const int za = std::max(int(std::ceil(s.z - s.ez)), z0),
              zb = std::min(int(std::floor(s.z + s.ez)), z1 - 1);
    const float inv_qxx = 1.f / s.qxx;
    for (int z = za; z <= zb; ++z) {
        const float dz = float(z) - s.z;
        for (int y = ya; y <= yb; ++y) {
            const float dy = float(y) - s.y;
            // q(dx) = qxx dx^2 + 2 b dx + c < 1 between the roots.
            const float b = s.qxy * dy + s.qxz * dz;
            const float c = s.qyy * dy * dy + 2 * s.qyz * dy * dz + s.qzz * dz * dz;
            const float disc = b * b - s.qxx * (c - 1);
            if (disc <= 0) continue;
            const float root = std::sqrt(disc);
            const int xlo = std::max(int(std::ceil(s.x + (-b - root) * inv_qxx)), 0);
            const int xhi = std::min(int(std::floor(s.x + (-b + root) * inv_qxx)), n.x() - 1);
            const std::size_t row = (std::size_t(z - z0) * n.y() + y) * n.x();
            for (int x = xlo; x <= xhi; ++x) {
                const float dx = float(x) - s.x;
                const float q = (s.qxx * dx + 2 * b) * dx + c;
                if (q < 1) f(row + x, q);
            }
        }
    }
}

}  // namespace

ParticleField anisotropic_field(const ParticleSet& particles, Real default_radius,
                                const FieldParams& params) {
    check_params(params);
    if (!(params.anisotropy_scale > 0) || !(params.max_stretch >= 1) ||
        !(params.centre_smoothing >= 0 && params.centre_smoothing <= 1) ||
        !(params.min_neighbours >= 1))
        throw ConfigError(
            "particle field: anisotropy_scale must be > 0, max_stretch >= 1, "
            "centre_smoothing in [0, 1] and min_neighbours >= 1");
    const Radii radius(particles, default_radius);
    const Real h = params.voxel_size;
    const double q_iso = (params.iso / params.kernel_scale) * (params.iso / params.kernel_scale);
    const float iso = float((1 - q_iso) * (1 - q_iso) * (1 - q_iso));
    const std::size_t np = particles.size();
    Layout<EllipsoidSplat> L;
    if (np == 0) {
        L.grid = ScalarGrid<float>(Vec3i(2, 2, 2), Vec3::Zero(), h, 0.f);
        return {std::move(L.grid), iso, {}};
    }
    const Aabb bounds = particle_bounds(particles);
    Real max_radius = 0;
    double radius_sum = 0;
    for (std::size_t i = 0; i < np; ++i)
        max_radius = std::max(max_radius, radius[i]), radius_sum += radius[i];
    const Real reach = params.anisotropy_scale * max_radius;

    // Each particle's kernel from its neighbourhood (in the neighbour grid's sorted order).
    const std::vector<std::uint8_t> deep =
        deep_inside(particles, bounds, reach, Real(radius_sum / double(np)));
    NeighborGrid neighbours;
    neighbours.build(particles.position, reach / 2);  // 125 cells: 42 % fewer candidates
    const std::vector<Vec3>& sorted = neighbours.points_sorted();
    std::vector<Anisotropy> kernels(np);
    const double inv_reach2 = 1.0 / (double(reach) * reach);
    parallel_for_ranges(0, np, [&](std::size_t b, std::size_t e) {
        for (std::size_t s = b; s < e; ++s) {
            const std::size_t i = neighbours.sorted()[s];
            const Real support = params.kernel_scale * radius[i];
            if (deep[i]) {
                kernels[s] = {sorted[s], Eigen::Matrix3d::Identity(),
                              Eigen::Vector3d::Constant(support)};
                continue;
            }
            Moments m;
            neighbours.for_each_neighbor_batch(
                sorted[s], reach, [&](const std::uint32_t* slot, const Real* d2, std::uint32_t n) {
                    m.add(sorted.data(), sorted[s], slot, d2, n, inv_reach2);
                });
            kernels[s] = anisotropy(sorted[s], m, support, params);
        }
    });

    // Kernels in grid units: the quadratic form Q = A^T A h^2 with A = M^-1 (M = axes diag(half)),
    // and the bounding box half-extents sqrt((M M^T)_aa) (the bound of a transformed sphere).
    auto extent = [](const Anisotropy& k) -> Eigen::Vector3d {
        const Eigen::Matrix3d M = k.axes * k.half.asDiagonal();
        return (M * M.transpose()).diagonal().cwiseSqrt();
    };
    struct Reach {
        Aabb box;
        Real extent = 0;
    };
    tbb::enumerable_thread_specific<Reach> reaches;
    parallel_for_ranges(0, np, [&](std::size_t b, std::size_t e) {
        Reach& r = reaches.local();
        for (std::size_t s = b; s < e; ++s) {
            r.box.extend(kernels[s].centre);
            r.extent = std::max(r.extent, Real(extent(kernels[s]).maxCoeff()));
        }
    });
    Aabb reach_of_kernels = bounds;  // the drop-out flood fill starts from the particles
    Real max_extent = 0;
    for (const Reach& r : reaches) {
        reach_of_kernels.extend(r.box);
        max_extent = std::max(max_extent, r.extent);
    }
    L.grid = padded_grid(reach_of_kernels, max_extent, h, 0.f);
    std::vector<EllipsoidSplat> splats(np);
    std::vector<Vec3> centres(np);
    parallel_for_ranges(0, np, [&](std::size_t b, std::size_t e) {
        for (std::size_t s = b; s < e; ++s) {
            const Anisotropy& k = kernels[s];
            const Vec3 g = (k.centre - L.grid.origin()) / h;
            const Eigen::Matrix3d Q =
                k.axes * (k.half / h).cwiseInverse().cwiseAbs2().asDiagonal() * k.axes.transpose();
            const Eigen::Vector3d ext = extent(k) / h;
            splats[s] = {float(g.x()),   float(g.y()),   float(g.z()),   float(Q(0, 0)),
                         float(Q(1, 1)), float(Q(2, 2)), float(Q(0, 1)), float(Q(0, 2)),
                         float(Q(1, 2)), float(ext[0]),  float(ext[1]),  float(ext[2])};
            centres[neighbours.sorted()[s]] = k.centre;
        }
    });
    kernels = {};
    sort_splats(L, splats, int(std::ceil(max_extent / h)));
    splats = {};

    const Vec3i n = L.grid.dims();
    float* data = L.grid.data();
    for_each_slab(L, [&](int z0, int z1, const EllipsoidSplat* first, const EllipsoidSplat* last) {
        float* slab = data + L.grid.index(0, 0, z0);
        for (const EllipsoidSplat* s = first; s != last; ++s)
            splat_ellipsoid(*s, z0, z1, n, [&](std::size_t i, float q) {
                const float w = 1.f - q;
                slab[i] += w * w * w;
            });
    });
    return {std::move(L.grid), iso, std::move(centres)};
}

ParticleField marker_count_field(const ParticleSet& particles, Real default_radius,
                                 const FieldParams& params) {
    const Real h = params.voxel_size;
    if (!(h > 0)) throw ConfigError("marker field: voxel size must be positive");
    const std::vector<Real> radii = particle_radii(particles, default_radius);
    double mean_radius = 0;
    for (Real r : radii) mean_radius += r;
    mean_radius /= double(std::max<std::size_t>(radii.size(), 1));
    for (const auto& x : particles.position)
        if (!x.allFinite()) throw NumericalError("marker field: a marker position is not finite");

    // Nodes reach two voxels plus the smoothing's spread beyond the markers, so the
    // boundary stays outside.
    const int pad = 2 + params.smoothing_passes;
    const Aabb b = particles.bounds();
    const Vec3 origin = b.min.array() - pad * h;
    const Vec3i dims = ((b.size() / h).array().ceil().cast<int>() + 2 * pad + 1).matrix();
    ScalarGrid<float> grid(dims, origin, h, 0.f);

    // Integer counts: the atomic adds make the result independent of the order.
    std::vector<int> counts(grid.size(), 0);
    parallel_for(
        0, particles.size(),
        [&](std::size_t i) {
            const Vec3 g = (particles.position[i] - origin) / h;
            const std::size_t node = grid.index(int(std::lround(g.x())), int(std::lround(g.y())),
                                                int(std::lround(g.z())));
            std::atomic_ref<int>(counts[node]).fetch_add(1, std::memory_order_relaxed);
        },
        4096);
    const double full = std::pow(double(h) / (2 * mean_radius), 3);  // markers in a full voxel
    parallel_for(
        0, counts.size(), [&](std::size_t i) { grid.data()[i] = float(counts[i] / full); },
        1 << 16);
    smooth(grid, params.smoothing_passes);
    return {std::move(grid), 0.5f, {}};
}

}  // namespace tide::surfacing
