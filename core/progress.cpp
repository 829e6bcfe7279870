#include "core/progress.h"

#include <unistd.h>

#include <cstdio>

namespace tide {
namespace {

using Clock = std::chrono::steady_clock;

std::string format_seconds(double s) {
    char buf[32];
    if (s >= 3600)
        std::snprintf(buf, sizeof buf, "%dh%02dm", int(s / 3600), int(s / 60) % 60);
    else if (s >= 60)
        std::snprintf(buf, sizeof buf, "%dm%02ds", int(s / 60), int(s) % 60);
    else
        std::snprintf(buf, sizeof buf, "%.1fs", s);
    return buf;
}

/// Shared frame counting and ETA; subclasses only format. Stages beside the main one report
/// from their own threads, so every call holds the lock.
class CountingProgress : public Progress {
  public:
    void begin(const std::string& stage, int total) override {
        std::lock_guard lock(mutex_);
        stage_ = stage;
        beside_.clear();  // what worked beside the last stage has stopped
        total_ = total;
        done_ = 0;
        substep_ = 0;
        start_ = Clock::now();
        show();
    }
    void frame(int done, const std::string& detail) override {
        std::lock_guard lock(mutex_);
        done_ = done;
        detail_ = detail;
        show();
    }
    void substep(int s) override {
        std::lock_guard lock(mutex_);
        substep_ = s;
        if (live()) show();
    }
    void end() override {
        std::lock_guard lock(mutex_);
        finish();
    }
    void beside(const std::string& stage, int done, int total) override {
        std::lock_guard lock(mutex_);
        show_beside(stage, done, total);
    }

  protected:
    virtual bool live() const { return false; }
    virtual void show() = 0;
    virtual void finish() {}
    virtual void show_beside(const std::string& stage, int done, int total) = 0;
    double elapsed() const { return std::chrono::duration<double>(Clock::now() - start_).count(); }
    std::string eta() const {
        if (done_ == 0) return "--";
        return format_seconds(elapsed() / done_ * (total_ - done_));
    }

    std::string stage_, detail_, beside_;
    int total_ = 0, done_ = 0, substep_ = 0;
    Clock::time_point start_;
    std::mutex mutex_;
};

class BarProgress final : public CountingProgress {
    bool live() const override { return true; }
    void show() override {
        auto now = Clock::now();
        if (done_ < total_ && substep_ > 0 && now - last_ < std::chrono::milliseconds(100)) return;
        last_ = now;
        const int width = 30;
        int filled = total_ > 0 ? width * done_ / total_ : width;
        std::string bar(filled, '#');
        bar.resize(width, '-');
        std::fprintf(stderr, "\r%-8s [%s] frame %d/%d  substep %d  %s  ETA %s%s\033[K",
                     stage_.c_str(), bar.c_str(), done_, total_, substep_, detail_.c_str(),
                     eta().c_str(), beside_.c_str());
        std::fflush(stderr);
    }
    void show_beside(const std::string& stage, int done, int total) override {
        if (done_ == total_) return;  // this stage's line is finished
        beside_ = "  | " + stage + " " + std::to_string(done) + "/" + std::to_string(total);
        last_ = {};
        show();
    }
    void finish() override {
        std::fprintf(stderr, "\n");
        std::fflush(stderr);
    }
    Clock::time_point last_{};
};

class PlainProgress final : public CountingProgress {
    void show() override {
        if (done_ == 0) {
            std::fprintf(stderr, "%s: %d frames\n", stage_.c_str(), total_);
        } else {
            std::fprintf(stderr, "%s: frame %d/%d %s (elapsed %s, ETA %s)\n", stage_.c_str(), done_,
                         total_, detail_.c_str(), format_seconds(elapsed()).c_str(), eta().c_str());
        }
        std::fflush(stderr);
    }
    void show_beside(const std::string& stage, int done, int total) override {
        std::fprintf(stderr, "%s: frame %d/%d beside the %s\n", stage.c_str(), done, total,
                     stage_.c_str());
        std::fflush(stderr);
    }
};

}  // namespace

std::unique_ptr<Progress> make_progress(ProgressStyle style) {
    if (style == ProgressStyle::automatic)
        style = isatty(STDERR_FILENO) ? ProgressStyle::bar : ProgressStyle::plain;
    switch (style) {
        case ProgressStyle::bar:
            return std::make_unique<BarProgress>();
        case ProgressStyle::plain:
            return std::make_unique<PlainProgress>();
        default:
            return std::make_unique<Progress>();
    }
}

}  // namespace tide
