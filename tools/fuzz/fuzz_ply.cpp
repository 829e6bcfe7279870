// libFuzzer target: see inputs.h (ply_input) for what one input goes through.
#include "tools/fuzz/inputs.h"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
    tide::fuzz::ply_input(data, size);
    return 0;
}
