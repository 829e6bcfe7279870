#include "surfacing/surfacer.h"

#include <algorithm>

#include "core/error.h"
#include "surfacing/marching_cubes.h"
#include "surfacing/particle_field.h"

namespace tide::surfacing {

std::vector<std::string> surfacer_names() {
    return {"metaball", "zhu_bridson2005", "marker_field"};
}

SurfaceParams read_surface_params(JsonReader& block) {
    SurfaceParams p;
    block.read_choice("method", p.method, surfacer_names(),
                      "surface reconstruction: metaball = sum of (1 - r^2/R^2)^3 kernels "
                      "(Blinn 1982); zhu_bridson2005 = averaged-centre level set, smoothed "
                      "(Zhu & Bridson 2005); marker_field = smoothed marker count per voxel "
                      "(Genevaux et al. 2003)");
    block.read("voxel_size", p.voxel_size, Range::non_negative(),
               "marching-cubes voxel edge [m]; 0 = the mean particle radius (marker_field: "
               "the marker spacing, twice the radius)");
    block.read("kernel_scale", p.kernel_scale, Range{1, 10, true},
               "kernel support R as a multiple of the particle radius [-]");
    block.read("iso", p.iso, Range::positive(),
               "surface radius of an isolated particle as a multiple of its radius [-]; "
               "must be < kernel_scale");
    block.read("smoothing_passes", p.smoothing_passes, Range::closed(0, 100),
               "Laplacian smoothing passes of the zhu_bridson2005 and marker_field fields [-]; "
               "each moves a "
               "surface of curvature radius rho in by voxel^2/(6 rho)");
    if (!(p.iso < p.kernel_scale))
        block.fail("iso", "value " + std::to_string(p.iso) + " must be < kernel_scale (" +
                              std::to_string(p.kernel_scale) + ")");
    return p;
}

TriangleMesh surface_particles(const ParticleSet& particles, Real default_radius,
                               const SurfaceParams& params) {
    const auto names = surfacer_names();
    if (std::find(names.begin(), names.end(), params.method) == names.end())
        throw ConfigError("surface: unknown method '" + params.method + "'");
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
    return marching_cubes(field.grid, field.iso);
}

}  // namespace tide::surfacing
