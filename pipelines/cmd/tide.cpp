// tide: the driver. Chains the stages, lists presets, validates scenes, reports on shots.
#include <atomic>
#include <csignal>
#include <cstdio>

#include "core/log.h"
#include "pipelines/cli.h"
#include "pipelines/export.h"
#include "pipelines/farm.h"
#include "pipelines/info.h"
#include "pipelines/report.h"
#include "pipelines/reproduce.h"
#include "pipelines/serve.h"
#include "pipelines/sweep.h"

int main(int argc, char** argv) {
    using namespace tide::pipelines;
    CLI::App app{"tide: liquid simulation, surfacing and rendering of image sequences", "tide"};
    app.require_subcommand(1);
    app.footer(help_footer("tide"));

    CommonOptions run_options;
    FarmOptions farm_options;
    std::string farm = "local";
    auto* run = app.add_subcommand("run", "simulate, surface, render and encode a shot");
    add_common_options(*run, run_options);
    run->add_option("--farm", farm, "where the stages run: here, or as Slurm jobs")
        ->check(CLI::IsMember({"local", "slurm"}));
    add_farm_options(*run, farm_options);

    CommonOptions sweep_options;
    FarmOptions sweep_farm_options;
    std::string sweep_farm = "local";
    std::vector<std::string> vary;
    bool sheet_only = false;
    auto* sweep = app.add_subcommand(
        "sweep", "a shot per combination of varied values, and a sheet comparing them");
    add_common_options(*sweep, sweep_options);
    sweep->add_option("--vary", vary, "path=v1,v2,...: values to try (repeat for more axes)")
        ->required();
    sweep->add_option("--farm", sweep_farm, "run the variants here, or as a Slurm job array")
        ->check(CLI::IsMember({"local", "slurm"}));
    sweep->add_flag("--sheet-only", sheet_only, "only write the sheet from what is rendered");
    add_farm_options(*sweep, sweep_farm_options);

    ReproduceOptions repro;
    std::string repro_out = "shots/reproduce";
    auto* reproduce_cmd = app.add_subcommand(
        "reproduce", "run the papers' figures: movies, a contact sheet and a summary per figure");
    reproduce_cmd->add_option("figure", repro.target,
                              "a figure (see `tide reproduce --list`), a paper, or all");
    bool list_figures_flag = false;
    reproduce_cmd->add_flag("--list", list_figures_flag, "list the figures and their presets");
    reproduce_cmd->add_option("--quality", repro.quality, "preview (quick) or final (gallery)")
        ->check(CLI::IsMember({"preview", "final"}));
    reproduce_cmd->add_option("-o,--out", repro_out,
                              "shots and sheets go in OUT/<quality> (default: shots/reproduce)");
    reproduce_cmd->add_option("-s,--set", repro.sets, "override a value in every preset")
        ->take_all();
    reproduce_cmd->add_option("-j,--threads", repro.common.threads, "worker threads")
        ->check(CLI::Range(0, 1024));
    reproduce_cmd->add_flag("-q,--quiet", repro.common.quiet, "print warnings and errors only");
    reproduce_cmd->add_option("--progress", repro.common.progress, "progress display")
        ->check(CLI::IsMember({"auto", "bar", "plain", "none"}));

    CommonOptions movie_options;
    auto* movie = app.add_subcommand(
        "movie", "encode a shot's rendered frames into its movie and contact sheet");
    add_common_options(*movie, movie_options);

    CommonOptions validate_options;
    auto* validate = app.add_subcommand("validate", "check a scene strictly and print it resolved");
    add_common_options(*validate, validate_options);

    app.add_subcommand("list", "list the presets with one-line descriptions");

    CommonOptions params_options;
    auto* params = app.add_subcommand("params", "every parameter of a scene: default, range, unit");
    add_common_options(*params, params_options);

    std::string shot_dir;
    auto* status = app.add_subcommand(
        "status", "state of a shot: frames done, running, failed per stage, jobs, movie");
    status->alias("info");
    status->add_option("shot", shot_dir, "shot folder (e.g. shots/falling_balls)")->required();

    std::string report_dir;
    auto* report = app.add_subcommand(
        "report", "write SHOT/report.html: movie, contact sheet and plots over time, one file");
    report->add_option("shot", report_dir, "shot folder (e.g. shots/falling_balls)")->required();

    std::string serve_dir;
    ServeOptions serve_options;
    auto* serve = app.add_subcommand(
        "serve", "a live page of a shot while it runs: newest frame, sheet, plots, progress");
    serve->add_option("shot", serve_dir, "shot folder (e.g. shots/ball_in_tank)")->required();
    serve->add_option("--port", serve_options.port, "port to listen on (0: any free port)")
        ->check(CLI::Range(0, 65535));
    serve->add_option("--host", serve_options.host,
                      "address to listen on (default 127.0.0.1: this machine only)");

    std::string export_dir, export_frames, export_formats = "vtu,vdb";
    ExportOptions export_options;
    auto* export_cmd = app.add_subcommand(
        "export", "write a shot's particle caches as VTU (ParaView) and OpenVDB level sets");
    export_cmd->add_option("shot", export_dir, "shot folder (e.g. shots/egg_floor)")->required();
    export_cmd->add_option("--format", export_formats, "vtu, vdb or vtu,vdb")
        ->check(CLI::IsMember({"vtu", "vdb", "vtu,vdb", "vdb,vtu"}));
    export_cmd->add_option("-f,--frames", export_frames, "frame range A-B (default: all)");
    export_cmd
        ->add_option("--voxel-size", export_options.voxel_size,
                     "VDB voxel edge [m] (default: half the mean particle radius)")
        ->check(CLI::PositiveNumber);

    CLI11_PARSE(app, argc, argv);
    return run_guarded("tide", [&] {
        if (run->parsed() && farm == "slurm") {
            Session session(run_options);
            std::printf(
                "%s",
                submit_to_slurm(session.shot, run_options, session.stage, farm_options).c_str());
        } else if (run->parsed()) {
            Session session(run_options);
            for (const auto& w : session.shot.warnings()) tide::log::warn("{}", w);
            session.shot.run_all(session.stage);
        } else if (sweep->parsed()) {
            setup_logging(sweep_options.quiet ? tide::Verbosity::quiet : tide::Verbosity::normal);
            const Sweep plan = make_sweep(sweep_options, vary);
            if (sheet_only)
                std::printf("%s\n", write_sweep_sheet(plan).string().c_str());
            else if (sweep_farm == "slurm")
                std::printf("%s", submit_sweep_to_slurm(plan, sweep_farm_options).c_str());
            else
                run_sweep(plan);
        } else if (reproduce_cmd->parsed() && list_figures_flag) {
            for (const auto& f : list_figures()) {
                std::string presets;
                for (const auto& p : f.presets) presets += (presets.empty() ? "" : ", ") + p;
                std::printf("%-28s %s: %s\n", f.id.c_str(), f.figure.c_str(), presets.c_str());
            }
        } else if (reproduce_cmd->parsed()) {
            setup_logging(repro.common.quiet ? tide::Verbosity::quiet : tide::Verbosity::normal);
            repro.out = repro_out;
            std::printf("%s\n", reproduce(repro).string().c_str());
        } else if (movie->parsed()) {
            Session session(movie_options);
            session.shot.encode_movie(session.stage);
            session.shot.write_contact_sheet();
        } else if (validate->parsed()) {
            Session session(validate_options);
            for (const auto& w : session.shot.warnings()) tide::log::warn("{}", w);
            std::printf("%s\n", session.shot.resolved().dump(2).c_str());
        } else if (params->parsed()) {
            Session session(params_options);
            std::printf("%s", params_markdown(session.shot.params()).c_str());
        } else if (export_cmd->parsed()) {
            setup_logging(tide::Verbosity::normal);
            export_options.vtu = export_formats.find("vtu") != std::string::npos;
            export_options.vdb = export_formats.find("vdb") != std::string::npos;
            if (!export_frames.empty())
                std::tie(export_options.first, export_options.last) = parse_frames(export_frames);
            std::printf("%d frames in %s\n", export_shot(export_dir, export_options),
                        (std::filesystem::path(export_dir) / "export").string().c_str());
        } else if (serve->parsed()) {
            static std::atomic<bool> stop{false};
            for (int s : {SIGINT, SIGTERM}) std::signal(s, [](int) { stop = true; });
            serve_shot(serve_dir, serve_options, stop, [&](const std::string& address) {
                std::printf("tide: serving %s at %s (Ctrl-C stops)\n", serve_dir.c_str(),
                            address.c_str());
                std::fflush(stdout);
            });
        } else if (report->parsed()) {
            std::printf("%s\n", write_report(report_dir).string().c_str());
        } else if (status->parsed()) {
            std::printf("%s", describe_shot(shot_dir).c_str());
        } else {
            for (const auto& p : list_presets())
                std::printf("%-24s %s\n", p.name.c_str(), p.description.c_str());
        }
    });
}
