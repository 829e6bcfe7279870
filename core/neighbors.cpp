#include "core/neighbors.h"

#include <tbb/parallel_sort.h>

#include <cmath>

#include "core/error.h"
#include "core/parallel.h"

namespace tide {

void NeighborGrid::build(const std::vector<Vec3>& points, Real cell_size) {
    if (!(cell_size > 0)) throw Error("NeighborGrid: cell size must be positive");
    if (points.size() >= std::numeric_limits<std::uint32_t>::max())
        throw Error("NeighborGrid: too many points");
    Aabb box;
    for (const auto& p : points) {
        if (!p.allFinite()) {
            clear();
            throw NumericalError("NeighborGrid: a point is not finite");
        }
        box.extend(p);
    }
    cell_size_ = cell_size;
    if (points.empty()) return clear();
    Vec3i dims;
    for (int a = 0; a < 3; ++a) dims[a] = int(std::floor(box.size()[a] / cell_size)) + 1;
    const std::size_t cells = std::size_t(dims.x()) * dims.y() * dims.z();
    if (cells > std::max<std::size_t>(64 * points.size(), 1 << 20)) {
        clear();
        throw Error("NeighborGrid: " + std::to_string(cells) +
                    " cells for the point bounds; the cell size is too small for the domain");
    }
    origin_ = box.min;
    dims_ = dims;

    // Key = cell << 32 | index: one parallel sort gives cell order with ascending indices.
    // The keys are made in the last build's order when it sorted as many points: points
    // that moved little are then nearly in order, which the sort takes less time over (the
    // result is the same from any order: the keys are unique).
    const bool resort = sorted_.size() == points.size();
    std::vector<std::uint64_t>& keys = keys_;
    keys.resize(points.size());
    parallel_for(
        0, points.size(),
        [&](std::size_t k) {
            const std::size_t i = resort ? sorted_[k] : k;
            Vec3i c = cell_of(points[i]).cwiseMin(dims_ - Vec3i::Ones());
            std::uint64_t cell = (std::uint64_t(c.z()) * dims_.y() + c.y()) * dims_.x() + c.x();
            keys[k] = cell << 32 | std::uint64_t(i);
        },
        4096);
    tbb::parallel_sort(keys.begin(), keys.end());

    // (resized, not cleared: every entry is written below, and filling them with zeros
    // first took a few per cent of an SPH step)
    sorted_.resize(points.size());
    points_.resize(points.size());
    xs_.resize(points.size()), ys_.resize(points.size()), zs_.resize(points.size());
    cell_start_.resize(cells + 1);
    // cell_start_[c] = first sorted slot of cell c or after it: slot s starts the cells
    // after the previous slot's cell up to its own (each cell written once, in parallel).
    const std::uint32_t n = std::uint32_t(keys.size());
    parallel_for(
        0, keys.size(),
        [&](std::size_t s) {
            sorted_[s] = std::uint32_t(keys[s] & 0xffffffffu);
            points_[s] = points[sorted_[s]];
            xs_[s] = points_[s].x(), ys_[s] = points_[s].y(), zs_[s] = points_[s].z();
            const std::uint64_t cell = keys[s] >> 32;
            const std::uint64_t first = s == 0 ? 0 : (keys[s - 1] >> 32) + 1;
            for (std::uint64_t c = first; c <= cell; ++c) cell_start_[c] = std::uint32_t(s);
        },
        4096);
    for (std::uint64_t c = (keys.back() >> 32) + 1; c <= cells; ++c) cell_start_[c] = n;
}

void NeighborGrid::clear() {
    sorted_.clear();
    points_.clear();
    xs_.clear(), ys_.clear(), zs_.clear();
    cell_start_.assign(1, 0);
    dims_ = Vec3i::Zero();
}

}  // namespace tide
