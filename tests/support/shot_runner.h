#pragma once
/// Running tide's executables from tests as a user would, and comparing the shots they make.
#include <sys/wait.h>
#include <unistd.h>

#include <cstdlib>
#include <map>
#include <string>

#include "core/files.h"

namespace tide::test {

inline const std::string kBin = TIDE_BIN_DIR;
inline const std::string kTiny = std::string(TIDE_TEST_DATA) + "/tiny.json";
inline const std::string kTinyMac = std::string(TIDE_TEST_DATA) + "/tiny_mac.json";
inline const std::string kTinyPaddle = std::string(TIDE_TEST_DATA) + "/tiny_paddle.json";

inline fs::path temp_dir(const std::string& name) {
    fs::path d = fs::temp_directory_path() / ("tide_e2e_" + name + "_" + std::to_string(getpid()));
    fs::remove_all(d);
    fs::create_directories(d);
    return d;
}

struct Result {
    int code;
    std::string err;
    std::string out;
};

/// Runs a tide executable with the given arguments, capturing stdout and stderr.
inline Result run(const std::string& program, const std::string& args, bool stage = true) {
    const fs::path base = fs::temp_directory_path() / ("tide_e2e_" + std::to_string(getpid()));
    const fs::path out = base.string() + ".out", err = base.string() + ".err";
    std::string cmd = kBin + "/" + program + " " + args + (stage ? " --progress none" : "") + " >" +
                      out.string() + " 2>" + err.string();
    int status = std::system(cmd.c_str());
    return {WIFEXITED(status) ? WEXITSTATUS(status) : -1, read_text_file(err), read_text_file(out)};
}

/// Whether `program` is on the PATH (chromium, blender: tests that need them skip without).
inline bool have(const std::string& program) {
    return std::system(("command -v " + program + " >/dev/null 2>&1").c_str()) == 0;
}

/// Every produced file (stages' outputs and checkpoints) with its content hash.
inline std::map<std::string, std::string> shot_files(const fs::path& shot) {
    std::map<std::string, std::string> files;
    for (const char* stage : {"sim", "surface", "render"})
        for (auto& e : fs::recursive_directory_iterator(shot / stage))
            if (e.is_regular_file())
                files[fs::relative(e.path(), shot).string()] = hash_file(e.path());
    return files;
}

}  // namespace tide::test
