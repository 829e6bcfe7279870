#include "pipelines/export.h"

#include "core/error.h"
#include "core/files.h"
#include "core/log.h"
#include "core/ply.h"
#include "core/vtu.h"
#include "pipelines/manifest.h"
#include "surfacing/vdb_level_set.h"

namespace tide::pipelines {

namespace {

/// An obstacle as the simulation wrote it (sim/obstacles.json): its mesh as written and how
/// it moves.
struct ObstacleRecord {
    std::string name, motion;
    TriangleMesh mesh;
};

std::vector<ObstacleRecord> read_obstacles(const std::filesystem::path& sim) {
    std::vector<ObstacleRecord> out;
    const auto listing = sim / "obstacles.json";
    if (!std::filesystem::exists(listing)) return out;
    const Json j = Json::parse(read_text_file(listing));
    for (const Json& o : j.at("obstacles"))
        out.push_back({o.at("name").get<std::string>(), o.at("motion").get<std::string>(),
                       read_mesh_ply(sim / o.at("mesh").get<std::string>())});
    return out;
}

/// The obstacle at frame f: a rigid one's mesh moved by the frame's matrix, an animated one's
/// own posed mesh, a still one as written.
TriangleMesh posed(const ObstacleRecord& o, const std::filesystem::path& sim, const Json* poses,
                   int f) {
    if (o.motion == "none" || !poses) return o.mesh;
    const Json& pose = poses->at("obstacles").at(o.name);
    if (o.motion == "animated") return read_mesh_ply(sim / pose.at("mesh").get<std::string>());
    const Json& m = pose.at("matrix");
    TriangleMesh out = o.mesh;
    for (Vec3f& p : out.positions) {
        Vec3f q;
        for (int r = 0; r < 3; ++r)
            q[r] = float(m[4 * r].get<double>() * p.x() + m[4 * r + 1].get<double>() * p.y() +
                         m[4 * r + 2].get<double>() * p.z() + m[4 * r + 3].get<double>());
        p = q;
    }
    return out;
}

/// The rigid obstacles' matrices at the frame, as VDB file metadata
/// ("tide_obstacle_NAME_matrix": 16 numbers, row-major, from the mesh as written to the
/// scene).
std::map<std::string, std::string> pose_metadata(const std::vector<ObstacleRecord>& obstacles,
                                                 const Json* poses) {
    std::map<std::string, std::string> meta;
    if (!poses) return meta;
    for (const auto& o : obstacles) {
        if (o.motion != "rigid") continue;
        std::string text;
        for (const Json& v : poses->at("obstacles").at(o.name).at("matrix"))
            text += (text.empty() ? "" : " ") + std::to_string(v.get<double>());
        meta["tide_obstacle_" + o.name + "_matrix"] = text;
    }
    return meta;
}

}  // namespace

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
    const auto sim = shot_dir / "sim";
    const std::vector<ObstacleRecord> obstacles = read_obstacles(sim);
    std::vector<std::vector<std::pair<double, std::string>>> obstacle_series(obstacles.size());
    int exported = 0;
    for (int f = o.first; f <= last; ++f) {
        PlyComments comments;
        const ParticleSet particles =
            read_particles_ply(frame_path(shot_dir / "sim", "particles", f, "ply"), &comments);
        const double time = (f - 1) / fps;
        const auto pose_file = frame_path(sim, "obstacles", f, "json");
        const Json poses =
            std::filesystem::exists(pose_file) ? Json::parse(read_text_file(pose_file)) : Json();
        const Json* frame_poses = poses.is_null() ? nullptr : &poses;
        if (o.vtu) {
            const auto file = frame_path(dir, "particles", f, "vtu");
            write_particles_vtu(file, particles, comments.entries);
            series.emplace_back(time, file.filename().string());
            for (std::size_t k = 0; k < obstacles.size(); ++k) {
                const auto mesh_file = frame_path(dir, "obstacle_" + obstacles[k].name, f, "vtu");
                write_mesh_vtu(mesh_file, posed(obstacles[k], sim, frame_poses, f));
                obstacle_series[k].emplace_back(time, mesh_file.filename().string());
            }
        }
        if (o.vdb && !fluids.empty()) {
            double voxel = o.voxel_size;
            if (!(voxel > 0) && particles.has_scalar("radius") && particles.size() > 0) {
                for (Real r : particles.scalar("radius")) voxel += double(r);
                voxel /= 2.0 * double(particles.size());
            }
            surfacing::write_fluid_level_sets(frame_path(dir, "fluids", f, "vdb"), particles,
                                              fluids, voxel > 0 ? voxel : 0.01, 1.5, 1,
                                              pose_metadata(obstacles, frame_poses));
        }
        ++exported;
        log::debug("export: frame {} of {}", f, last);
    }
    if (o.vtu) {
        write_pvd(dir / "particles.pvd", series);
        for (std::size_t k = 0; k < obstacles.size(); ++k)
            write_pvd(dir / ("obstacle_" + obstacles[k].name + ".pvd"), obstacle_series[k]);
    }
    return exported;
}

}  // namespace tide::pipelines
