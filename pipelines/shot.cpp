#include "pipelines/shot.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <optional>
#include <regex>
#include <sstream>

#include "core/contact_sheet.h"
#include "core/files.h"
#include "core/image.h"
#include "core/log.h"
#include "core/parallel.h"
#include "core/ply.h"
#include "core/timer.h"
#include "pipelines/follower.h"
#include "pipelines/process.h"
#include "surfacing/marching_cubes.h"

namespace tide::pipelines {
namespace {

const char* kSim = "simulate";
const char* kSurface = "surface";
const char* kRender = "render";
const char* kMovie = "movie";

Json block(const Json& doc, const char* name) {
    auto it = doc.find(name);
    return it == doc.end() ? Json::object() : *it;
}

std::string checkpoint_name(int frame) {
    char buf[32];
    std::snprintf(buf, sizeof buf, "state_%04d.bin", frame);
    return buf;
}

/// The exact surface of an obstacle whose shape has one (tank, box, sphere, mesh asset),
/// so glass renders with flat walls and sharp edges; empty for the others.
TriangleMesh exact_obstacle_mesh(const Obstacle& o) {
    const Aabb b = o.bounds();
    if (const auto* tank = dynamic_cast<const BoxContainerObstacle*>(&o))
        return tank_mesh(tank->inner_min().cast<float>(), tank->inner_max().cast<float>(),
                         float(tank->wall()), tank->open_top());
    if (dynamic_cast<const BoxObstacle*>(&o))
        return box_mesh(b.min.cast<float>(), b.max.cast<float>());
    if (dynamic_cast<const SphereObstacle*>(&o))
        return icosphere_mesh(b.center().cast<float>(), float(b.size().x() / 2), 5);
    const auto* mesh = dynamic_cast<const MeshObstacle*>(&o);
    if (const auto* animated = dynamic_cast<const AnimatedMeshObstacle*>(&o))
        mesh = &animated->mesh();
    if (mesh) {
        TriangleMesh m = mesh->triangle_mesh();
        m.normals.clear();  // assets are drawn faceted, as modelled
        return m;
    }
    return {};
}

/// Obstacles drawn by the renderer: the exact surface where the shape has one, else the
/// displayed zero level set meshed by marching cubes over its display bounds clipped to the
/// domain (so a plane becomes a finite slab).
/// A moving obstacle is meshed as written (its body), and posed per frame (posed_mesh); an
/// animated mesh is drawn in its pose of the frame.
std::vector<TriangleMesh> mesh_obstacles(const ObstacleSet& obstacles, const Aabb& domain) {
    std::vector<TriangleMesh> meshes;
    const Real voxel = domain.size().maxCoeff() / 96;  // a preview: walls of 2+ voxels
    for (std::size_t i = 0; i < obstacles.size(); ++i) {
        const auto* moving = dynamic_cast<const MovingObstacle*>(&obstacles[i]);
        const Obstacle& o = moving ? moving->body() : obstacles[i];
        if (TriangleMesh exact = exact_obstacle_mesh(o); !exact.empty()) {
            meshes.push_back(std::move(exact));
            continue;
        }
        Aabb b = o.display_bounds();
        Aabb clip = domain.padded(2 * voxel);
        b.min = b.min.cwiseMax(clip.min);
        b.max = b.max.cwiseMin(clip.max);
        if (b.empty()) {
            meshes.emplace_back();
            continue;
        }
        b = b.padded(voxel);
        Vec3i dims = (b.size() / voxel).array().ceil().cast<int>() + 1;
        ScalarGrid<float> field(dims, b.min, voxel);
        parallel_for(
            0, std::size_t(dims.z()),
            [&](std::size_t k) {
                for (int j = 0; j < dims.y(); ++j)
                    for (int i2 = 0; i2 < dims.x(); ++i2)
                        field(i2, j, int(k)) =
                            float(-o.display_distance(field.position(i2, j, int(k))));
            },
            1);
        meshes.push_back(surfacing::marching_cubes(field, 0.0f));
    }
    return meshes;
}

/// The shutter steps a body turning at omega needs: one for each 10 degrees it turns while
/// the shutter is open (a point at r then strays at most r (1 - cos 5 deg) = 0.004 r from
/// its arc between two steps), two at least (a straight line), nine at most.
int shutter_steps(const Vec3& omega, Real shutter_seconds) {
    const Real turn = omega.norm() * shutter_seconds;
    return int(std::clamp<Real>(1 + std::ceil(turn / (10 * M_PI / 180)), 2, 9));
}

/// A moving obstacle's mesh, made as written, at its pose at time t; with the shutter open
/// for `shutter` seconds about t and a turn that needs more than two steps, its positions at
/// those steps too (TriangleMesh::shutter_positions).
TriangleMesh posed_mesh(const TriangleMesh& body, const MovingObstacle& moving, Real t,
                        Real shutter) {
    const Pose& pose = moving.pose();
    TriangleMesh m = body;
    m.velocities.clear();  // (the surface's own, v + omega x r: the renderer's motion blur)
    for (Vec3f& p : m.positions) {
        p = pose.to_world(p.cast<Real>()).cast<float>();
        m.velocities.push_back(pose.velocity_at(p.cast<Real>()).cast<float>());
    }
    const Eigen::Matrix3f rotation = pose.rotation.cast<float>();
    for (Vec3f& n : m.normals) n = rotation * n;
    const int steps = shutter > 0 ? shutter_steps(pose.omega, shutter) : 2;
    for (int k = 0; steps > 2 && k < steps; ++k) {
        const Pose at = moving.motion().at(t + shutter * (Real(k) / (steps - 1) - 0.5));
        std::vector<Vec3f>& step = m.shutter_positions.emplace_back();
        for (const Vec3f& p : body.positions)
            step.push_back(at.to_world(p.cast<Real>()).cast<float>());
    }
    return m;
}

/// How an obstacle moves, as the shot's obstacle files name it.
const char* motion_kind(const Obstacle& o) {
    if (dynamic_cast<const AnimatedMeshObstacle*>(&o)) return "animated";
    return o.moves() ? "rigid" : "none";
}

/// A rigid motion's current pose as a row-major 4 x 4 matrix from the obstacle as written
/// (its mesh file) to the scene.
Json pose_matrix(const MovingObstacle& moving) {
    const Pose& pose = moving.pose();
    const Vec3 origin = pose.to_world(Vec3::Zero());
    Json m = Json::array();
    for (int r = 0; r < 4; ++r)
        for (int col = 0; col < 4; ++col) {
            double v = r == 3     ? (col == 3 ? 1.0 : 0.0)
                       : col == 3 ? double(origin[r])
                                  : double((pose.to_world(Vec3::Unit(col)) - origin)[r]);
            m.push_back(v);
        }
    return m;
}

/// An equirectangular sky from an 8-bit sRGB PNG, decoded to linear RGB.
render::LinearImage read_environment(const std::filesystem::path& file) {
    const Image png = read_png(file);
    render::LinearImage env{png.width, png.height, {}};
    env.rgb.resize(std::size_t(png.width) * std::size_t(png.height) * 3);
    for (std::size_t p = 0; p < env.rgb.size() / 3; ++p)
        for (std::size_t c = 0; c < 3; ++c) {
            const float v = float(png.rgba[p * 4 + c]) / 255.0f;
            env.rgb[p * 3 + c] = v <= 0.04045f ? v / 12.92f : std::pow((v + 0.055f) / 1.055f, 2.4f);
        }
    return env;
}

/// The particles of one fluid (phase index) with their radii, as the surfacer takes them.
ParticleSet fluid_particles(const ParticleSet& all, std::size_t phase_index) {
    const auto& phase = all.scalar("phase");
    const auto& all_radius = all.scalar("radius");
    ParticleSet fluid;
    auto& radius = fluid.add_scalar("radius");
    // (the velocities too, where the solver writes them: the surfaces' motion blur)
    const std::vector<Vec3>* all_v = all.has_vector("v") ? &all.vector("v") : nullptr;
    std::vector<Vec3>* v = all_v ? &fluid.add_vector("v") : nullptr;
    for (std::size_t i = 0; i < all.size(); ++i) {
        if (std::lround(phase[i]) != long(phase_index)) continue;
        fluid.position.push_back(all.position[i]);
        radius.push_back(all_radius[i]);
        if (v) v->push_back((*all_v)[i]);
    }
    return fluid;
}

/// The lengths that set how finely a scene is sampled, which `quality` divides: particle
/// spacings, the MAC cell, the DEM particle radius, the solids' node lattices and the voxels.
bool is_resolution_length(const std::string& path) {
    static const std::regex lengths(
        "/simulate/(spacing|cell_size|particle_radius|solids/[0-9]+/spacing)|/surface/voxel_size");
    return std::regex_match(path, lengths);
}

/// What the simulate stage records per frame: the substeps, the largest substep and its CFL
/// number (fastest particle's move per substep in particle diameters), and the solver's own
/// figures (mass or volume, kinetic energy, iterations).
Json frame_stats(const solvers::Simulation& sim, const ParticleSet& particles, int substeps,
                 Real largest_dt) {
    Json stats = sim.frame_stats();
    stats["substeps"] = substeps;
    stats["particles"] = particles.size();
    double max_speed = 0, diameter = 0;
    if (particles.has_vector("v"))
        for (const Vec3& v : particles.vector("v"))
            max_speed = std::max(max_speed, double(v.norm()));
    if (particles.has_scalar("radius") && particles.size() > 0) {
        for (Real r : particles.scalar("radius")) diameter += 2 * double(r);
        diameter /= double(particles.size());
    }
    stats["max_speed_m_s"] = max_speed;
    stats["dt_max_s"] = double(largest_dt);
    stats["cfl"] = diameter > 0 ? max_speed * double(largest_dt) / diameter : 0.0;
    return stats;
}

Json material_json(const render::Material& m) {
    static const char* types[] = {"diffuse", "glossy", "dielectric"};
    auto rgb = [](const Vec3& c) { return Json::array({c.x(), c.y(), c.z()}); };
    return {{"type", types[int(m.type)]},
            {"color", rgb(m.color)},
            {"specular", m.specular},
            {"roughness", m.roughness},
            {"opacity", m.opacity},
            {"ior", m.ior},
            {"absorption_color", rgb(m.absorption_color)},
            {"absorption_depth", m.absorption_depth},
            {"visible", m.visible}};
}

/// Runs the work of one frame; when it fails, records why in the manifest (for `tide status`
/// and the farm's resubmission) before passing the error on.
template <class Body>
void record_failure(Manifest& manifest, const char* stage, int frame, Body&& body) {
    try {
        body();
    } catch (const std::exception& e) {
        try {
            manifest.set_failed(stage, frame, e.what());
            manifest.save();
        } catch (const std::exception&) {
            // The first error is the one to report (the disk may be full).
        }
        throw;
    }
}

}  // namespace

std::string params_markdown(const std::vector<ParamDoc>& params) {
    std::string out = "| key | type | default | valid | meaning [unit] |\n|---|---|---|---|---|\n";
    for (const auto& p : params)
        out += "| `" + p.path + "` | " + p.type + " | `" + p.value + "` | " + p.range + " | " +
               p.doc + " |\n";
    return out;
}

std::filesystem::path default_shot_dir(const Scene& scene) {
    return std::filesystem::path("shots") / scene.name;
}

Shot::Shot(Scene scene, std::filesystem::path dir) : Shot(std::move(scene), std::move(dir), true) {}

Shot::Shot(Scene scene, std::filesystem::path dir, bool validate)
    : scene_(std::move(scene)),
      dir_(dir.empty() ? default_shot_dir(scene_) : std::move(dir)),
      manifest_(dir_) {
    context_ = {scene_.domain, scene_.gravity, &obstacles_, scene_.dir};
    context_.max_speed = scene_.limits.max_speed;
    context_.memory_budget = scene_.limits.memory_gb > 0
                                 ? double(scene_.limits.memory_gb) * 1024 * 1024 * 1024
                                 : 0.8 * physical_memory_bytes();
    // Each block is read strictly with its own schema: the stage keys hash the parameters as
    // resolved (defaults filled in), so spelling out a default changes nothing.
    Schema obstacle_schema, sim_schema, surface_schema, render_schema;
    read_blocks(obstacle_schema, sim_schema, surface_schema, render_schema,
                validate && scene_.quality == 1);
    if (scene_.quality != 1) {
        // The resolution lengths as resolved (defaults included) are written back divided by
        // the quality, and the blocks read again: every stage then sees the scaled scene.
        for (const Schema* schema : {&sim_schema, &surface_schema})
            for (const auto& p : schema->params)
                if (is_resolution_length(p.path) && p.resolved.get<double>() > 0)
                    scene_.doc[Json::json_pointer(p.path)] =
                        p.resolved.get<double>() / double(scene_.quality);
        obstacle_schema = sim_schema = surface_schema = render_schema = Schema{};
        read_blocks(obstacle_schema, sim_schema, surface_schema, render_schema, validate);
    }
    for (const Schema* schema :
         {&scene_.schema, &obstacle_schema, &sim_schema, &surface_schema, &render_schema})
        params_.insert(params_.end(), schema->params.begin(), schema->params.end());
    Json top = resolved_json(scene_.schema), obst = resolved_json(obstacle_schema);
    Json sim = resolved_json(sim_schema), surf = resolved_json(surface_schema),
         rend = resolved_json(render_schema);
    resolved_ = top;
    resolved_["quality"] = 1.0;  // the lengths below are already divided by it
    if (obst.contains("obstacles")) resolved_["obstacles"] = obst["obstacles"];
    resolved_["simulate"] = sim.value("simulate", Json::object());
    resolved_["surface"] = surf.value("surface", Json::object());
    resolved_["render"] = rend.value("render", Json::object());

    Json sim_inputs = {{"time", top.value("time", Json())},
                       {"domain", top.value("domain", Json())},
                       {"gravity", top.value("gravity", Json())},
                       {"obstacles", resolved_.value("obstacles", Json())},
                       {"simulate", resolved_["simulate"]}};
    sim_key_ = hash_string(sim_inputs.dump());
    // The surface is cut by the obstacles and the domain, so they are inputs too.
    Json surface_inputs = {{"surface", resolved_["surface"]},
                           {"domain", top.value("domain", Json())},
                           {"obstacles", resolved_.value("obstacles", Json())}};
    surface_key_ = hash_string(surface_inputs.dump());
    Json render_inputs = {{"render", resolved_["render"]},
                          {"domain", top.value("domain", Json())},
                          {"obstacles", resolved_.value("obstacles", Json())}};
    render_key_ = hash_string(render_inputs.dump());
}

void Shot::read_blocks(Schema& obstacles, Schema& sim, Schema& surface, Schema& render, bool make) {
    const std::string file = scene_.file.string();
    {
        JsonReader root(scene_.doc, file, "", &obstacles);
        obstacles_ = ObstacleSet(read_obstacles(root, scene_.dir));
    }
    {
        Json doc = block(scene_.doc, kSim);
        JsonReader r(doc, file, "/simulate", &sim);
        if (make)
            solvers::make_simulation(r, context_);  // validates; the stage makes its own
        else
            solvers::read_simulation_params(r);
    }
    {
        Json doc = block(scene_.doc, kSurface);
        JsonReader r(doc, file, "/surface", &surface);
        surface_params_ = surfacing::read_surface_params(r);
        r.finish();
    }
    {
        Json doc = block(scene_.doc, kRender);
        JsonReader r(doc, file, "/render", &render);
        render_params_ = render::read_render_params(r);
    }
}

std::unique_ptr<Shot> Shot::worker() const {
    Scene scene = scene_;
    scene.quality = 1;  // its lengths are divided already
    std::unique_ptr<Shot> w(new Shot(std::move(scene), dir_, false));
    if (w->sim_key_ != sim_key_ || w->surface_key_ != surface_key_ || w->render_key_ != render_key_)
        throw std::logic_error("Shot::worker: the scene read again has other parameter keys");
    w->lock_borrowed_ = true;
    return w;
}

int Shot::render_lookahead() const {
    if (render_params_.camera.track.empty()) return 0;
    return int(std::lround(double(render_params_.camera.track_smoothing * scene_.time.fps)));
}

void Shot::lock_shot(FileLock::Mode mode) {
    if (shot_lock_ || lock_borrowed_) return;
    ensure_directory(dir_);
    shot_lock_ = std::make_unique<FileLock>(dir_ / ".lock", mode);
    // Another process may have advanced the shot while this one was reading the scene.
    manifest_ = Manifest(dir_);
}

void Shot::lock_stage(const std::string& stage, FileLock::Mode mode) {
    lock_shot(FileLock::Mode::shared);
    if (!stage_locks_.count(stage))
        stage_locks_[stage] = std::make_unique<FileLock>(dir_ / (".lock-" + stage), mode);
}

/// Stops a stage between frames when asked to (Ctrl-C, SIGTERM from a scheduler).
static void check_interrupt(const Progress& progress, const char* stage, int frames_done) {
    if (progress.cancelled())
        throw Interrupted(std::string(stage) + ": interrupted after " +
                          std::to_string(frames_done) +
                          " frames of this run; every finished frame is kept and the next run "
                          "resumes from there");
}

std::vector<std::string> Shot::warnings() const {
    std::vector<std::string> out;
    const std::string file = scene_.file.filename().string() + ": ";
    auto number = [](double v) {
        char text[32];
        std::snprintf(text, sizeof text, "%.3g", v);
        return std::string(text);
    };
    const Json& sim = resolved_["simulate"];
    const Json& render = resolved_["render"];
    if (scene_.time.dt_max > 1 / scene_.time.fps)
        out.push_back(file + "/time/dt_max: " + number(scene_.time.dt_max) +
                      " s is longer than a frame (1/fps = " + number(1 / scene_.time.fps) +
                      " s); a substep never spans more than a frame, so it has no effect");
    if (render.value("backend", "") == "osmesa" && render.value("samples", 0) > 64)
        out.push_back(file + "/render/samples: the osmesa preview caps samples at 64; more " +
                      "need backend embree");
    const double g = scene_.gravity.norm();
    if (g > 50 || (g > 0 && g < 0.5))
        out.push_back(file + "/gravity: |g| = " + number(g) + " m/s^2 is " + number(g / 9.81) +
                      " times Earth's; gravity is in m/s^2");
    if (sim.value("solver", "") == "sph_mao2006" && sim.value("pressure", "") == "eos") {
        // The fastest flow to expect: a region's speed, or its fall to the domain's floor.
        double v = 0;
        for (const auto& f : sim.value("fluids", Json::array()))
            for (const auto& r : f.value("regions", Json::array())) {
                const Json& at = r.contains("center") ? r["center"] : r.value("max", Json());
                const double drop =
                    at.is_array() ? at[1].get<double>() - double(scene_.domain.min.y()) : 0;
                double speed = 0;
                if (r.contains("velocity"))
                    for (int a = 0; a < 3; ++a)
                        speed += r["velocity"][a].get<double>() * r["velocity"][a].get<double>();
                v = std::max({v, std::sqrt(speed), std::sqrt(2 * g * std::max(0.0, drop))});
            }
        // Compression goes as (v / c)^2: 5 times the speed is about 4 %.
        const double c = sim.value("sound_speed", 0.0);
        if (c < 5 * v)
            out.push_back(file + "/simulate/sound_speed: " + number(c) +
                          " m/s is under 5 times the fastest flow to expect (" + number(v) +
                          " m/s, a region's speed or its fall to the floor): the fluid will "
                          "compress by more than 4 %; raise it, or use pressure dfsph");
    }
    if (sim.value("solver", "") == "sph_mao2006" && sim.value("pressure", "") == "dfsph" &&
        sim.value("fluids", Json::array()).size() > 1 && sim.value("collision", false))
        out.push_back(file +
                      "/simulate/pressure: dfsph with fluids that collide holds a slow "
                      "contact (two fluids in a dam break move as one), but fluids meeting "
                      "fast break into droplets (two_blobs at 4 m/s shatters; eos keeps it "
                      "whole); use pressure eos for impacts between fluids");
    const double voxel = resolved_["surface"].value("voxel_size", 0.0);
    const double spacing = sim.value("spacing", 0.0);
    if (voxel > 0 && spacing > 0 && voxel > spacing)
        out.push_back(file + "/surface/voxel_size: " + number(voxel) +
                      " m is coarser than the particle spacing (" + number(spacing) +
                      " m): thin sheets and drops will vanish from the surface");
    for (const char* list : {"fluids", "solids"})
        for (std::size_t i = 0; i < sim.value(list, Json::array()).size(); ++i) {
            const double rho = sim[list][i].value("density", 1000.0);
            if (rho < 10)
                out.push_back(file + "/simulate/" + list + "/" + std::to_string(i) +
                              "/density: " + number(rho) +
                              " kg/m^3 is lighter than air; density is in kg/m^3 (water 1000)");
        }
    return out;
}

int Shot::last_frame(const StageOptions& o) const {
    int last = o.last > 0 ? o.last : scene_.time.frames;
    if (last > scene_.time.frames)
        throw ConfigError("--frames: last frame " + std::to_string(last) +
                          " is beyond the scene's " + std::to_string(scene_.time.frames) +
                          " frames");
    if (o.first < 1 || o.first > last)
        throw ConfigError("--frames: first frame " + std::to_string(o.first) + " must be in 1.." +
                          std::to_string(last));
    return last;
}

std::unique_ptr<solvers::Simulation> Shot::make_simulation() const {
    Json sim = block(scene_.doc, kSim);
    JsonReader r(sim, scene_.file.string(), "/simulate");
    return solvers::make_simulation(r, context_);
}

std::vector<std::string> Shot::fluids() const {
    auto names = fluids_if_known();
    if (names.empty())
        throw IoError(dir_.string() +
                      ": no simulation found; run `tide-sim` (or `tide run`) first");
    return names;
}

std::vector<std::string> Shot::fluids_if_known() const {
    const Json* s = manifest_.stage_data_if(kSim);
    if (!s || !s->contains("fluids")) return {};
    return (*s)["fluids"].get<std::vector<std::string>>();
}

std::vector<std::string> Shot::solids() const {
    const Json* s = manifest_.stage_data_if(kSim);
    if (!s || !s->contains("solids")) return {};
    return (*s)["solids"].get<std::vector<std::string>>();
}

void Shot::write_obstacle_meshes(const std::filesystem::path& sim_dir) const {
    // As written (a moving obstacle's body; an animated mesh at its first pose), drawn as the
    // renderer draws them.
    const std::vector<TriangleMesh> meshes = mesh_obstacles(obstacles_, scene_.domain);
    Json list = Json::array();
    for (std::size_t i = 0; i < obstacles_.size(); ++i) {
        if (meshes[i].empty()) continue;
        const std::string file = "obstacle_" + obstacles_[i].name() + ".ply";
        write_mesh_ply(sim_dir / file, meshes[i]);
        list.push_back({{"name", obstacles_[i].name()},
                        {"mesh", file},
                        {"motion", motion_kind(obstacles_[i])}});
    }
    write_text_atomic(sim_dir / "obstacles.json", Json{{"obstacles", list}}.dump(2) + "\n");
}

void Shot::write_obstacle_poses(const std::filesystem::path& sim_dir, int f) const {
    if (!obstacles_.moves()) return;
    Json poses = Json::object();
    for (std::size_t i = 0; i < obstacles_.size(); ++i) {
        const Obstacle& o = obstacles_[i];
        if (const auto* moving = dynamic_cast<const MovingObstacle*>(&o)) {
            poses[o.name()] = {{"matrix", pose_matrix(*moving)}};
        } else if (const auto* animated = dynamic_cast<const AnimatedMeshObstacle*>(&o)) {
            const auto file = frame_path(sim_dir, "obstacle_" + o.name(), f, "ply");
            write_mesh_ply(file, exact_obstacle_mesh(*animated));
            poses[o.name()] = {{"mesh", file.filename().string()}};
        }
    }
    write_text_atomic(frame_path(sim_dir, "obstacles", f, "json"),
                      Json{{"time", double(frame_time(f))}, {"obstacles", poses}}.dump(2) + "\n");
}

void Shot::simulate(const StageOptions& o) {
    const int last = last_frame(o);
    lock_stage(kSim, FileLock::Mode::exclusive);
    const auto sim_dir = dir_ / "sim", ckpt_dir = sim_dir / "checkpoint";
    ensure_directory(ckpt_dir);
    manifest_.set_scene(resolved_);
    manifest_.begin_stage(kSim, sim_key_);

    // Frames 1..last done with these parameters need nothing, whichever checkpoints are kept:
    // a trial on an early frame range must not simulate again, nor forget the later frames.
    int done = 0;
    while (done < last && manifest_.frame(kSim, done + 1)) ++done;
    if (!o.force && done == last) {
        log::info("simulate: frames 1-{} up to date", last);
        return;
    }
    // Else resume from the latest frame k <= done whose checkpoint is on disk; the simulation
    // is sequential, so everything after k is recomputed.
    int start = 0;
    if (!o.force)
        for (int k = done; k >= 1 && start == 0; --k)
            if (std::filesystem::exists(ckpt_dir / checkpoint_name(k))) start = k;
    manifest_.drop_frames_after(kSim, start);

    obstacles_.set_time(0);  // (the solvers seed their liquid around the obstacles at t = 0)
    auto sim = make_simulation();
    if (start > 0) {
        std::ifstream in(ckpt_dir / checkpoint_name(start), std::ios::binary);
        if (!in) throw IoError((ckpt_dir / checkpoint_name(start)).string() + ": cannot read");
        sim->load_state(in);
        log::info("simulate: resuming after frame {} (t = {:.4f} s)", start, double(sim->time()));
    }
    manifest_.stage_data(kSim)["fluids"] = sim->phase_names();
    manifest_.stage_data(kSim)["solids"] = sim->solid_names();

    Progress silent;
    Progress& progress = o.progress ? *o.progress : silent;
    write_obstacle_meshes(sim_dir);
    progress.begin("simulate", last - start);
    const Real frame_dt = 1 / scene_.time.fps;
    for (int f = start + 1; f <= last; ++f) {
        check_interrupt(progress, "simulate", f - 1 - start);
        record_failure(manifest_, kSim, f, [&] {
            // What a watchdog's message tells the user to resume from.
            auto kept = [&] {
                return "Frames 1-" + std::to_string(f - 1) + " are kept; `tide run` resumes from " +
                       (ckpt_dir / checkpoint_name(f - 1)).string();
            };
            Timer timer;
            int substeps = 0;
            Real largest_dt = 0;
            if (f > 1) {
                Real remaining = frame_dt;
                while (remaining > 0) {
                    if (substeps == scene_.time.max_substeps)
                        throw NumericalError(
                            "simulate: frame " + std::to_string(f) +
                            " needs more than time.max_substeps = " +
                            std::to_string(scene_.time.max_substeps) + " substeps (stable dt " +
                            std::to_string(double(sim->max_stable_dt())) +
                            " s); the setup is too stiff or blowing up. " + kept());
                    // (each substep meets the obstacles where they are at its start)
                    obstacles_.set_time(sim->time());
                    Real dt = std::min(sim->max_stable_dt(), scene_.time.dt_max);
                    if (!(dt > 0))
                        throw NumericalError("simulate: frame " + std::to_string(f) + ", substep " +
                                             std::to_string(substeps + 1) +
                                             ": stable time step is " + std::to_string(double(dt)) +
                                             ". " + kept());
                    // The frame's end in one step, or, where a step would leave a sliver of
                    // under a quarter of itself, in two even ones: a sliver (3e-5 s after
                    // 8e-3) had the SPH density solve remove within it what the step before
                    // left, and threw a pool about at 20 m/s.
                    if (dt >= remaining * Real(0.999))
                        dt = remaining;
                    else if (remaining - dt < Real(0.25) * dt)
                        dt = remaining / 2;
                    try {
                        sim->step(dt);
                    } catch (const NumericalError& e) {
                        throw NumericalError("simulate: frame " + std::to_string(f) + ", substep " +
                                             std::to_string(substeps + 1) + ": " + e.what() + ". " +
                                             kept());
                    }
                    remaining -= dt;
                    largest_dt = std::max(largest_dt, dt);
                    progress.substep(++substeps);
                }
            }
            PlyComments comments;
            const auto names = sim->phase_names();
            for (std::size_t p = 0; p < names.size(); ++p)
                comments.entries.emplace_back("fluid", std::to_string(p) + " " + names[p]);
            comments.entries.emplace_back("time", std::to_string(double(sim->time())));
            const auto solid_names = sim->solid_names();
            for (std::size_t q = 0; q < solid_names.size(); ++q)
                comments.entries.emplace_back(
                    "solid", std::to_string(names.size() + q) + " " + solid_names[q]);
            const auto frame_file = frame_path(sim_dir, "particles", f, "ply");
            const ParticleSet particles = sim->frame_particles();
            obstacles_.set_time(sim->time());
            write_obstacle_poses(sim_dir, f);
            write_particles_ply(frame_file, particles, comments);
            // Each solid's surface mesh, with the particles in the frame's output hash.
            std::string output = hash_file(frame_file);
            const auto solid_meshes = sim->solid_meshes();
            for (std::size_t q = 0; q < solid_names.size(); ++q) {
                const auto file = frame_path(sim_dir, "solid_" + solid_names[q], f, "ply");
                write_mesh_ply(file, solid_meshes[q]);
                output += hash_file(file);
            }
            write_file_atomic(ckpt_dir / checkpoint_name(f),
                              [&](std::ostream& out) { sim->save_state(out); });
            manifest_.set_frame(kSim, f,
                                {sim_key_, hash_string(output), timer.seconds(),
                                 frame_stats(*sim, particles, substeps, largest_dt)});
            manifest_.save();
            // Keep the two newest checkpoints: enough to resume, bounded on disk.
            std::error_code ignore;
            std::filesystem::remove(ckpt_dir / checkpoint_name(f - 2), ignore);
            progress.frame(f - start, "substeps " + std::to_string(substeps));
            if (o.frame_simulated) o.frame_simulated(f);
        });
    }
    // Where the solver's time went in this run (seconds per named stage of its step); an
    // object even when the run took no step (frame 1 alone is the initial state).
    Json& timers = manifest_.stage_data(kSim)["solver_seconds_last_run"];
    timers = Json::object();
    for (const auto& [name, entry] : sim->timers().entries()) timers[name] = entry.seconds;
    manifest_.save();
    progress.end();
}

void Shot::surface(const StageOptions& o) {
    const int last = last_frame(o);
    lock_stage(kSurface, FileLock::Mode::shared);
    const auto names = fluids();
    const auto out_dir = dir_ / "surface";
    ensure_directory(out_dir);
    manifest_.begin_frame_stage(kSurface);
    if (implicit_surface()) {
        log::info(
            "surface: implicit_kim2000 has no meshes; the render stage ray traces the "
            "particles' implicit field");
        return;
    }
    Progress silent;
    Progress& progress = o.progress ? *o.progress : silent;
    progress.begin("surface", last - o.first + 1);
    for (int f = o.first; f <= last; ++f) {
        check_interrupt(progress, "surface", f - o.first);
        record_failure(manifest_, kSurface, f, [&] {
            const auto in = frame_path(dir_ / "sim", "particles", f, "ply");
            if (!std::filesystem::exists(in))
                throw IoError(in.string() + ": missing; run `tide-sim` for frames up to " +
                              std::to_string(last) + " first");
            const std::string inputs = hash_string(surface_key_ + hash_file(in));
            auto done = manifest_.frame(kSurface, f);
            bool present = true;
            for (const auto& n : names)
                present &= std::filesystem::exists(frame_path(out_dir, n, f, "ply"));
            if (!o.force && done && done->inputs == inputs && present) {
                keep_frame(kSurface, f, *done, surface_key_);
                progress.frame(f - o.first + 1, "up to date");
                return;
            }
            Timer timer;
            ParticleSet particles = read_particles_ply(in);
            obstacles_.set_time(frame_time(f));
            // Where liquid cannot be: inside an obstacle as drawn, or outside the domain.
            const surfacing::SolidDistance solid_distance = [&](const Vec3& x) {
                const Aabb& box = scene_.domain;
                const Vec3 q = (x - box.center()).cwiseAbs() - box.size() / 2;
                const Real inside_box = std::min(q.maxCoeff(), Real(0)) + q.cwiseMax(0).norm();
                Real d = -inside_box;
                for (std::size_t i = 0; i < obstacles_.size(); ++i)
                    d = std::min(d, obstacles_[i].display_distance(x));
                return d;
            };
            std::string output;
            for (std::size_t p = 0; p < names.size(); ++p) {
                const ParticleSet fluid = fluid_particles(particles, p);
                TriangleMesh mesh =
                    surfacing::surface_particles(fluid, Real(0), surface_params_, solid_distance);
                surfacing::add_vertex_velocities(mesh, fluid, Real(0), surface_params_);
                const auto file = frame_path(out_dir, names[p], f, "ply");
                write_mesh_ply(file, mesh);
                output += hash_file(file);
            }
            manifest_.set_frame(kSurface, f,
                                {inputs, hash_string(output), timer.seconds(), {}, surface_key_});
            manifest_.save();
            progress.frame(f - o.first + 1, "");
        });
    }
    progress.end();
}

Vec3 Shot::CameraPath::offset(int frame) const {
    if (smoothed.empty()) return Vec3::Zero();
    return smoothed[std::size_t(frame - 1)] - smoothed[0];
}

Shot::CameraPath Shot::track_camera(const render::Camera& camera, int first, int last) const {
    CameraPath path;
    if (camera.track.empty()) return path;
    const auto fluid_names = fluids(), solid_names = solids();
    const auto fluid = std::find(fluid_names.begin(), fluid_names.end(), camera.track);
    const bool is_solid =
        std::find(solid_names.begin(), solid_names.end(), camera.track) != solid_names.end();
    if (fluid == fluid_names.end() && !is_solid) {
        std::string known;
        for (const auto& n : fluid_names) known += (known.empty() ? "" : ", ") + n;
        for (const auto& n : solid_names) known += (known.empty() ? "" : ", ") + n;
        throw ConfigError(scene_.file.string() + ": /render/camera/track: \"" + camera.track +
                          "\" is no fluid or solid of the scene; valid: " + known);
    }
    // The tracked centroid of each simulated frame that frame 1's average or those of the
    // frames to render reach (a frame not simulated yet has none).
    const int frames = scene_.time.frames;
    const int half = render_lookahead();
    std::vector<std::optional<Vec3>> centroid(static_cast<std::size_t>(frames));
    for (int f = 1; f <= frames; ++f) {
        if (f > 1 + half && (f < first - half || f > last + half)) continue;
        Vec3 sum = Vec3::Zero();
        std::size_t count = 0;
        if (is_solid) {
            const auto file = frame_path(dir_ / "sim", "solid_" + camera.track, f, "ply");
            if (!std::filesystem::exists(file)) continue;
            const TriangleMesh mesh = read_mesh_ply(file);
            for (const Vec3f& p : mesh.positions) sum += p.cast<Real>();
            count = mesh.positions.size();
        } else {
            const auto file = frame_path(dir_ / "sim", "particles", f, "ply");
            if (!std::filesystem::exists(file)) continue;
            const ParticleSet own =
                fluid_particles(read_particles_ply(file), std::size_t(fluid - fluid_names.begin()));
            for (const Vec3& p : own.position) sum += p;
            count = own.size();
        }
        if (count > 0) centroid[std::size_t(f - 1)] = sum / Real(count);
    }
    // A centred moving average over track_smoothing on each side: the camera glides where the
    // object jerks, and a frame's view depends only on the simulation, not on which frames
    // were rendered before it.
    path.smoothed.assign(std::size_t(frames), Vec3::Zero());
    for (int f = 1; f <= frames; ++f) {
        Vec3 sum = Vec3::Zero();
        int count = 0;
        for (int g = std::max(1, f - half); g <= std::min(frames, f + half); ++g)
            if (centroid[std::size_t(g - 1)]) sum += *centroid[std::size_t(g - 1)], ++count;
        path.smoothed[std::size_t(f - 1)] =
            count > 0 ? Vec3(sum / Real(count))
                      : (f > 1 ? path.smoothed[std::size_t(f - 2)] : Vec3::Zero());
    }
    return path;
}

void Shot::warn_if_nothing_in_view(const render::RenderScene& rs,
                                   const render::RenderSettings& settings, int frame) {
    // The visible liquids and solids (by name: the obstacles are not the story), their
    // particles or implicit layers: a frame that shows none of them has lost its story.
    const Real aspect = Real(settings.width) / Real(settings.height);
    const auto fluid_names = fluids(), solid_names = solids();
    auto subject = [&](const std::string& name) {
        return std::find(fluid_names.begin(), fluid_names.end(), name) != fluid_names.end() ||
               std::find(solid_names.begin(), solid_names.end(), name) != solid_names.end();
    };
    bool any = false, seen = false;
    auto look = [&](const std::vector<Vec3f>& points) {
        any = any || !points.empty();
        seen = seen || render::any_in_view(rs.camera, aspect, points);
    };
    for (const auto& object : rs.objects)
        if (object.mesh && subject(object.name)) look(object.mesh->positions);
    for (const auto& set : rs.spheres) look(set.centers);
    for (const auto& imp : rs.implicits) look(imp.particles);
    Json& out = manifest_.stage_data(kRender)["frames_out_of_view"];
    if (!out.is_array()) out = Json::array();
    const auto listed = std::find(out.begin(), out.end(), frame);
    if (seen || !any) {
        if (listed != out.end()) out.erase(listed);
        return;
    }
    log::warn(
        "render: frame {}: no liquid or solid is in the camera's view; move the camera or "
        "follow an object with render.camera.track",
        frame);
    if (listed == out.end()) out.push_back(frame);
}

void Shot::render(const StageOptions& o) {
    const int last = last_frame(o);
    lock_stage(kRender, FileLock::Mode::shared);
    const auto names = fluids();
    const auto out_dir = dir_ / "render";
    ensure_directory(out_dir);
    manifest_.begin_frame_stage(kRender);
    render::RenderParams rp = render_params_;
    // Every object's material as the renderer uses it, for tools that rebuild the shot
    // elsewhere (tools/blender/import_tide.py).
    // Saved when they change (also when every frame is up to date), not on every call: the
    // follower calls this stage once a frame.
    Json used = Json::object();
    for (const auto& name : names) used[name] = material_json(rp.material_for(name, false));
    for (const auto& name : solids()) used[name] = material_json(rp.material_for(name, false));
    const Json* recorded = manifest_.stage_data_if(kRender);
    if (!recorded || recorded->value("materials", Json()) != used) {
        manifest_.stage_data(kRender)["materials"] = used;
        manifest_.save();
    }
    rp.settings.threads = ThreadLimit::active();  // llvmpipe follows --threads
    rp.settings.shutter_seconds = rp.shutter / scene_.time.fps;
    rp.settings.frame_seconds = 1 / scene_.time.fps;

    std::string environment_hash;  // the sky image is an input of every frame
    if (!rp.environment_image.empty()) {
        const auto file = scene_.dir / rp.environment_image;
        if (!std::filesystem::exists(file))
            throw IoError(scene_.file.string() + ": /render/environment_image: " + file.string() +
                          " does not exist");
        environment_hash = hash_file(file);
    }
    const CameraPath camera_path = track_camera(rp.camera, o.first, last);
    std::unique_ptr<render::Backend> backend;
    Progress silent;
    Progress& progress = o.progress ? *o.progress : silent;
    progress.begin("render", last - o.first + 1);
    for (int f = o.first; f <= last; ++f) {
        check_interrupt(progress, "render", f - o.first);
        record_failure(manifest_, kRender, f, [&] {
            std::string inputs =
                render_key_ + environment_hash + (implicit_surface() ? surface_key_ : "");
            std::vector<std::filesystem::path> mesh_files;
            // The liquids: their surfaces, or in the particle view the simulation's particles.
            const auto particle_file = frame_path(dir_ / "sim", "particles", f, "ply");
            const bool from_particles = rp.particles || implicit_surface();
            if (from_particles) {
                if (!std::filesystem::exists(particle_file))
                    throw IoError(particle_file.string() + ": missing; run `tide-sim` for frame " +
                                  std::to_string(f) + " first");
                inputs += hash_file(particle_file);
            }
            for (const auto& n : names) {
                if (from_particles) break;
                auto file = frame_path(dir_ / "surface", n, f, "ply");
                if (!std::filesystem::exists(file))
                    throw IoError(file.string() + ": missing; run `tide-surface` for frame " +
                                  std::to_string(f) + " first");
                inputs += hash_file(file);
                mesh_files.push_back(file);
            }
            const auto solid_names = solids();
            for (const auto& n : solid_names) {
                auto file = frame_path(dir_ / "sim", "solid_" + n, f, "ply");
                if (!std::filesystem::exists(file))
                    throw IoError(file.string() + ": missing; run `tide-sim` for frame " +
                                  std::to_string(f) + " first");
                inputs += hash_file(file);
                mesh_files.push_back(file);
            }
            const Vec3 camera_offset = camera_path.offset(f);
            char offset_text[96];
            std::snprintf(offset_text, sizeof offset_text, "%.9g %.9g %.9g",
                          double(camera_offset.x()), double(camera_offset.y()),
                          double(camera_offset.z()));
            inputs = hash_string(inputs + offset_text);
            const auto png = frame_path(out_dir, "frame", f, "png");
            auto done = manifest_.frame(kRender, f);
            if (!o.force && done && done->inputs == inputs && std::filesystem::exists(png)) {
                keep_frame(kRender, f, *done, render_key_);
                progress.frame(f - o.first + 1, "up to date");
                return;
            }
            Timer timer;
            if (!backend) backend = render::make_backend(rp.backend);
            if (!render_assets_loaded_) {  // once per Shot: the follower renders frame by frame
                if (rp.draw_obstacles) obstacle_meshes_ = mesh_obstacles(obstacles_, scene_.domain);
                if (!rp.environment_image.empty())
                    environment_ = read_environment(scene_.dir / rp.environment_image);
                render_assets_loaded_ = true;
            }
            obstacles_.set_time(frame_time(f));
            std::vector<TriangleMesh> meshes;
            for (const auto& file : mesh_files) meshes.push_back(read_mesh_ply(file));
            render::RenderScene rs = rp.scene();
            rs.camera.eye += camera_offset;
            rs.camera.look_at += camera_offset;
            rs.environment = environment_.rgb.empty() ? nullptr : &environment_;
            // Liquids (marching cubes meshes are closed) or their particles, then the solids'
            // closed surfaces.
            const std::size_t liquid_meshes = from_particles ? 0 : names.size();
            std::vector<std::unique_ptr<ImplicitLiquid>> fields;
            if (from_particles && !rp.particles) {
                // Kim 2000's implicit layer over each fluid's particles, clipped by the obstacles.
                const ParticleSet all = read_particles_ply(particle_file);
                for (std::size_t p = 0; p < names.size(); ++p) {
                    const ParticleSet fluid = fluid_particles(all, p);
                    const auto& radius = fluid.scalar("radius");
                    Real r = 0;
                    for (Real x : radius) r += x / Real(radius.size());
                    render::ImplicitObject imp{
                        names[p], nullptr, {}, rp.material_for(names[p], false)};
                    for (const Vec3& x : fluid.position) imp.particles.push_back(x.cast<float>());
                    if (fluid.size() > 0) {
                        fields.push_back(std::make_unique<ImplicitLiquid>(
                            fluid.position, r, surface_params_.implicit, &obstacles_));
                        imp.field = fields.back().get();
                    }
                    rs.implicits.push_back(std::move(imp));
                }
            } else if (rp.particles) {
                const ParticleSet all = read_particles_ply(particle_file);
                for (std::size_t p = 0; p < names.size(); ++p) {
                    const ParticleSet fluid = fluid_particles(all, p);
                    render::SphereSet set{names[p], {}, {}, rp.material_for(names[p], false), {}};
                    const auto& radius = fluid.scalar("radius");
                    const std::vector<Vec3>* velocity =
                        fluid.has_vector("v") ? &fluid.vector("v") : nullptr;
                    for (std::size_t i = 0; i < fluid.size(); ++i) {
                        set.centers.push_back(fluid.position[i].cast<float>());
                        set.radii.push_back(float(radius[i]));
                        if (velocity) set.velocities.push_back((*velocity)[i].cast<float>());
                    }
                    rs.spheres.push_back(std::move(set));
                }
            }
            for (std::size_t p = 0; p < liquid_meshes; ++p)
                rs.objects.push_back({names[p], &meshes[p], rp.material_for(names[p], false),
                                      /*closed=*/true});
            for (std::size_t q = 0; q < solid_names.size(); ++q)
                rs.objects.push_back({solid_names[q], &meshes[liquid_meshes + q],
                                      rp.material_for(solid_names[q], false), /*closed=*/true});
            // (a static obstacle's mesh is drawn as made; a moving one's posed copy, an animated
            // one's pose of the frame)
            std::vector<TriangleMesh> posed(obstacle_meshes_.size());
            for (std::size_t i = 0; i < obstacle_meshes_.size(); ++i) {
                if (obstacle_meshes_[i].empty()) continue;
                const TriangleMesh* mesh = &obstacle_meshes_[i];
                if (const auto* moving = dynamic_cast<const MovingObstacle*>(&obstacles_[i])) {
                    posed[i] = posed_mesh(obstacle_meshes_[i], *moving, frame_time(f),
                                          rp.settings.shutter_seconds);
                    mesh = &posed[i];
                } else if (dynamic_cast<const AnimatedMeshObstacle*>(&obstacles_[i])) {
                    posed[i] = exact_obstacle_mesh(obstacles_[i]);
                    mesh = &posed[i];
                }
                rs.objects.push_back({obstacles_[i].name(), mesh,
                                      rp.material_for(obstacles_[i].name(), true),
                                      /*closed=*/true});
            }
            std::erase_if(rs.objects, [](const render::Object& o) { return !o.material.visible; });
            std::erase_if(rs.spheres,
                          [](const render::SphereSet& s) { return !s.material.visible; });
            std::erase_if(rs.implicits,
                          [](const render::ImplicitObject& s) { return !s.material.visible; });
            warn_if_nothing_in_view(rs, rp.settings, f);
            const Image image = backend->render(rs, rp.settings);
            if (rp.exr || !rp.aovs.empty()) write_frame_exr(*backend, rp, out_dir, f);
            write_png(png, image);
            manifest_.set_frame(kRender, f,
                                {inputs, hash_file(png), timer.seconds(), {}, render_key_});
            manifest_.save();
            progress.frame(f - o.first + 1, backend->summary());
        });
    }
    progress.end();
}

void Shot::write_frame_exr(const render::Backend& backend, const render::RenderParams& rp,
                           const fs::path& out_dir, int frame) const {
    // The beauty as R, G, B and each layer asked for under the names compositors read:
    // albedo.R/G/B and N.X/Y/Z (Arnold's), Z and id (OpenEXR's standard channel names),
    // motion.u/v (Nuke's motion layer).
    // (the preview and the clay view have neither film nor layers: a final preset's layers
    // are left out of its preview, with a warning, but `exr` asked for the film itself)
    const render::LinearImage* linear = backend.linear();
    const render::FeatureLayers* layers = backend.features();
    if (!layers && !rp.aovs.empty() && !warned_no_layers_.exchange(true))
        log::warn(
            "{}: /render/aovs: the {} backend{} has no feature layers; frames are "
            "written without them (use backend embree, view path)",
            scene_.file.string(), rp.backend, rp.settings.path_trace ? "" : "'s clay view");
    if (!linear) {
        if (!rp.exr) return;
        throw ConfigError(scene_.file.string() + ": /render/exr: backend '" + rp.backend +
                          "' has no linear film; use backend embree");
    }
    if (!layers && !rp.exr) return;
    const float* rgb = linear->rgb.data();
    std::vector<ExrChannel> channels{{"R", rgb, 3}, {"G", rgb + 1, 3}, {"B", rgb + 2, 3}};
    // A layer's channels, interleaved in its buffer.
    auto add = [&](const std::vector<float>& layer, std::vector<std::string> names) {
        const int stride = int(names.size());
        for (int c = 0; c < stride; ++c)
            channels.push_back({std::move(names[std::size_t(c)]), layer.data() + c, stride});
    };
    if (layers)
        for (const std::string& aov : rp.aovs) {
            if (aov == "albedo") add(layers->albedo, {"albedo.R", "albedo.G", "albedo.B"});
            if (aov == "normal") add(layers->normal, {"N.X", "N.Y", "N.Z"});
            if (aov == "depth") add(layers->depth, {"Z"});
            if (aov == "object_id") add(layers->object_id, {"id"});
            if (aov == "motion") add(layers->motion, {"motion.u", "motion.v"});
        }
    write_exr(frame_path(out_dir, "frame", frame, "exr"), linear->width, linear->height,
              std::move(channels));
}

void Shot::keep_frame(const char* stage, int frame, FrameRecord record, const std::string& key) {
    // The inputs hash covers the key, so equal inputs were made with these parameters; a
    // record from before frames carried keys learns its key here.
    if (record.key == key) return;
    record.key = key;
    manifest_.set_frame(stage, frame, record);
    manifest_.save();
}

std::vector<int> Shot::frames_not_rendered() const {
    std::vector<int> frames;
    for (int f = 1; f <= scene_.time.frames; ++f)
        if (!manifest_.frame_current(kRender, f, render_key_) ||
            !std::filesystem::exists(frame_path(dir_ / "render", "frame", f, "png")))
            frames.push_back(f);
    return frames;
}

void Shot::encode_movie(const StageOptions& o) {
    if (!scene_.output.movie) return;
    lock_stage(kMovie, FileLock::Mode::exclusive);
    if (const auto missing = frames_not_rendered(); !missing.empty()) {
        log::info(
            "movie: not encoded: frames {} are not rendered with this run's render parameters",
            frame_spec(missing));
        return;
    }
    const std::string inputs = movie_inputs();
    const auto movie = dir_ / (scene_.name + ".mp4");
    const Json* m = manifest_.stage_data_if(kMovie);
    if (!o.force && m && m->value("inputs", "") == inputs && std::filesystem::exists(movie)) {
        log::info("movie: {} up to date", movie.string());
        return;
    }
    Timer timer;
    const auto tmp = dir_ / ("." + scene_.name + ".tmp.mp4");
    char fps[32];
    std::snprintf(fps, sizeof fps, "%g", double(scene_.time.fps));
    int status =
        run_command({"ffmpeg", "-y", "-loglevel", "error", "-framerate", fps, "-start_number", "1",
                     "-i", (dir_ / "render" / "frame_%04d.png").string(), "-vf",
                     "pad=ceil(iw/2)*2:ceil(ih/2)*2", "-c:v", "libx264", "-pix_fmt", "yuv420p",
                     "-crf", std::to_string(scene_.output.crf), tmp.string()});
    if (status == 127) throw IoError("ffmpeg not found; install it with: apt-get install ffmpeg");
    if (status != 0) {
        std::error_code ignore;
        std::filesystem::remove(tmp, ignore);
        throw IoError(movie.string() + ": ffmpeg failed with status " + std::to_string(status));
    }
    std::filesystem::rename(tmp, movie);
    manifest_.stage_data(kMovie) = {
        {"inputs", inputs}, {"file", movie.filename().string()}, {"wall_s", timer.seconds()}};
    manifest_.save();
    log::info("movie: {}", movie.string());
}

std::filesystem::path Shot::write_contact_sheet() const {
    constexpr int kFrames = 12, kColumns = 4, kCellWidth = 320;
    const int frames = scene_.time.frames;
    if (!frames_not_rendered().empty()) return {};
    // Frames spread evenly over the shot, the first and the last included.
    std::vector<SheetRow> rows;
    const int shown = std::min(kFrames, frames);
    for (int k = 0; k < shown; ++k) {
        const int f = shown > 1 ? 1 + k * (frames - 1) / (shown - 1) : 1;
        if (k % kColumns == 0) {
            rows.emplace_back();
            if (k == 0)
                rows.back().label =
                    scene_.name + (scene_.figure.empty() ? "" : "  (" + scene_.figure + ")");
        }
        rows.back().frames.push_back(read_png(frame_path(dir_ / "render", "frame", f, "png")));
        rows.back().captions.push_back("f " + std::to_string(f));
    }
    const auto file = dir_ / (scene_.name + "_sheet.png");
    write_png(file, contact_sheet(rows, kCellWidth));
    return file;
}

std::string Shot::movie_inputs() const {
    if (!frames_not_rendered().empty()) return "";
    std::string inputs = std::to_string(scene_.time.fps) + "/" + std::to_string(scene_.output.crf);
    for (int f = 1; f <= scene_.time.frames; ++f) inputs += manifest_.frame(kRender, f)->output;
    return hash_string(inputs);
}

WorkPlan Shot::plan(const StageOptions& o) const {
    const int last = last_frame(o);
    WorkPlan plan;
    plan.last = last;
    const bool sim_current = manifest_.stage_key(kSim) == sim_key_ && !o.force;
    int done = 0;
    while (sim_current && done < last && manifest_.frame(kSim, done + 1)) ++done;
    plan.sim_done = done;
    plan.sim_resume = done;
    if (done < last) {
        const auto ckpt_dir = dir_ / "sim" / "checkpoint";
        while (plan.sim_resume > 0 &&
               !std::filesystem::exists(ckpt_dir / checkpoint_name(plan.sim_resume)))
            --plan.sim_resume;
    }
    // Downstream frames: made from a frame about to be simulated, or not recorded as done with
    // the current parameters, or their file is gone. (The tasks still compare input hashes.)
    auto missing = [&](const char* stage, const std::string& key, int f,
                       const std::vector<std::filesystem::path>& files) {
        if (o.force || !manifest_.frame_current(stage, f, key)) return true;
        for (const auto& file : files)
            if (!std::filesystem::exists(file)) return true;
        return false;
    };
    const bool meshes = !implicit_surface() && !render_params_.particles;
    const auto fluid_names = fluids_if_known();
    plan.has_surface = meshes;
    for (int f = o.first; f <= last; ++f) {
        bool surface = false;
        if (meshes) {
            std::vector<std::filesystem::path> files;
            for (const auto& n : fluid_names)
                files.push_back(frame_path(dir_ / "surface", n, f, "ply"));
            surface = f > done || fluid_names.empty() || missing(kSurface, surface_key_, f, files);
            if (surface) plan.surface.push_back(f);
        }
        if (surface || f > done ||
            missing(kRender, render_key_, f, {frame_path(dir_ / "render", "frame", f, "png")}))
            plan.render.push_back(f);
    }
    if (scene_.output.movie) {
        const Json* m = manifest_.stage_data_if(kMovie);
        const std::string inputs = movie_inputs();
        plan.movie = o.force || !plan.render.empty() || inputs.empty() || !m ||
                     m->value("inputs", "") != inputs ||
                     !std::filesystem::exists(dir_ / (scene_.name + ".mp4"));
    }
    return plan;
}

void Shot::run_all(const StageOptions& o) {
    lock_shot(FileLock::Mode::exclusive);
    if (o.force) {
        simulate(o);  // every stage redoes every frame: nothing to make beside the simulation
    } else {
        {
            FrameFollower follower(*this, o);
            StageOptions sim = o;
            sim.frame_simulated = [&](int f) { follower.simulated(f); };
            simulate(sim);
        }
        reload_manifest();  // the frames the follower recorded after the simulation's last
    }
    surface(o);
    render(o);
    encode_movie(o);
    if (const auto sheet = write_contact_sheet(); !sheet.empty())
        log::info("contact sheet: {}", sheet.string());
    log::info(
        "frames: {}; `tide report {}` writes {} (movie, sheet and plots in one page); `tide "
        "serve {}` shows a shot live while it runs",
        (dir_ / "render" / "frame_%04d.png").string(), dir_.string(),
        (dir_ / "report.html").string(), dir_.string());
}

}  // namespace tide::pipelines
