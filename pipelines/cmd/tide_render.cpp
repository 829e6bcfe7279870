// tide-render: one stage of the pipeline, the same library call the driver makes.
#include "pipelines/cli.h"

int main(int argc, char** argv) {
    using namespace tide::pipelines;
    CLI::App app{"Renders surfaced frames: writes render/frame_%04d.png.", "tide-render"};
    CommonOptions options;
    add_common_options(app, options);
    app.footer(help_footer("tide-render"));
    CLI11_PARSE(app, argc, argv);
    return run_guarded("tide-render", [&] {
        Session session(options);
        session.shot.render(session.stage);
    });
}
