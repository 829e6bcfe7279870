// tide-sim: one stage of the pipeline, the same library call the driver makes.
#include "pipelines/cli.h"

int main(int argc, char** argv) {
    using namespace tide::pipelines;
    CLI::App app{"Simulates a scene: writes sim/particles_%04d.ply and checkpoints.", "tide-sim"};
    CommonOptions options;
    add_common_options(app, options);
    app.footer(help_footer("tide-sim"));
    CLI11_PARSE(app, argc, argv);
    return run_guarded("tide-sim", [&] {
        Session session(options);
        session.shot.simulate(session.stage);
    });
}
