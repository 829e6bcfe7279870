#pragma once
/// Surfacing and rendering beside the simulation: each frame is surfaced and rendered as soon
/// as the simulation has written it, so the first picture of a shot is on disk long before
/// the simulation ends.
///
/// The follower works on one thread of its own, scheduled SCHED_IDLE (nice 10 where that is
/// refused) and in a TBB arena of one slot, so the simulation keeps the cores whenever it can
/// use them and the follower fills what it leaves idle (its serial parts, waits). What the
/// follower has not reached when the simulation ends, the ordinary stages do at full width;
/// they skip the frames it made, which are recorded like theirs.
///
/// Measured on ball_in_tank (96 frames, two cores): the first frame on disk after 4 s instead
/// of 229 s, the shot in 196 s instead of 283 s, the simulation's own time unchanged
/// (164.5 s against 164.6 s); at nice 10 the simulation lost 27 % to the follower.
#include <condition_variable>
#include <exception>
#include <memory>
#include <mutex>
#include <thread>

#include "pipelines/shot.h"

namespace tide::pipelines {

class FrameFollower {
  public:
    /// Starts following the frames options.first..last of `shot` (which holds the shot lock).
    FrameFollower(const Shot& shot, const StageOptions& options);
    /// Stops after the frame in hand.
    ~FrameFollower();
    FrameFollower(const FrameFollower&) = delete;
    FrameFollower& operator=(const FrameFollower&) = delete;

    /// Frames 1..frame are simulated and recorded.
    void simulated(int frame);

  private:
    void run();
    /// Surfaces and renders one frame; false when it failed (the stages after the simulation
    /// meet the same error and report it).
    bool make_frame(int frame, Progress& quiet);

    std::unique_ptr<Shot> worker_;
    StageOptions options_;
    int last_ = 0;
    std::mutex mutex_;
    std::condition_variable wake_;
    int simulated_ = 0;
    int rendered_ = 0;
    bool stop_ = false;
    std::thread thread_;
};

}  // namespace tide::pipelines
