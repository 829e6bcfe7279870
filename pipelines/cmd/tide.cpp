// tide: the driver. Chains the stages, lists presets, validates scenes, reports on shots.
#include <cstdio>

#include "core/log.h"
#include "pipelines/cli.h"
#include "pipelines/info.h"

int main(int argc, char** argv) {
    using namespace tide::pipelines;
    CLI::App app{"tide: liquid simulation, surfacing and rendering of image sequences", "tide"};
    app.require_subcommand(1);
    app.footer(help_footer("tide"));

    CommonOptions run_options;
    auto* run = app.add_subcommand("run", "simulate, surface, render and encode a shot");
    add_common_options(*run, run_options);

    CommonOptions validate_options;
    auto* validate = app.add_subcommand("validate", "check a scene strictly and print it resolved");
    add_common_options(*validate, validate_options);

    app.add_subcommand("list", "list the presets with one-line descriptions");

    CommonOptions params_options;
    auto* params = app.add_subcommand("params", "every parameter of a scene: default, range, unit");
    add_common_options(*params, params_options);

    std::string shot_dir;
    auto* info =
        app.add_subcommand("info", "state of a shot: frames done per stage, wall time, movie");
    info->add_option("shot", shot_dir, "shot folder (e.g. shots/falling_balls)")->required();

    CLI11_PARSE(app, argc, argv);
    return run_guarded("tide", [&] {
        if (run->parsed()) {
            Session session(run_options);
            session.shot.run_all(session.stage);
        } else if (validate->parsed()) {
            Session session(validate_options);
            std::printf("%s\n", session.shot.resolved().dump(2).c_str());
        } else if (params->parsed()) {
            Session session(params_options);
            std::printf("%s", params_markdown(session.shot.params()).c_str());
        } else if (info->parsed()) {
            std::printf("%s", describe_shot(shot_dir).c_str());
        } else {
            for (const auto& p : list_presets())
                std::printf("%-24s %s\n", p.name.c_str(), p.description.c_str());
        }
    });
}
