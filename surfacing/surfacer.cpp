#include "surfacing/surfacer.h"

#include <algorithm>
#include <cmath>

#include "core/error.h"
#include "core/parallel.h"
#include "surfacing/marching_cubes.h"
#include "surfacing/particle_field.h"

namespace tide::surfacing {

std::vector<std::string> surfacer_names() {
    return {"metaball", "zhu_bridson2005", "marker_field"};
}

SurfaceParams read_surface_params(JsonReader& block) {
    SurfaceParams p;
    std::vector<std::string> methods = surfacer_names();
    methods.push_back("implicit_kim2000");  // not meshed: the renderer ray traces it
    block.read_choice("method", p.method, methods,
                      "surface reconstruction: metaball = sum of (1 - r^2/R^2)^3 kernels "
                      "(Blinn 1982); zhu_bridson2005 = averaged-centre level set, smoothed "
                      "(Zhu & Bridson 2005); marker_field = smoothed marker count per voxel "
                      "(Genevaux et al. 2003); implicit_kim2000 = Kim 2000's implicit layer, "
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
void clip_field(ParticleField& field, const SolidDistance& solids, Real depth_voxels) {
    constexpr int kBlock = 4;
    ScalarGrid<float>& g = field.grid;
    const Vec3i n = g.dims();
    const Real h = g.spacing();
    float top = field.iso;
    for (std::size_t i = 0; i < g.size(); ++i) top = std::max(top, g.data()[i]);
    const float a = std::max(top - field.iso, 1e-6f);
    const Real reach = Real(0.5 * std::sqrt(3.0)) * (kBlock - 1) * h;  // centre to corner voxel
    const int blocks_z = (n.z() + kBlock - 1) / kBlock;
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
                                float& v = g(i, j, k);
                                v = std::min(v, field.iso + a * float((d + depth_voxels * h) / h));
                            }
                }
        },
        1);
}

/// Removes the parts of the liquid that hold no particle: what kernels reaching through a
/// wall left on its far side, now cut off from the body by clip_field. A 6-connected flood
/// fill of the inside (> iso) from the grid points nearest each particle.
void drop_empty_components(ParticleField& field, const ParticleSet& particles) {
    ScalarGrid<float>& g = field.grid;
    const Vec3i n = g.dims();
    const Real h = g.spacing();
    const Vec3 origin = g.position(0, 0, 0);
    std::vector<std::uint8_t> reached(g.size(), 0);
    std::vector<std::size_t> stack;
    auto visit = [&](int i, int j, int k) {
        if (i < 0 || j < 0 || k < 0 || i >= n.x() || j >= n.y() || k >= n.z()) return;
        const std::size_t c = g.index(i, j, k);
        if (reached[c] || g.data()[c] <= field.iso) return;
        reached[c] = 1;
        stack.push_back(c);
    };
    for (const Vec3& p : particles.position) {
        const Vec3i c = ((p - origin) / h).array().round().cast<int>();
        visit(c.x(), c.y(), c.z());
    }
    while (!stack.empty()) {
        const std::size_t c = stack.back();
        stack.pop_back();
        const int i = int(c % std::size_t(n.x())),
                  j = int(c / std::size_t(n.x()) % std::size_t(n.y())),
                  k = int(c / (std::size_t(n.x()) * std::size_t(n.y())));
        visit(i - 1, j, k);
        visit(i + 1, j, k);
        visit(i, j - 1, k);
        visit(i, j + 1, k);
        visit(i, j, k - 1);
        visit(i, j, k + 1);
    }
    // Unreached inside points drop to just below iso: their faces vanish, their neighbours'
    // crossings stay near where they were.
    for (std::size_t c = 0; c < g.size(); ++c)
        if (!reached[c] && g.data()[c] > field.iso)
            g.data()[c] = field.iso - 1e-3f * std::abs(field.iso) - 1e-6f;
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
    ParticleField field =
        params.method == "metaball"          ? metaball_field(particles, default_radius, fp)
        : params.method == "zhu_bridson2005" ? zhu_bridson_field(particles, default_radius, fp)
                                             : marker_count_field(particles, default_radius, fp);
    if (solids && params.clip_depth_voxels >= 0) {
        clip_field(field, solids, params.clip_depth_voxels);
        drop_empty_components(field, particles);
    }
    return marching_cubes(field.grid, field.iso);
}

}  // namespace tide::surfacing
