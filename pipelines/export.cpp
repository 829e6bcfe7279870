#include "pipelines/export.h"

#include "core/error.h"
#include "core/files.h"
#include "core/log.h"
#include "core/ply.h"
#include "core/vtu.h"
#include "pipelines/manifest.h"
#include "surfacing/vdb_level_set.h"

namespace tide::pipelines {

int export_shot(const std::filesystem::path& shot_dir, const ExportOptions& o) {
    const Manifest manifest(shot_dir);
    const int simulated = manifest.frames_done("simulate");
    if (simulated == 0)
        throw IoError(shot_dir.string() + ": no simulated frames to export; run `tide run` first");
    const int last = o.last > 0 ? std::min(o.last, simulated) : simulated;
    std::vector<std::string> fluids;
    if (const Json* sim = manifest.stage_data_if("simulate"); sim && sim->contains("fluids"))
        fluids = (*sim)["fluids"].get<std::vector<std::string>>();
    const Json& time = manifest.json()["scene"].value("time", Json::object());
    const double fps =
        time.contains("fps") && time["fps"].is_number() ? time["fps"].get<double>() : 0;
    if (!(fps > 0))
        throw IoError((shot_dir / "manifest.json").string() +
                      ": /scene/time/fps is not a positive "
                      "number");

    const auto dir = shot_dir / "export";
    ensure_directory(dir);
    std::vector<std::pair<double, std::string>> series;
    int exported = 0;
    for (int f = o.first; f <= last; ++f) {
        PlyComments comments;
        const ParticleSet particles =
            read_particles_ply(frame_path(shot_dir / "sim", "particles", f, "ply"), &comments);
        const double time = (f - 1) / fps;
        if (o.vtu) {
            const auto file = frame_path(dir, "particles", f, "vtu");
            write_particles_vtu(file, particles, comments.entries);
            series.emplace_back(time, file.filename().string());
        }
        if (o.vdb && !fluids.empty()) {
            double voxel = o.voxel_size;
            if (!(voxel > 0) && particles.has_scalar("radius") && particles.size() > 0) {
                for (Real r : particles.scalar("radius")) voxel += double(r);
                voxel /= 2.0 * double(particles.size());
            }
            surfacing::write_fluid_level_sets(frame_path(dir, "fluids", f, "vdb"), particles,
                                              fluids, voxel > 0 ? voxel : 0.01);
        }
        ++exported;
        log::debug("export: frame {} of {}", f, last);
    }
    if (o.vtu) write_pvd(dir / "particles.pvd", series);
    return exported;
}

}  // namespace tide::pipelines
