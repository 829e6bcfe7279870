#pragma once
/// Fixed-radius neighbour search on a uniform grid: points are sorted by cell (a parallel
/// sort of (cell, index) keys, so the order is deterministic), and a query visits the 27
/// cells around it. Exact: it finds every point within the radius, as brute force would.
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <type_traits>
#include <vector>
#if defined(__AVX512F__) && defined(__AVX512VL__)
#include <immintrin.h>
#endif

#include <tbb/enumerable_thread_specific.h>

#include "core/parallel.h"
#include "core/types.h"

namespace tide {

class NeighborGrid {
  public:
    /// Sorts `points` into cells of `cell_size` (the query radius, or a fraction of it).
    void build(const std::vector<Vec3>& points, Real cell_size);

    Real cell_size() const { return cell_size_; }
    /// The least corner of the points' bounds (the first cell's corner).
    const Vec3& origin() const { return origin_; }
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
        for_each_neighbor_batch(p, radius,
                                [&](const std::uint32_t* slot, const Real* d2, std::uint32_t n) {
                                    for (std::uint32_t k = 0; k < n; ++k) f(slot[k], d2[k]);
                                });
    }

    /// Most neighbours a batch holds.
    static constexpr std::uint32_t kBatch = 256;

    /// As for_each_neighbor_slot, in batches: f(slots, distances_squared, count) with
    /// count <= kBatch, in ascending slot order, so that the caller's loop over them can
    /// vectorise. Usually one batch; a dense neighbourhood takes more.
    template <class F>
    void for_each_neighbor_batch(const Vec3& p, Real radius, F&& f) const {
        if (sorted_.empty()) return;
        const Real r2 = radius * radius;
        const int reach = radius <= cell_size_ ? 1 : int(std::ceil(radius / cell_size_));
        Vec3i c = cell_of(p);
        // (room past kBatch: the vector filter stores whole vectors)
        alignas(64) std::uint32_t slot[kBatch + kLanes];
        alignas(64) Real dist2[kBatch + kLanes];
        std::uint32_t found = 0;
        for (int z = std::max(c.z() - reach, 0); z <= std::min(c.z() + reach, dims_.z() - 1); ++z)
            for (int y = std::max(c.y() - reach, 0); y <= std::min(c.y() + reach, dims_.y() - 1);
                 ++y) {
                int x0 = std::max(c.x() - reach, 0), x1 = std::min(c.x() + reach, dims_.x() - 1);
                if (x0 > x1) continue;
                // Cells of one row are contiguous in the sorted order: one range per row.
                std::size_t row = (std::size_t(z) * dims_.y() + y) * dims_.x();
                const std::uint32_t begin = cell_start_[row + x0], end = cell_start_[row + x1 + 1];
                for (std::uint32_t s0 = begin; s0 < end; s0 += kBatch) {
                    const std::uint32_t s1 = std::min(end, s0 + kBatch);
                    if (found + (s1 - s0) > kBatch) {
                        f(static_cast<const std::uint32_t*>(slot), static_cast<const Real*>(dist2),
                          found);
                        found = 0;
                    }
                    filter(&p, 1, r2, s0, s1, slot, dist2, 0, &found);
                }
            }
        if (found > 0)
            f(static_cast<const std::uint32_t*>(slot), static_cast<const Real*>(dist2), found);
    }

    /// Calls f(s, slots, distances_squared, count) once for every point, s its slot, with
    /// all the points within `radius` of it (itself included) in ascending slot order; in
    /// parallel over rows of cells. The points of up to kGroupCells neighbouring cells of a
    /// row are queried together: the cell ranges are looked up once for all of them, and
    /// each candidate loaded once.
    template <class F>
    void for_each_point_neighbors(Real radius, F&& f) const {
        if (sorted_.empty()) return;
        const Real r2 = radius * radius;
        const int reach = radius <= cell_size_ ? 1 : int(std::ceil(radius / cell_size_));
        const std::size_t rows = std::size_t(dims_.y()) * dims_.z();
        // One set of buffers a thread, not a range: the ranges are many, and zeroing new
        // buffers for each was a few per cent of an SPH step.
        struct Scratch {
            std::vector<std::uint32_t> slot;
            std::vector<Real> dist2;
            std::vector<std::pair<std::uint32_t, std::uint32_t>> ranges;
        };
        tbb::enumerable_thread_specific<Scratch> scratch;
        parallel_for_ranges(
            0, rows,
            [&](std::size_t row0, std::size_t row1) {
                auto& [slot, dist2, ranges] = scratch.local();
                for (std::size_t row = row0; row < row1; ++row) {
                    const std::uint32_t a = cell_start_[row * dims_.x()],
                                        b = cell_start_[(row + 1) * dims_.x()];
                    const int z = int(row / std::size_t(dims_.y())),
                              y = int(row % std::size_t(dims_.y()));
                    for (std::uint32_t g0 = a; g0 < b;) {
                        const int x0 = cell_x(g0);
                        std::uint32_t g1 = g0 + 1;
                        while (g1 < b && g1 - g0 < kGroup && cell_x(g1) - x0 < kGroupCells) ++g1;
                        // The group's candidates: the rows of cells around it, each one range.
                        const int xa = std::max(x0 - reach, 0),
                                  xb = std::min(cell_x(g1 - 1) + reach, dims_.x() - 1);
                        ranges.clear();
                        std::size_t total = 0;
                        for (int zz = std::max(z - reach, 0);
                             zz <= std::min(z + reach, dims_.z() - 1); ++zz)
                            for (int yy = std::max(y - reach, 0);
                                 yy <= std::min(y + reach, dims_.y() - 1); ++yy) {
                                const std::size_t r =
                                    (std::size_t(zz) * dims_.y() + yy) * dims_.x();
                                const std::uint32_t s0 = cell_start_[r + xa],
                                                    s1 = cell_start_[r + xb + 1];
                                if (s0 < s1) ranges.emplace_back(s0, s1), total += s1 - s0;
                            }
                        const std::size_t stride = total + kLanes;
                        if (slot.size() < kGroup * stride)
                            slot.resize(kGroup * stride), dist2.resize(kGroup * stride);
                        std::uint32_t found[kGroup] = {};
                        for (const auto& [s0, s1] : ranges)
                            filter(points_.data() + g0, g1 - g0, r2, s0, s1, slot.data(),
                                   dist2.data(), stride, found);
                        for (std::uint32_t g = g0; g < g1; ++g)
                            f(std::size_t(g),
                              static_cast<const std::uint32_t*>(slot.data()) + (g - g0) * stride,
                              static_cast<const Real*>(dist2.data()) + (g - g0) * stride,
                              found[g - g0]);
                        g0 = g1;
                    }
                }
            },
            1);
    }

  private:
    static constexpr std::uint32_t kLanes = 8;  ///< of the vector filter
    static constexpr std::uint32_t kGroup = 8;  ///< points queried together, at most
    static constexpr int kGroupCells = 3;       ///< cells of a row they span, at most
    int cell_x(std::uint32_t slot) const {
        return std::min(int(std::floor((xs_[slot] - origin_.x()) / cell_size_)), dims_.x() - 1);
    }
    /// For each of the `queries` points q[g]: writes the slots s in [s0, s1) with |x_s -
    /// q[g]|^2 <= r2, and those distances, to slot and dist2 from g stride + found[g] on,
    /// advancing found[g]. Each candidate is loaded once for all the queries.
    void filter(const Vec3* q, std::uint32_t queries, Real r2, std::uint32_t s0, std::uint32_t s1,
                std::uint32_t* slot, Real* dist2, std::size_t stride, std::uint32_t* found) const {
#if defined(__AVX512F__) && defined(__AVX512VL__)
        if constexpr (std::is_same_v<Real, double>) {
            // Eight candidates a vector, the row's tail masked; the hits are compressed
            // within registers and stored whole (a compressing store to memory is slow on
            // some CPUs), each store overwritten by the next from the hit count on.
            const __m512d radius2 = _mm512_set1_pd(r2);
            const __m256i lane = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
            for (std::uint32_t s = s0; s < s1; s += kLanes) {
                const __mmask8 live =
                    s1 - s >= kLanes ? __mmask8(0xff) : __mmask8((1u << (s1 - s)) - 1);
                const __m512d cx = _mm512_maskz_loadu_pd(live, xs_.data() + s),
                              cy = _mm512_maskz_loadu_pd(live, ys_.data() + s),
                              cz = _mm512_maskz_loadu_pd(live, zs_.data() + s);
                const __m256i index = _mm256_add_epi32(_mm256_set1_epi32(int(s)), lane);
                for (std::uint32_t g = 0; g < queries; ++g) {
                    const __m512d dx = _mm512_sub_pd(cx, _mm512_set1_pd(q[g].x())),
                                  dy = _mm512_sub_pd(cy, _mm512_set1_pd(q[g].y())),
                                  dz = _mm512_sub_pd(cz, _mm512_set1_pd(q[g].z()));
                    const __m512d d2 =
                        _mm512_fmadd_pd(dz, dz, _mm512_fmadd_pd(dy, dy, _mm512_mul_pd(dx, dx)));
                    const __mmask8 hit = _mm512_mask_cmp_pd_mask(live, d2, radius2, _CMP_LE_OQ);
                    const std::size_t at = g * stride + found[g];
                    _mm256_storeu_si256(reinterpret_cast<__m256i*>(slot + at),
                                        _mm256_maskz_compress_epi32(hit, index));
                    _mm512_storeu_pd(dist2 + at, _mm512_maskz_compress_pd(hit, d2));
                    found[g] += std::uint32_t(__builtin_popcount(hit));
                }
            }
            return;
        }
#endif
        // About a quarter of the candidates are hits, a branch the CPU cannot predict: each
        // is written, and the count advances by whether it is one.
        for (std::uint32_t g = 0; g < queries; ++g)
            for (std::uint32_t s = s0; s < s1; ++s) {
                const Real d2 = (points_[s] - q[g]).squaredNorm();
                const std::size_t at = g * stride + found[g];
                slot[at] = s;
                dist2[at] = d2;
                found[g] += d2 <= r2;
            }
    }
    Vec3i cell_of(const Vec3& p) const {
        Vec3 g = (p - origin_) / cell_size_;
        return {int(std::floor(g.x())), int(std::floor(g.y())), int(std::floor(g.z()))};
    }

    void clear();  ///< no points

    Real cell_size_ = 1;
    Vec3 origin_ = Vec3::Zero();
    Vec3i dims_ = Vec3i::Zero();
    std::vector<std::uint32_t> cell_start_;  ///< size cells + 1
    std::vector<std::uint32_t> sorted_;
    std::vector<Vec3> points_;         ///< positions in sorted order (cache-friendly queries)
    std::vector<Real> xs_, ys_, zs_;   ///< the same, one array per axis (the vector filter)
    std::vector<std::uint64_t> keys_;  ///< build()'s sort keys, kept for the next build
};

}  // namespace tide
