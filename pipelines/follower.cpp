#include "pipelines/follower.h"

#include <sched.h>
#include <sys/resource.h>
#include <sys/syscall.h>
#include <tbb/task_arena.h>
#include <unistd.h>

#include <algorithm>

namespace tide::pipelines {
namespace {

/// Below the simulation's priority where SCHED_IDLE is refused.
constexpr int kFollowerNice = 10;

}  // namespace

FrameFollower::FrameFollower(const Shot& shot, const StageOptions& options)
    : worker_(shot.worker()), options_(options), last_(shot.last_frame(options)) {
    options_.frame_simulated = nullptr;
    thread_ = std::thread([this] { run(); });
}

FrameFollower::~FrameFollower() {
    {
        std::lock_guard lock(mutex_);
        stop_ = true;
    }
    wake_.notify_all();
    thread_.join();
}

void FrameFollower::simulated(int frame) {
    {
        std::lock_guard lock(mutex_);
        simulated_ = std::max(simulated_, frame);
    }
    wake_.notify_all();
}

void FrameFollower::run() {
    // Linux schedules each thread on its own; the renderer's threads (llvmpipe) inherit the
    // policy. SCHED_IDLE runs only where the simulation leaves a core idle.
    sched_param idle{};
    if (sched_setscheduler(0, SCHED_IDLE, &idle) != 0)
        setpriority(PRIO_PROCESS, static_cast<id_t>(syscall(SYS_gettid)), kFollowerNice);
    // One slot: the surfacer's and renderer's parallel loops run on this thread alone instead
    // of taking the simulation's TBB workers.
    tbb::task_arena arena(1, 1);
    const int lookahead = worker_->render_lookahead();
    Progress quiet;  // the stages' own lines would cut into the simulation's
    for (int f = options_.first; f <= last_; ++f) {
        {
            std::unique_lock lock(mutex_);
            // A tracking camera averages over frames ahead: render once they are simulated too.
            const int needed = std::min(last_, f + lookahead);
            wake_.wait(lock, [&] { return stop_ || simulated_ >= needed; });
            if (stop_) return;
        }
        if (options_.progress && options_.progress->cancelled()) return;
        bool made = false;
        arena.execute([&] { made = make_frame(f, quiet); });
        if (!made) return;
        int rendered = 0;
        {
            std::lock_guard lock(mutex_);
            rendered = ++rendered_;
        }
        if (options_.progress)
            options_.progress->beside("rendered", rendered, last_ - options_.first + 1);
    }
}

bool FrameFollower::make_frame(int frame, Progress& quiet) {
    StageOptions one = options_;
    one.first = one.last = frame;
    one.progress = &quiet;
    try {
        worker_->reload_manifest();  // the simulation's newest records
        if (!worker_->implicit_surface()) worker_->surface(one);
        worker_->render(one);
        return true;
    } catch (const std::exception&) {
        // Recorded as failed in the manifest; the stages after the simulation try the frame
        // again and report the error if it stays.
        return false;
    }
}

}  // namespace tide::pipelines
