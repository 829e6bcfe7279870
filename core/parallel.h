#pragma once
/// Parallel loops over TBB with explicit grain sizes, and the process-wide thread limit that
/// `--threads` sets (a scoped object, not a global: tests can nest their own limits).
#include <tbb/blocked_range.h>
#include <tbb/global_control.h>
#include <tbb/parallel_for.h>

#include <cstddef>
#include <memory>

namespace tide {

/// Calls body(i) for i in [begin, end); iterations must be independent.
template <class Body>
void parallel_for(std::size_t begin, std::size_t end, Body&& body, std::size_t grain = 256) {
    if (begin >= end) return;
    tbb::parallel_for(tbb::blocked_range<std::size_t>(begin, end, grain),
                      [&](const tbb::blocked_range<std::size_t>& r) {
                          for (std::size_t i = r.begin(); i != r.end(); ++i) body(i);
                      });
}

/// Calls body(b, e) on disjoint sub-ranges covering [begin, end).
template <class Body>
void parallel_for_ranges(std::size_t begin, std::size_t end, Body&& body, std::size_t grain = 256) {
    if (begin >= end) return;
    tbb::parallel_for(tbb::blocked_range<std::size_t>(begin, end, grain),
                      [&](const tbb::blocked_range<std::size_t>& r) { body(r.begin(), r.end()); });
}

/// Limits TBB to `threads` workers while alive; 0 keeps the default (all cores, or the
/// process's CPU affinity mask).
class ThreadLimit {
  public:
    explicit ThreadLimit(int threads) {
        if (threads > 0)
            control_ = std::make_unique<tbb::global_control>(
                tbb::global_control::max_allowed_parallelism, std::size_t(threads));
    }
    static int active() {
        return int(tbb::global_control::active_value(tbb::global_control::max_allowed_parallelism));
    }

  private:
    std::unique_ptr<tbb::global_control> control_;
};

}  // namespace tide
