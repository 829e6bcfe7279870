#pragma once
/// Fixed-radius neighbour search on a uniform grid: points are sorted by cell (a parallel
/// sort of (cell, index) keys, so the order is deterministic), and a query visits the 27
/// cells around it. Exact: it finds every point within the radius, as brute force would.
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <vector>

#include "core/types.h"

namespace tide {

class NeighborGrid {
  public:
    /// Sorts `points` into cells of `cell_size` (the query radius, or a fraction of it).
    void build(const std::vector<Vec3>& points, Real cell_size);

    Real cell_size() const { return cell_size_; }
    /// Point indices in cell order; points of one cell are contiguous and ascending.
    const std::vector<std::uint32_t>& sorted() const { return sorted_; }

    /// Positions in sorted order: points_sorted()[s] is the point sorted()[s].
    const std::vector<Vec3>& points_sorted() const { return points_; }

    /// Calls f(j, distance_squared) for every point j with |x_j - p| <= radius (p itself
    /// included if it is one of the points). A radius up to cell_size() visits 27 cells; a
    /// larger one ceil(radius / cell_size()) cells each way (cells of half the radius visit
    /// 125 smaller cells, 42 % less volume than 27 cells of the radius).
    template <class F>
    void for_each_neighbor(const Vec3& p, Real radius, F&& f) const {
        for_each_neighbor_slot(p, radius, [&](std::uint32_t s, Real d2) { f(sorted_[s], d2); });
    }

    /// As for_each_neighbor, but passes the neighbour's slot in the sorted order (for callers
    /// that keep their per-point data in that order, for locality).
    template <class F>
    void for_each_neighbor_slot(const Vec3& p, Real radius, F&& f) const {
        if (sorted_.empty()) return;
        const Real r2 = radius * radius;
        const int reach = radius <= cell_size_ ? 1 : int(std::ceil(radius / cell_size_));
        Vec3i c = cell_of(p);
        // About a quarter of the candidates lie within the radius, a branch the CPU cannot
        // predict: they are filtered without a branch into a buffer, then visited in order.
        std::uint32_t slot[kBuffer];
        Real dist2[kBuffer];
        std::uint32_t found = 0;
        auto flush = [&] {
            for (std::uint32_t k = 0; k < found; ++k) f(slot[k], dist2[k]);
            found = 0;
        };
        for (int z = std::max(c.z() - reach, 0); z <= std::min(c.z() + reach, dims_.z() - 1); ++z)
            for (int y = std::max(c.y() - reach, 0); y <= std::min(c.y() + reach, dims_.y() - 1);
                 ++y) {
                int x0 = std::max(c.x() - reach, 0), x1 = std::min(c.x() + reach, dims_.x() - 1);
                if (x0 > x1) continue;
                // Cells of one row are contiguous in the sorted order: one range per row.
                std::size_t row = (std::size_t(z) * dims_.y() + y) * dims_.x();
                const std::uint32_t begin = cell_start_[row + x0], end = cell_start_[row + x1 + 1];
                for (std::uint32_t s0 = begin; s0 < end; s0 += kBuffer) {
                    const std::uint32_t s1 = std::min(end, s0 + kBuffer);
                    if (found + (s1 - s0) > kBuffer) flush();
                    for (std::uint32_t s = s0; s < s1; ++s) {
                        const Real d2 = (points_[s] - p).squaredNorm();
                        slot[found] = s;
                        dist2[found] = d2;
                        found += d2 <= r2;
                    }
                }
            }
        flush();
    }

  private:
    static constexpr std::uint32_t kBuffer = 256;  ///< candidates filtered before a visit
    Vec3i cell_of(const Vec3& p) const {
        Vec3 g = (p - origin_) / cell_size_;
        return {int(std::floor(g.x())), int(std::floor(g.y())), int(std::floor(g.z()))};
    }

    Real cell_size_ = 1;
    Vec3 origin_ = Vec3::Zero();
    Vec3i dims_ = Vec3i::Zero();
    std::vector<std::uint32_t> cell_start_;  ///< size cells + 1
    std::vector<std::uint32_t> sorted_;
    std::vector<Vec3> points_;  ///< positions in sorted order (cache-friendly queries)
};

}  // namespace tide
