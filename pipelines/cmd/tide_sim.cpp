// tide-sim: one stage of the pipeline, the same library call the driver makes.
#include "pipelines/cli.h"

int main(int argc, char** argv) {
    return tide::pipelines::stage_main(
        argc, argv, "tide-sim", "Simulates a scene: writes sim/particles_%04d.ply and checkpoints.",
        &tide::pipelines::Shot::simulate);
}
