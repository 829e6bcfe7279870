#include "surfacing/surfacer.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include "core/error.h"
#include "core/neighbors.h"
#include "core/parallel.h"
#include "surfacing/marching_cubes.h"
#include "surfacing/mesh_smoothing.h"
#include "surfacing/particle_field.h"

namespace tide::surfacing {

std::vector<std::string> surfacer_names() {
    return {"metaball", "zhu_bridson2005", "marker_field", "yu_turk2013"};
}

SurfaceParams read_surface_params(JsonReader& block) {
    SurfaceParams p;
    std::vector<std::string> methods = surfacer_names();
    methods.push_back("implicit_kim2000");  // not meshed: the renderer ray traces it
    block.read_choice(
        "method", p.method, methods,
        "surface reconstruction: metaball = sum of (1 - r^2/R^2)^3 kernels "
        "(Blinn 1982); zhu_bridson2005 = averaged-centre level set, smoothed "
        "(Zhu & Bridson 2005); marker_field = smoothed marker count per voxel "
        "(Genevaux et al. 2003); yu_turk2013 = metaball sum of anisotropic kernels "
        "on smoothed centres (Yu & Turk 2013); implicit_kim2000 = Kim 2000's implicit layer, "
        "ray traced at render time (no mesh)");
    block.read("voxel_size", p.voxel_size, Range::non_negative(),
               "marching-cubes voxel edge [m]; 0 = the mean particle radius (marker_field: "
               "the marker spacing, twice the radius)");
    block.read("kernel_scale", p.kernel_scale, Range{1, 10, true},
               "kernel support R as a multiple of the particle radius [-]");
    block.read("iso", p.iso, Range::positive(),
               "surface radius of an isolated particle as a multiple of its radius [-]; "
               "must be < kernel_scale");
    block.read("clip_depth_voxels", p.clip_depth_voxels, Range::closed(-1, 10),
               "liquid deeper than this inside an obstacle or outside the domain is cut away "
               "[voxels]; < 0 keeps it");
    block.read("smoothing_passes", p.smoothing_passes, Range::closed(0, 100),
               "Laplacian smoothing passes of the zhu_bridson2005 and marker_field fields [-]; "
               "each moves a "
               "surface of curvature radius rho in by voxel^2/(6 rho)");
    block.read("mesh_smoothing", p.mesh_smoothing, Range::closed(0, 200),
               "smoothing iterations of the mesh, each body's volume kept [-]");
    block.read_choice("mesh_smoothing_filter", p.mesh_smoothing_filter, {"taubin", "laplacian"},
                      "taubin = lambda|mu filter (Taubin 1995), removes bumps a few edges wide "
                      "and keeps the shape; laplacian = diffusion, flattens longer bumps too "
                      "and rounds crests");
    block.read("keep_volume", p.keep_volume,
               "a body of liquid touching no solid is resized along its normals to its "
               "particles' volume, sum of (2 r)^3");
    if (p.method == "yu_turk2013") {
        block.read("anisotropy_scale", p.anisotropy_scale, Range{1, 20, true},
                   "yu_turk2013: neighbourhood radius that shapes each kernel [particle radii]");
        block.read("max_stretch", p.max_stretch, Range::closed(1, 100),
                   "yu_turk2013: largest ratio of a kernel's covariance eigenvalues, k_r [-]");
        block.read("centre_smoothing", p.centre_smoothing, Range::closed(0, 1),
                   "yu_turk2013: kernel centre moves this far to its neighbours' mean, "
                   "lambda [-]");
        block.read("min_neighbours", p.min_neighbours, Range::closed(1, 1000),
                   "yu_turk2013: fewer neighbours blend to a round kernel, N_eps [-]");
    }
    if (p.method == "implicit_kim2000") {
        ImplicitParams& q = p.implicit;
        block.read("thickness_scale", q.thickness_scale, Range::positive(),
                   "implicit: layer thickness e, skeleton to rest surface [particle radii]");
        block.read("scope_scale", q.scope_scale, Range::positive(),
                   "implicit: field support R [particle radii]; > thickness_scale");
        block.read("stiffness", q.stiffness, Range::non_negative(),
                   "implicit: field slope k at the rest surface [1/m]; 0 = 2 / (R - e)");
        block.read("nonlinear", q.nonlinear, Range::non_negative(),
                   "implicit: quadratic stiffness term a_nl inside the layer [1/m^2]");
        block.read("bulge_width_scale", q.bulge_width_scale, Range::closed(0, 4),
                   "implicit: width w of the bulge beside obstacles [particle radii]; 0 = none");
        block.read("attenuation", q.attenuation, Range::closed(0, 2),
                   "implicit: bulge peak over the deepest compression [-]");
        if (!(q.thickness_scale < q.scope_scale))
            block.fail("scope_scale", "must exceed thickness_scale");
        FieldProfile f{q.thickness_scale, q.scope_scale, q.stiffness, q.nonlinear, 1};
        if (q.stiffness > 0 && !f.admissible())
            block.fail("stiffness", "k (R - e) must be at most 3 (a field that rises again)");
    }
    if (!(p.iso < p.kernel_scale))
        block.fail("iso", "value " + std::to_string(p.iso) + " must be < kernel_scale (" +
                              std::to_string(p.kernel_scale) + ")");
    return p;
}

namespace {

/// v <- min(v, iso + a (d + depth) / h): the field is unchanged away from solids and falls
/// below iso where the solid distance d < -depth, with a linear ramp one voxel wide so that
/// marching cubes puts the cut face at d = -depth (a flat face, not a staircase).
/// The distance is 1-Lipschitz, so one query at the centre of a block of kBlock^3 voxels
/// shows when the whole block is more than a voxel away from every solid and unchanged:
/// most of the grid then costs a 64th of a query per voxel (mesh obstacles are slow to query).
/// Returns which nodes lie within a voxel of a solid (1) or not (0).
std::vector<std::uint8_t> clip_field(ParticleField& field, const SolidDistance& solids,
                                     Real depth_voxels) {
    constexpr int kBlock = 4;
    ScalarGrid<float>& g = field.grid;
    const Vec3i n = g.dims();
    const Real h = g.spacing();
    float top = field.iso;
    for (std::size_t i = 0; i < g.size(); ++i) top = std::max(top, g.data()[i]);
    const float a = std::max(top - field.iso, 1e-6f);
    const Real reach = Real(0.5 * std::sqrt(3.0)) * (kBlock - 1) * h;  // centre to corner voxel
    const int blocks_z = (n.z() + kBlock - 1) / kBlock;
    std::vector<std::uint8_t> near(g.size(), 0);
    parallel_for(
        0, std::size_t(blocks_z),
        [&](std::size_t bk) {
            const int k0 = int(bk) * kBlock, k1 = std::min(n.z(), k0 + kBlock);
            for (int j0 = 0; j0 < n.y(); j0 += kBlock)
                for (int i0 = 0; i0 < n.x(); i0 += kBlock) {
                    const int j1 = std::min(n.y(), j0 + kBlock), i1 = std::min(n.x(), i0 + kBlock);
                    const Vec3 centre =
                        Real(0.5) * (g.position(i0, j0, k0) + g.position(i1 - 1, j1 - 1, k1 - 1));
                    if (solids(centre) - reach > h) continue;
                    for (int k = k0; k < k1; ++k)
                        for (int j = j0; j < j1; ++j)
                            for (int i = i0; i < i1; ++i) {
                                const Real d = solids(g.position(i, j, k));
                                if (d > h) continue;
                                near[g.index(i, j, k)] = 1;
                                float& v = g(i, j, k);
                                v = std::min(v, field.iso + a * float((d + depth_voxels * h) / h));
                            }
                }
        },
        1);
    return near;
}

/// Labels `id` on every inside (> iso) node 6-connected to the nodes on `stack` (labelled
/// already), emptying it.
void flood_inside(const ParticleField& field, std::vector<int>& label, int id,
                  std::vector<std::size_t>& stack) {
    const ScalarGrid<float>& g = field.grid;
    const Vec3i n = g.dims();
    while (!stack.empty()) {
        const std::size_t c = stack.back();
        stack.pop_back();
        const int i = int(c % std::size_t(n.x())),
                  j = int(c / std::size_t(n.x()) % std::size_t(n.y())),
                  k = int(c / (std::size_t(n.x()) * std::size_t(n.y())));
        const int next[6][3] = {{i - 1, j, k}, {i + 1, j, k}, {i, j - 1, k},
                                {i, j + 1, k}, {i, j, k - 1}, {i, j, k + 1}};
        for (const auto& q : next) {
            if (!g.in_bounds(q[0], q[1], q[2])) continue;
            const std::size_t d = g.index(q[0], q[1], q[2]);
            if (label[d] >= 0 || g.data()[d] <= field.iso) continue;
            label[d] = id;
            stack.push_back(d);
        }
    }
}

/// Removes the parts of the liquid that hold no particle: what kernels reaching through a
/// wall left on its far side, now cut off from the body by clip_field. A 6-connected flood
/// fill of the inside (> iso) from the grid points nearest each particle.
void drop_empty_components(ParticleField& field, const ParticleSet& particles) {
    ScalarGrid<float>& g = field.grid;
    std::vector<int> reached(g.size(), -1);
    std::vector<std::size_t> stack;
    for (const Vec3& p : particles.position) {
        const Vec3i c = ((p - g.origin()) / g.spacing()).array().round().cast<int>();
        if (!g.in_bounds(c.x(), c.y(), c.z())) continue;
        const std::size_t node = g.index(c.x(), c.y(), c.z());
        if (reached[node] < 0 && g.data()[node] > field.iso)
            reached[node] = 0, stack.push_back(node);
    }
    flood_inside(field, reached, 0, stack);
    // Unreached inside points drop to just below iso: their faces vanish, their neighbours'
    // crossings stay near where they were.
    for (std::size_t c = 0; c < g.size(); ++c)
        if (reached[c] < 0 && g.data()[c] > field.iso)
            g.data()[c] = field.iso - 1e-3f * std::abs(field.iso) - 1e-6f;
}

/// 6-connected regions of the inside (> iso), numbered 0.. in grid order; -1 outside.
int inside_regions(const ParticleField& field, std::vector<int>& label) {
    const ScalarGrid<float>& g = field.grid;
    label.assign(g.size(), -1);
    int count = 0;
    std::vector<std::size_t> stack;
    for (std::size_t seed = 0; seed < g.size(); ++seed) {
        if (label[seed] >= 0 || g.data()[seed] <= field.iso) continue;
        label[seed] = count;
        stack.push_back(seed);
        flood_inside(field, label, count++, stack);
    }
    return count;
}

/// The inside node nearest to p among the 27 around it that holds the largest value, or -1.
long inside_node_near(const ParticleField& field, const Vec3& p) {
    const ScalarGrid<float>& g = field.grid;
    const Vec3i c = ((p - g.origin()) / g.spacing()).array().round().cast<int>();
    long best = -1;
    float best_value = field.iso;
    for (int dk = -1; dk <= 1; ++dk)
        for (int dj = -1; dj <= 1; ++dj)
            for (int di = -1; di <= 1; ++di) {
                const int i = c.x() + di, j = c.y() + dj, k = c.z() + dk;
                if (!g.in_bounds(i, j, k)) continue;
                const float v = g(i, j, k);
                if (v > best_value) best_value = v, best = long(g.index(i, j, k));
            }
    return best;
}

/// The region of each mesh vertex: that of the inside end of the grid edge marching cubes
/// put it on.
std::vector<int> vertex_regions(const TriangleMesh& mesh, const ParticleField& field,
                                const std::vector<int>& label) {
    const ScalarGrid<float>& g = field.grid;
    std::vector<int> region(mesh.positions.size(), -1);
    parallel_for_ranges(0, mesh.positions.size(), [&](std::size_t b, std::size_t e) {
        for (std::size_t v = b; v < e; ++v) {
            const Eigen::Vector3d q =
                (mesh.positions[v].cast<double>() - g.origin().cast<double>()) / g.spacing();
            // The edge's axis is the coordinate farthest from a whole number.
            int axis = 0;
            double off = -1;
            for (int a = 0; a < 3; ++a) {
                const double d = std::abs(q[a] - std::round(q[a]));
                if (d > off) off = d, axis = a;
            }
            Vec3i lo = q.array().round().cast<int>();
            lo[axis] = int(std::floor(q[axis]));
            Vec3i hi = lo;
            hi[axis] += 1;
            for (const Vec3i& c : {lo, hi})
                if (g.in_bounds(c.x(), c.y(), c.z()) && g(c.x(), c.y(), c.z()) > field.iso) {
                    region[v] = label[g.index(c.x(), c.y(), c.z())];
                    break;
                }
        }
    });
    return region;
}

/// Smooths the mesh (params.mesh_smoothing) keeping each body's volume, and with
/// params.keep_volume sizes each body that touches no solid to its particles' volume.
void smooth_bodies(TriangleMesh& mesh, const ParticleField& field, const ParticleSet& particles,
                   const std::vector<Real>& radii, const std::vector<std::uint8_t>& near_solid,
                   const SurfaceParams& params) {
    std::vector<int> label;
    const int regions = inside_regions(field, label);
    const std::vector<int> region = vertex_regions(mesh, field, label);
    std::vector<double> target = component_volumes(mesh, region, regions);
    if (params.keep_volume) {
        std::vector<double> held(regions, 0);
        for (std::size_t i = 0; i < particles.size(); ++i) {
            const long node = inside_node_near(
                field, field.centres.empty() ? particles.position[i] : field.centres[i]);
            if (node >= 0) held[label[node]] += std::pow(2 * double(radii[i]), 3);
        }
        std::vector<std::uint8_t> touches(regions, 0);
        for (std::size_t c = 0; c < near_solid.size(); ++c)
            if (near_solid[c] && label[c] >= 0) touches[label[c]] = 1;
        for (int r = 0; r < regions; ++r)
            if (!touches[r] && held[r] > 0) target[r] = held[r];
    }
    const bool taubin = params.mesh_smoothing_filter == "taubin";
    smooth_mesh(mesh, params.mesh_smoothing, 0.5f, taubin ? -0.53f : 0.f);
    correct_volumes(mesh, region, target, field.grid.spacing());
}

}  // namespace

TriangleMesh surface_particles(const ParticleSet& particles, Real default_radius,
                               const SurfaceParams& params, const SolidDistance& solids) {
    const auto names = surfacer_names();
    if (std::find(names.begin(), names.end(), params.method) == names.end())
        throw ConfigError("surface: unknown method '" + params.method + "'");
    if (params.method == "implicit_kim2000")
        throw ConfigError("surface: implicit_kim2000 is not meshed; it is ray traced at render");
    if (particles.size() == 0) return {};

    FieldParams fp;
    fp.voxel_size = params.voxel_size;
    fp.kernel_scale = params.kernel_scale;
    fp.iso = params.iso;
    fp.smoothing_passes = params.smoothing_passes;
    if (fp.voxel_size == 0) {
        const std::vector<Real> r = particle_radii(particles, default_radius);
        double sum = 0;
        for (Real x : r) sum += x;
        fp.voxel_size = Real(sum / double(r.size()));
        if (params.method == "marker_field") fp.voxel_size *= 2;  // one marker per voxel
    }
    fp.anisotropy_scale = params.anisotropy_scale;
    fp.max_stretch = params.max_stretch;
    fp.centre_smoothing = params.centre_smoothing;
    fp.min_neighbours = params.min_neighbours;
    ParticleField field =
        params.method == "metaball"          ? metaball_field(particles, default_radius, fp)
        : params.method == "zhu_bridson2005" ? zhu_bridson_field(particles, default_radius, fp)
        : params.method == "yu_turk2013"     ? anisotropic_field(particles, default_radius, fp)
                                             : marker_count_field(particles, default_radius, fp);
    std::vector<std::uint8_t> near_solid;
    if (solids && params.clip_depth_voxels >= 0) {
        near_solid = clip_field(field, solids, params.clip_depth_voxels);
        drop_empty_components(field, particles);
    }
    TriangleMesh mesh = marching_cubes(field.grid, field.iso);
    if (params.mesh_smoothing > 0 || params.keep_volume)
        smooth_bodies(mesh, field, particles, particle_radii(particles, default_radius), near_solid,
                      params);
    return mesh;
}

}  // namespace tide::surfacing

namespace tide::surfacing {

void add_vertex_velocities(TriangleMesh& mesh, const ParticleSet& particles, Real default_radius,
                           const SurfaceParams& params) {
    mesh.velocities.clear();
    if (mesh.positions.empty() || particles.size() == 0 || !particles.has_vector("v")) return;
    const std::vector<Vec3>& v = particles.vector("v");
    const std::vector<Real> r = particle_radii(particles, default_radius);
    const Real reach = params.kernel_scale * *std::max_element(r.begin(), r.end());
    NeighborGrid grid;
    grid.build(particles.position, reach);
    mesh.velocities.resize(mesh.positions.size());
    parallel_for(
        0, mesh.positions.size(),
        [&](std::size_t k) {
            const Vec3 x = mesh.positions[k].cast<Real>();
            Vec3 sum = Vec3::Zero();
            Real weights = 0, nearest = std::numeric_limits<Real>::infinity();
            std::uint32_t closest = 0;
            grid.for_each_neighbor(x, reach, [&](std::uint32_t j, Real d2) {
                const Real R = params.kernel_scale * r[j], q = 1 - d2 / (R * R);
                if (d2 < nearest) nearest = d2, closest = j;
                if (q <= 0) return;
                const Real w = q * q * q;
                sum += w * v[j], weights += w;
            });
            // (a vertex farther than every kernel, after smoothing or a volume fix: the
            // nearest particle's within four reaches; none that near: at rest)
            if (!std::isfinite(nearest))
                grid.for_each_neighbor(x, 4 * reach, [&](std::uint32_t j, Real d2) {
                    if (d2 < nearest) nearest = d2, closest = j;
                });
            const Vec3 u = weights > 0              ? Vec3(sum / weights)
                           : std::isfinite(nearest) ? v[closest]
                                                    : Vec3::Zero();
            mesh.velocities[k] = u.cast<float>();
        },
        1024);
}

}  // namespace tide::surfacing
