#pragma once
/// Logging through spdlog: one named logger per process, to stderr, at a level set by the
/// command line (--quiet keeps warnings and errors only).
#include <spdlog/spdlog.h>

namespace tide {

enum class Verbosity { quiet, normal, verbose };

/// Configures the default spdlog logger (stderr, "[tide] level: message").
void setup_logging(Verbosity verbosity);

namespace log {
using spdlog::debug;
using spdlog::error;
using spdlog::info;
using spdlog::warn;
}  // namespace log

}  // namespace tide
