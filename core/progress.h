#pragma once
/// Progress reporting and cancellation for long stages (OpenVDB's interrupter idea): stages
/// take a Progress&; the command line passes a terminal bar or plain lines, tests a silent one.
#include <atomic>
#include <chrono>
#include <memory>
#include <mutex>
#include <string>

namespace tide {

class Progress {
  public:
    virtual ~Progress() = default;
    /// A stage starts: `total` frames.
    virtual void begin(const std::string& stage, int total) {}
    /// Frame `done` of `total` is finished (1-based count); `detail` e.g. "substeps 12".
    virtual void frame(int done, const std::string& detail) {}
    /// Inside a frame: substep counter (for the bar only).
    virtual void substep(int substep) {}
    virtual void end() {}
    /// Another stage working beside this one (frames surfaced and rendered while the
    /// simulation runs) has `done` of `total` frames: shown with this stage's line. Callable
    /// from any thread.
    virtual void beside(const std::string& stage, int done, int total) {}

    /// Set by a signal handler or a caller; long loops check it between frames.
    void request_cancel() { cancelled_ = true; }
    bool cancelled() const { return cancelled_; }

  private:
    std::atomic<bool> cancelled_{false};
};

enum class ProgressStyle { automatic, bar, plain, none };

/// `automatic`: a bar on a terminal (stderr is a tty), plain lines otherwise.
std::unique_ptr<Progress> make_progress(ProgressStyle style);

}  // namespace tide
