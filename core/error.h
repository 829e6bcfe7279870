#pragma once
/// Typed errors. Library code throws these; only mains turn them into a one-line message and
/// a non-zero exit code (see pipelines/cmd).
#include <stdexcept>
#include <string>

namespace tide {

class Error : public std::runtime_error {
  public:
    using std::runtime_error::runtime_error;
};

/// A scene file, a `--set` override or a command-line value is wrong (exit code 2).
class ConfigError : public Error {
  public:
    using Error::Error;
};

/// A file could not be read or written (exit code 3).
class IoError : public Error {
  public:
    using Error::Error;
};

/// A simulation produced non-finite or runaway values (exit code 4).
class NumericalError : public Error {
  public:
    using Error::Error;
};

/// Exit codes used by every executable, so scripts can tell failures apart.
enum ExitCode : int {
    kExitOk = 0,
    kExitConfig = 2,
    kExitIo = 3,
    kExitNumerical = 4,
    kExitOther = 1
};

}  // namespace tide
