// libFuzzer target: see inputs.h (manifest_input) for what one input goes through.
#include <cstdlib>

#include "tools/fuzz/inputs.h"

extern "C" int LLVMFuzzerInitialize(int*, char***) {
    // `tide status` asks scontrol about recorded jobs; fuzzed job ids should not start it.
    setenv("PATH", "/nonexistent", 1);
    return 0;
}

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
    tide::fuzz::manifest_input(data, size);
    return 0;
}
