#include "surfacing/particle_field.h"

#include <tbb/enumerable_thread_specific.h>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstdint>
#include <limits>
#include <string>

#include "core/error.h"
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

/// The grid and the particles sorted by cell (z-major), with the start of each cell layer.
struct Layout {
    ScalarGrid<float> grid;
    std::vector<Splat> sorted;
    std::vector<std::uint32_t> layer_start;  ///< cell layer cz: sorted[layer_start[cz] ..)
    int cell = 1;                            ///< cell edge in voxels, >= every support
    Real max_radius = 0;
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

Layout build_layout(const ParticleSet& particles, Real default_radius, const FieldParams& params,
                    float fill) {
    check_params(params);
    const std::size_t np = particles.size();
    if (np >= std::size_t(std::numeric_limits<std::uint32_t>::max()))
        throw Error("particle field: " + std::to_string(np) + " particles exceed 32-bit indices");
    // Radii are read in place (no copy): the "radius" attribute, else the default.
    const bool per_particle = particles.has_scalar("radius");
    if (per_particle) {
        particle_radii(particles, default_radius);  // validates
    } else if (!(default_radius > 0) || !std::isfinite(default_radius)) {
        throw ConfigError("particle field: particle radius " + std::to_string(default_radius) +
                          " m must be positive");
    }
    const std::vector<Real>* radius_attr = per_particle ? &particles.scalar("radius") : nullptr;
    auto radius = [&](std::size_t i) { return radius_attr ? (*radius_attr)[i] : default_radius; };

    Layout L;
    const Real h = params.voxel_size;
    if (np == 0) {
        L.grid = ScalarGrid<float>(Vec3i(2, 2, 2), Vec3::Zero(), h, fill);
        L.layer_start.assign(2, 0);
        return L;
    }

    Aabb bounds;
    for (std::size_t i = 0; i < np; ++i) {
        const Vec3& p = particles.position[i];
        if (!p.allFinite())
            throw NumericalError("particle field: particle " + std::to_string(i) +
                                 " has a non-finite position");
        bounds.extend(p);
        L.max_radius = std::max(L.max_radius, radius(i));
    }
    const Real max_support = params.kernel_scale * L.max_radius;
    // Pad by the support plus two voxels so that the boundary nodes are outside.
    const Real pad = max_support + 2 * h;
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
    L.grid = ScalarGrid<float>(dims, origin, h, fill);

    // Counting sort by cell, z-major: stable, hence deterministic.
    L.cell = std::max(1, int(std::ceil(max_support / h)));
    const Vec3i ncell = dims / L.cell + Vec3i::Ones();
    const std::size_t ncells = std::size_t(ncell.x()) * ncell.y() * ncell.z();
    std::vector<std::uint32_t> key(np);
    parallel_for_ranges(0, np, [&](std::size_t b, std::size_t e) {
        for (std::size_t i = b; i < e; ++i) {
            const Vec3 g = (particles.position[i] - origin) / (h * L.cell);
            Vec3i c = g.array().floor().cast<int>().matrix();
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
    for (std::size_t i = 0; i < np; ++i) {
        const Vec3 g = (particles.position[i] - origin) / h;
        const Real r = radius(i);
        L.sorted[start[key[i]]++] = {float(g.x()), float(g.y()), float(g.z()),
                                     float(params.kernel_scale * r / h), float(r)};
    }
    return L;
}

/// Calls body(z0, z1, first, last) for each slab of voxel layers [z0, z1), in parallel, with
/// the sorted particles that can reach it.
template <class Body>
void for_each_slab(const Layout& L, Body&& body) {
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
    Layout L = build_layout(particles, default_radius, params, 0.f);
    const Vec3i n = L.grid.dims();
    float* data = L.grid.data();
    for_each_slab(L, [&](int z0, int z1, const Splat* first, const Splat* last) {
        float* slab = data + L.grid.index(0, 0, z0);
        for (const Splat* s = first; s != last; ++s)
            splat_kernel(*s, z0, z1, n,
                         [&](std::size_t i, float w, float, float, float) { slab[i] += w; });
    });
    const double q = 1 - (params.iso / params.kernel_scale) * (params.iso / params.kernel_scale);
    return {std::move(L.grid), float(q * q * q)};
}

ParticleField zhu_bridson_field(const ParticleSet& particles, Real default_radius,
                                const FieldParams& params) {
    Layout L = build_layout(particles, default_radius, params, 0.f);
    const float iso = float(params.iso);
    // Outside every support: the value an isolated particle of the largest radius has at the
    // edge of its support (negative, since iso < kernel_scale).
    const float outside = L.max_radius > 0
                              ? float((params.iso - params.kernel_scale) * L.max_radius)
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
    return {std::move(L.grid), 0.f};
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
    return {std::move(grid), 0.5f};
}

}  // namespace tide::surfacing
