#pragma once
/// Child processes without a shell (arguments are passed as they are, never re-split).
#include <string>
#include <vector>

namespace tide::pipelines {

struct CommandResult {
    int status = 0;  ///< exit status; 127 when the program was not found, 128 on a signal
    std::string out;
    std::string err;
};

/// Runs `args` and waits; the child's output goes to this process's stdout and stderr.
int run_command(const std::vector<std::string>& args);

/// Runs `args` and waits, collecting its stdout and stderr.
CommandResult capture_command(const std::vector<std::string>& args);

/// `arg` quoted for a POSIX shell script (single quotes), unchanged when it needs none.
std::string shell_quote(const std::string& arg);

}  // namespace tide::pipelines
