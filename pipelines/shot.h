#pragma once
/// A shot: a loaded scene, its output folder and manifest, and the stages that fill it.
///
///   <shot>/sim/particles_%04d.ply, sim/checkpoint/state_%04d.bin   (tide-sim)
///   <shot>/surface/<fluid>_%04d.ply                                 (tide-surface)
///   <shot>/render/frame_%04d.png                                    (tide-render)
///   <shot>/<name>.mp4, <name>_sheet.png, <shot>/manifest.json         (tide)
///
/// Each stage skips frames whose inputs are unchanged since they were made, and redoes
/// exactly the frames whose inputs changed. Every file is written atomically.
#include <atomic>
#include <filesystem>
#include <functional>
#include <map>
#include <memory>

#include "core/files.h"
#include "core/obstacles.h"
#include "core/progress.h"
#include "pipelines/manifest.h"
#include "pipelines/scene.h"
#include "render/render_params.h"
#include "solvers/simulation.h"
#include "surfacing/surfacer.h"

namespace tide::pipelines {

/// Thrown when a stage stops early on request (SIGINT, SIGTERM): everything finished so far
/// is complete on disk and the next run resumes from it.
class Interrupted : public Error {
  public:
    using Error::Error;
};

struct StageOptions {
    int first = 1;                 ///< first frame to produce
    int last = 0;                  ///< last frame; 0 = the scene's last
    bool force = false;            ///< recompute even frames that are up to date
    Progress* progress = nullptr;  ///< nullptr: silent
    /// Called by the simulation once frame N is on disk and recorded (frames 1..N are done).
    std::function<void(int)> frame_simulated;
};

/// What a run still has to make, from the manifest's records: the farm submits exactly this.
struct WorkPlan {
    int last = 0;              ///< last frame of the run
    int sim_done = 0;          ///< frames 1..sim_done are simulated with the current parameters
    int sim_resume = 0;        ///< the simulation restarts after this frame (its checkpoint)
    bool has_surface = false;  ///< false where the renderer reads the particles directly
    std::vector<int> surface;  ///< frames to surface
    std::vector<int> render;   ///< frames to render
    bool movie = false;        ///< the movie is to be encoded
    bool simulate() const { return sim_done < last; }
};

class Shot {
  public:
    /// Reads every block of the scene strictly (so a bad key fails before any work) and
    /// opens the manifest of `dir` (default: shots/<name>).
    Shot(Scene scene, std::filesystem::path dir);

    const Scene& scene() const { return scene_; }
    const std::filesystem::path& dir() const { return dir_; }
    Manifest& manifest() { return manifest_; }
    const Manifest& manifest() const { return manifest_; }
    /// The scene as read, every default filled in.
    const Json& resolved() const { return resolved_; }
    /// Every parameter the stages read, with type, default, valid range and doc (for
    /// `tide params` and scenes/README.md).
    const std::vector<ParamDoc>& params() const { return params_; }
    int last_frame(const StageOptions& o) const;
    /// The time frame f shows [s]: frame 1 is the start.
    Real frame_time(int f) const { return Real(f - 1) / scene_.time.fps; }
    /// Values that are valid but likely wrong, each with its JSON path and the reason
    /// (`tide validate` and `tide run` print them).
    std::vector<std::string> warnings() const;

    void simulate(const StageOptions& options);
    void surface(const StageOptions& options);
    void render(const StageOptions& options);
    /// Encodes render/frame_%04d.png into <name>.mp4 when all frames are rendered.
    void encode_movie(const StageOptions& options);
    /// Writes <shot>/<name>_sheet.png, twelve frames spread over the shot with their numbers,
    /// when every frame is rendered; returns its path, or empty.
    std::filesystem::path write_contact_sheet() const;
    /// Every stage: the simulation, each frame surfaced and rendered beside it as soon as it
    /// is simulated, then what is left of surfacing and rendering, the movie and the sheet.
    void run_all(const StageOptions& options);
    /// A second Shot of this scene and folder, for a thread of this process that works beside
    /// this one: it reads the scene as this one resolved it and shares the lock this one holds.
    std::unique_ptr<Shot> worker() const;
    /// Frames the renderer needs simulated beyond the one it renders (a tracking camera's
    /// averaging window reaches ahead).
    int render_lookahead() const;
    /// Reads manifest.json again (what other processes and threads have recorded).
    void reload_manifest() { manifest_ = Manifest(dir_); }
    /// Kim 2000's implicit layer: no meshes, the renderer ray traces the particles' field.
    bool implicit_surface() const { return surface_params_.method == "implicit_kim2000"; }
    /// What run_all(options) would still make (nothing it has made and recorded is redone).
    WorkPlan plan(const StageOptions& options) const;
    /// A fresh simulation of the scene, initialised (the simulate stage's, for tools).
    std::unique_ptr<solvers::Simulation> make_simulation() const;

    /// Creates the shot folder and takes its lock <shot>/.lock (once): exclusively for a whole
    /// run, so a second `tide run` of the shot is refused; shared by the stage processes, so
    /// a farm's tasks work side by side.
    void lock_shot(FileLock::Mode mode);

  private:
    /// `validate`: make a simulation once to check the scene (a worker skips it).
    Shot(Scene scene, std::filesystem::path dir, bool validate);
    /// The tracked camera's smoothed centroid per frame (empty: a fixed camera).
    struct CameraPath {
        std::vector<Vec3> smoothed;
        /// How far the camera has moved at `frame` since frame 1.
        Vec3 offset(int frame) const;
    };
    /// The path of a tracking camera for rendering frames first..last (it reads the sim files
    /// of those frames' averaging windows and of frame 1's).
    CameraPath track_camera(const render::Camera& camera, int first, int last) const;
    /// Warns, and lists the frame in the manifest's frames_out_of_view, when none of the
    /// scene's liquids and solids (meshes, spheres or implicit layers) is in the camera's view.
    void warn_if_nothing_in_view(const render::RenderScene& rs,
                                 const render::RenderSettings& settings, int frame);

    /// Also takes the stage's own lock: the simulation and the movie exclusively, surfacing
    /// and rendering shared (frame tasks of one stage run at once, each frame written
    /// atomically and recorded by a merging manifest save).
    void lock_stage(const std::string& stage, FileLock::Mode mode);
    /// Reads every block strictly into its schema: obstacles, simulation (validated by
    /// making one when `make` is set, else only read), surface and render parameters.
    void read_blocks(Schema& obstacles, Schema& sim, Schema& surface, Schema& render, bool make);
    std::vector<std::string> fluids() const;
    /// The fluids' names once a simulation has recorded them, else empty.
    std::vector<std::string> fluids_if_known() const;
    /// Hash of the rendered frames the movie is made of; "" until every frame is rendered.
    std::string movie_inputs() const;
    /// The frames of the shot not rendered with the current render parameters (or gone).
    std::vector<int> frames_not_rendered() const;
    /// An up-to-date frame of a frame stage: records its key where the record lacks it.
    void keep_frame(const char* stage, int frame, FrameRecord record, const std::string& key);
    /// render/frame_NNNN.exr: the linear beauty and the layers `render.aovs` lists.
    void write_frame_exr(const render::Backend& backend, const render::RenderParams& rp,
                         const std::filesystem::path& out_dir, int frame) const;
    /// Names of the simulated solids (their meshes are sim/solid_<name>_NNNN.ply).
    std::vector<std::string> solids() const;

    Scene scene_;
    std::filesystem::path dir_;
    Manifest manifest_;
    std::unique_ptr<FileLock> shot_lock_;
    bool lock_borrowed_ = false;  ///< a worker(): the Shot it came from holds the lock
    std::map<std::string, std::unique_ptr<FileLock>> stage_locks_;
    ObstacleSet obstacles_;
    solvers::SceneContext context_;
    surfacing::SurfaceParams surface_params_;
    render::RenderParams render_params_;
    /// The obstacles as drawn and the sky, made on the first frame rendered that needs them.
    std::vector<TriangleMesh> obstacle_meshes_;
    /// For tools outside tide (the Blender import, `tide export`): sim/obstacles.json lists
    /// the obstacles (name, mesh, motion: none, rigid or animated) and sim/obstacle_NAME.ply
    /// holds each one's mesh as written.
    void write_obstacle_meshes(const std::filesystem::path& sim_dir) const;
    /// When some obstacle moves, sim/obstacles_NNNN.json: each rigid one's matrix from its
    /// mesh as written to the scene (row-major 4 x 4), each animated mesh's posed mesh file.
    void write_obstacle_poses(const std::filesystem::path& sim_dir, int f) const;
    render::LinearImage environment_;
    bool render_assets_loaded_ = false;
    mutable std::atomic<bool> warned_no_layers_{false};  ///< /render/aovs without layers
    Json resolved_;
    std::vector<ParamDoc> params_;
    std::string sim_key_, surface_key_, render_key_;
};

/// A Markdown table of `params`: path, type, default, valid range, meaning and unit.
std::string params_markdown(const std::vector<ParamDoc>& params);

/// Default output folder of a scene: ./shots/<name>.
std::filesystem::path default_shot_dir(const Scene& scene);

}  // namespace tide::pipelines
