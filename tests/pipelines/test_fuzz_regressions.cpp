// Every input a fuzzer ever crashed on (tests/data/fuzz/<target>/, see tools/fuzz/run.sh)
// goes through the same reader again, in every build: it must now be accepted or refused
// with tide's own one-line error. A crash, a sanitizer report or a foreign exception fails.
#include <gtest/gtest.h>

#include "tools/fuzz/inputs.h"

namespace tide {
namespace {

template <class Reader>
int replay(const std::string& target, Reader&& reader) {
    const fs::path dir = fs::path(TIDE_TEST_DATA) / "fuzz" / target;
    int replayed = 0;
    for (const auto& e : fs::directory_iterator(dir)) {
        if (!e.is_regular_file() || e.path().filename().string().starts_with(".")) continue;
        const std::string bytes = read_text_file(e.path());
        SCOPED_TRACE(e.path().string());
        EXPECT_NO_THROW(reader(reinterpret_cast<const std::uint8_t*>(bytes.data()), bytes.size()));
        ++replayed;
    }
    return replayed;
}

TEST(FuzzRegressions, SceneInputsAreAcceptedOrRefusedCleanly) {
    EXPECT_GT(replay("scene", fuzz::scene_input), 0);
}

TEST(FuzzRegressions, PlyInputsAreAcceptedOrRefusedCleanly) {
    EXPECT_GT(replay("ply", fuzz::ply_input), 0);
}

TEST(FuzzRegressions, ManifestInputsAreAcceptedOrRefusedCleanly) {
    EXPECT_GT(replay("manifest", fuzz::manifest_input), 0);
}

}  // namespace
}  // namespace tide
