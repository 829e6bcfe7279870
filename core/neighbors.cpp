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
    cell_size_ = cell_size;
    sorted_.clear();
    points_.clear();
    xs_.clear(), ys_.clear(), zs_.clear();
    cell_start_.assign(1, 0);
    dims_ = Vec3i::Zero();
    if (points.empty()) return;

    Aabb box;
    for (const auto& p : points) {
        if (!p.allFinite()) throw NumericalError("NeighborGrid: a point is not finite");
        box.extend(p);
    }
    origin_ = box.min;
    for (int a = 0; a < 3; ++a) dims_[a] = int(std::floor(box.size()[a] / cell_size)) + 1;
    const std::size_t cells = std::size_t(dims_.x()) * dims_.y() * dims_.z();
    if (cells > std::max<std::size_t>(64 * points.size(), 1 << 20))
        throw Error("NeighborGrid: " + std::to_string(cells) +
                    " cells for the point bounds; the cell size is too small for the domain");

    // Key = cell << 32 | index: one parallel sort gives cell order with ascending indices.
    std::vector<std::uint64_t> keys(points.size());
    parallel_for(
        0, points.size(),
        [&](std::size_t i) {
            Vec3i c = cell_of(points[i]).cwiseMin(dims_ - Vec3i::Ones());
            std::uint64_t cell = (std::uint64_t(c.z()) * dims_.y() + c.y()) * dims_.x() + c.x();
            keys[i] = cell << 32 | std::uint64_t(i);
        },
        4096);
    tbb::parallel_sort(keys.begin(), keys.end());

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

}  // namespace tide
