// tide-surface: one stage of the pipeline, the same library call the driver makes.
#include "pipelines/cli.h"

int main(int argc, char** argv) {
    using namespace tide::pipelines;
    CLI::App app{"Turns simulated particles into meshes: writes surface/<fluid>_%04d.ply.",
                 "tide-surface"};
    CommonOptions options;
    add_common_options(app, options);
    app.footer(help_footer("tide-surface"));
    CLI11_PARSE(app, argc, argv);
    return run_guarded("tide-surface", [&] {
        Session session(options);
        session.shot.surface(session.stage);
    });
}
