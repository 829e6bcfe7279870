#pragma once
/// `tide serve SHOT`: a live page of a shot while it runs, over HTTP on this machine: the
/// newest frame, the contact sheet so far, the plots so far and each stage's progress and
/// ETA, updating itself every second. It reads only what the stages have recorded, so it can
/// watch a local run, a farm's tasks or a finished shot alike.
#include <atomic>
#include <filesystem>
#include <functional>
#include <string>

#include "core/json_reader.h"

namespace tide::pipelines {

struct ServeOptions {
    std::string host = "127.0.0.1";  ///< the address to listen on; this machine only by default
    int port = 8765;                 ///< 0: any free port
};

/// What the page shows of the shot now: per stage frames done, failed and an ETA, the newest
/// rendered frame, how many frames are rendered, and whether a process is writing the shot.
Json live_status(const std::filesystem::path& shot_dir);

/// Serves the page until `stop` is set (checked a few times a second). `listening` receives
/// the page's address once the socket is bound. IoError when the address cannot be bound.
void serve_shot(const std::filesystem::path& shot_dir, const ServeOptions& options,
                const std::atomic<bool>& stop,
                const std::function<void(const std::string&)>& listening);

}  // namespace tide::pipelines
