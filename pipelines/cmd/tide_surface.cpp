// tide-surface: one stage of the pipeline, the same library call the driver makes.
#include "pipelines/cli.h"

int main(int argc, char** argv) {
    return tide::pipelines::stage_main(
        argc, argv, "tide-surface",
        "Turns simulated particles into meshes: writes surface/<fluid>_%04d.ply.",
        &tide::pipelines::Shot::surface);
}
