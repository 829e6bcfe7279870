#pragma once
/// Wall-clock timers and per-stage counters: a solver step times each named stage, benchmarks
/// and the manifest report the totals.
#include <chrono>
#include <map>
#include <string>

namespace tide {

class Timer {
  public:
    Timer() : start_(Clock::now()) {}
    double seconds() const { return std::chrono::duration<double>(Clock::now() - start_).count(); }
    void reset() { start_ = Clock::now(); }

  private:
    using Clock = std::chrono::steady_clock;
    Clock::time_point start_;
};

/// Accumulated seconds and call counts per named stage.
class StageTimers {
  public:
    struct Entry {
        double seconds = 0;
        long calls = 0;
    };

    /// Times the enclosing scope into stage `name`.
    class Scope {
      public:
        Scope(StageTimers& timers, const char* name) : timers_(timers), name_(name) {}
        ~Scope() { timers_.add(name_, timer_.seconds()); }

      private:
        StageTimers& timers_;
        const char* name_;
        Timer timer_;
    };

    Scope time(const char* name) { return Scope(*this, name); }
    void add(const std::string& name, double seconds) {
        auto& e = entries_[name];
        e.seconds += seconds;
        ++e.calls;
    }
    const std::map<std::string, Entry>& entries() const { return entries_; }
    /// Seconds spent in stage `name` (0 if it never ran).
    double seconds(const std::string& name) const {
        auto it = entries_.find(name);
        return it == entries_.end() ? 0.0 : it->second.seconds;
    }
    double total() const {
        double t = 0;
        for (const auto& [name, e] : entries_) t += e.seconds;
        return t;
    }
    void clear() { entries_.clear(); }

  private:
    std::map<std::string, Entry> entries_;
};

/// Peak resident set size of this process in MiB (from /proc/self/status; 0 if unknown).
double peak_rss_mib();
/// Physical memory of the machine in bytes (sysconf; 0 if unknown).
double physical_memory_bytes();

}  // namespace tide
