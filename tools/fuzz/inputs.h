#pragma once
/// What each fuzz target does with one input. The regression tests
/// (tests/pipelines/test_fuzz_regressions.cpp) replay every input the fuzzers ever crashed on
/// through the same functions, so a crash found stays fixed.
///
/// An input is accepted, or refused with one of tide's own errors (the one-line message a
/// user sees); anything else (a crash, a sanitizer report, a foreign exception such as a raw
/// JSON library error) escapes and is a finding.
#include <unistd.h>

#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

#include "core/error.h"
#include "core/files.h"
#include "core/log.h"
#include "core/ply.h"
#include "pipelines/info.h"
#include "pipelines/manifest.h"
#include "pipelines/report.h"
#include "pipelines/scene.h"
#include "pipelines/shot.h"

namespace tide::fuzz {

/// A scratch folder of this process: in /dev/shm where there is one, since every input goes
/// through a file, as a user's does.
inline std::filesystem::path scratch() {
    // Removed when the process exits (a static object's destructor).
    static const struct Scratch {
        std::filesystem::path dir;
        Scratch() {
            const std::filesystem::path base = std::filesystem::exists("/dev/shm")
                                                   ? "/dev/shm"
                                                   : std::filesystem::temp_directory_path();
            dir = base / ("tide_fuzz_" + std::to_string(getpid()));
            std::filesystem::create_directories(dir);
            setup_logging(Verbosity::quiet);
        }
        ~Scratch() {
            std::error_code ignore;
            std::filesystem::remove_all(dir, ignore);
        }
    } scratch;
    return scratch.dir;
}

inline void write_input(const std::filesystem::path& file, const std::uint8_t* data,
                        std::size_t size) {
    std::filesystem::create_directories(file.parent_path());
    write_text_atomic(file, std::string(reinterpret_cast<const char*>(data), size));
}

/// Runs `body`, letting only tide's own errors end it quietly.
template <class Body>
void expect_tide_errors_only(Body&& body) {
    try {
        body();
    } catch (const Error&) {
    }
}

/// A scene: JSON text, then optionally a line "--set" and one path=value override per line.
/// Read as `tide validate` reads it: every block strictly, the simulation set up. A small
/// memory budget keeps a fuzzed particle count from taking the machine.
inline void scene_input(const std::uint8_t* data, std::size_t size) {
    std::string text(reinterpret_cast<const char*>(data), size);
    std::vector<std::string> sets;
    if (auto p = text.find("\n--set\n"); p != std::string::npos) {
        std::string rest = text.substr(p + 7);
        text.resize(p);
        for (std::size_t b = 0; b <= rest.size();) {
            std::size_t e = rest.find('\n', b);
            if (e == std::string::npos) e = rest.size();
            if (e > b) sets.push_back(rest.substr(b, e - b));
            b = e + 1;
        }
    }
    sets.push_back("limits.memory_gb=0.25");
    const auto file = scratch() / "scene" / "scene.json";
    write_input(file, reinterpret_cast<const std::uint8_t*>(text.data()), text.size());
    expect_tide_errors_only([&] {
        pipelines::Shot shot(pipelines::load_scene(file.string(), sets), scratch() / "shot");
        (void)shot.resolved().dump();
        (void)shot.warnings();
    });
}

/// A PLY file, read both as a particle cache and as a mesh.
inline void ply_input(const std::uint8_t* data, std::size_t size) {
    const auto file = scratch() / "input.ply";
    write_input(file, data, size);
    expect_tide_errors_only([&] { (void)read_particles_ply(file); });
    expect_tide_errors_only([&] { (void)read_mesh_ply(file); });
}

/// A shot's manifest.json: loaded, queried, reported by `tide status` and saved back.
inline void manifest_input(const std::uint8_t* data, std::size_t size) {
    const auto dir = scratch() / "manifest";
    std::filesystem::remove_all(dir);
    write_input(dir / "manifest.json", data, size);
    expect_tide_errors_only([&] {
        pipelines::Manifest m(dir);
        for (const char* stage : {"simulate", "surface", "render", "movie"}) {
            (void)m.frames_done(stage);
            (void)m.stage_key(stage);
            for (int f = 0; f < 4; ++f) (void)m.frame(stage, f);
        }
        m.set_frame("render", 1, {"i", "o", 1});
        m.save();
    });
    write_input(dir / "manifest.json", data, size);
    expect_tide_errors_only([&] { (void)pipelines::describe_shot(dir); });
    write_input(dir / "manifest.json", data, size);
    expect_tide_errors_only([&] { (void)pipelines::write_report(dir); });
}

}  // namespace tide::fuzz
