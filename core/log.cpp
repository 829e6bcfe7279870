#include "core/log.h"

#include <spdlog/sinks/stdout_color_sinks.h>

namespace tide {

void setup_logging(Verbosity verbosity) {
    // Called again (a sweep runs one session per variant): keep the logger, update its level.
    auto logger = spdlog::get("tide");
    if (!logger) logger = spdlog::stderr_color_mt("tide");
    logger->set_pattern("[%n] %^%l%$: %v");
    logger->set_level(verbosity == Verbosity::quiet     ? spdlog::level::warn
                      : verbosity == Verbosity::verbose ? spdlog::level::debug
                                                        : spdlog::level::info);
    spdlog::set_default_logger(logger);
}

}  // namespace tide
