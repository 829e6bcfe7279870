// tide-render: one stage of the pipeline, the same library call the driver makes.
#include "pipelines/cli.h"

int main(int argc, char** argv) {
    return tide::pipelines::stage_main(argc, argv, "tide-render",
                                       "Renders surfaced frames: writes render/frame_%04d.png.",
                                       &tide::pipelines::Shot::render);
}
