#pragma once
/// Regular grids. A ScalarGrid stores values at the nodes origin + (i, j, k) * spacing; a MAC
/// grid is three such grids on the cell faces plus cell-centred scalars, so that every stored
/// value has a well-defined position in metres.
#include <algorithm>
#include <cmath>
#include <vector>

#include "core/error.h"
#include "core/types.h"

namespace tide {

template <class T>
class ScalarGrid {
  public:
    ScalarGrid() = default;
    ScalarGrid(Vec3i dims, Vec3 origin, Real spacing, T fill = T{})
        : dims_(dims), origin_(origin), spacing_(spacing) {
        if ((dims.array() <= 0).any() || !(spacing > 0))
            throw Error("ScalarGrid: dimensions and spacing must be positive");
        data_.assign(std::size_t(dims.x()) * dims.y() * dims.z(), fill);
    }

    const Vec3i& dims() const { return dims_; }
    const Vec3& origin() const { return origin_; }
    Real spacing() const { return spacing_; }
    std::size_t size() const { return data_.size(); }

    std::size_t index(int i, int j, int k) const {
        return (std::size_t(k) * dims_.y() + j) * dims_.x() + i;
    }
    T& operator()(int i, int j, int k) { return data_[index(i, j, k)]; }
    const T& operator()(int i, int j, int k) const { return data_[index(i, j, k)]; }
    T* data() { return data_.data(); }
    const T* data() const { return data_.data(); }
    std::vector<T>& values() { return data_; }
    const std::vector<T>& values() const { return data_; }

    Vec3 position(int i, int j, int k) const { return origin_ + spacing_ * Vec3(i, j, k); }
    bool in_bounds(int i, int j, int k) const {
        return i >= 0 && j >= 0 && k >= 0 && i < dims_.x() && j < dims_.y() && k < dims_.z();
    }

    /// Trilinear interpolation; positions outside are clamped to the nearest node.
    T sample(const Vec3& p) const {
        // The hottest function of the grid solvers (every advected face and marker samples
        // it several times): one division-free pass per axis, then the 8 corners by stride.
        int i0[3];
        Real f[3];
        locate(p, i0, f);
        const std::size_t stride[3] = {1, std::size_t(dims_.x()),
                                       std::size_t(dims_.x()) * std::size_t(dims_.y())};
        std::size_t offset = 0, step[3];
        for (int a = 0; a < 3; ++a) {
            offset += std::size_t(i0[a]) * stride[a];
            step[a] = dims_[a] == 1 ? 0 : stride[a];
        }
        const T* c = data_.data() + offset;
        const std::size_t x = step[0], y = step[1], z = step[2];
        const T c00 = c[0] * (1 - f[0]) + c[x] * f[0];
        const T c10 = c[y] * (1 - f[0]) + c[y + x] * f[0];
        const T c01 = c[z] * (1 - f[0]) + c[z + x] * f[0];
        const T c11 = c[z + y] * (1 - f[0]) + c[z + y + x] * f[0];
        const T c0 = c00 * (1 - f[1]) + c10 * f[1];
        const T c1 = c01 * (1 - f[1]) + c11 * f[1];
        return c0 * (1 - f[2]) + c1 * f[2];
    }

    /// The adjoint of sample(): adds `value` to the 8 nodes around p with the weights sample()
    /// reads them with, so that sum(grid * g) after splatting equals value * g.sample(p) for
    /// any g (what is splatted and gathered back conserves its total).
    void splat(const Vec3& p, const T& value) {
        int i0[3];
        Real f[3];
        locate(p, i0, f);
        for (int corner = 0; corner < 8; ++corner) {
            Real w = 1;
            int q[3];
            for (int a = 0; a < 3; ++a) {
                const int up = corner >> a & 1;
                w *= up ? f[a] : 1 - f[a];
                q[a] = i0[a] + (dims_[a] > 1 ? up : 0);
            }
            if (w != 0) (*this)(q[0], q[1], q[2]) += value * w;
        }
    }

  private:
    /// Per axis the lower node of the cell holding p (clamped to the lattice) and p's
    /// fraction of the way to the next: the weights sample() and splat() share.
    void locate(const Vec3& p, int* i0, Real* f) const {
        const Real inv = 1 / spacing_;
        for (int a = 0; a < 3; ++a) {
            const int n = dims_[a];
            if (n == 1) {
                i0[a] = 0;
                f[a] = 0;
                continue;
            }
            const Real g = std::clamp((p[a] - origin_[a]) * inv, Real(0), Real(n - 1));
            i0[a] = std::min(int(g), n - 2);
            f[a] = g - Real(i0[a]);
        }
    }

    Vec3i dims_ = Vec3i::Zero();
    Vec3 origin_ = Vec3::Zero();
    Real spacing_ = 1;
    std::vector<T> data_;
};

/// Staggered (MAC) grid of n cells of size h from `origin`: u on x-faces, v on y-faces, w on
/// z-faces, and cell-centred scalars (pressure, labels) with the same cell indexing.
class MacGrid {
  public:
    MacGrid() = default;
    MacGrid(Vec3i cells, Vec3 origin, Real h)
        : cells_(cells),
          origin_(origin),
          h_(h),
          u_(cells + Vec3i(1, 0, 0), origin + h * Vec3(0, 0.5, 0.5), h),
          v_(cells + Vec3i(0, 1, 0), origin + h * Vec3(0.5, 0, 0.5), h),
          w_(cells + Vec3i(0, 0, 1), origin + h * Vec3(0.5, 0.5, 0), h) {}

    const Vec3i& cells() const { return cells_; }
    const Vec3& origin() const { return origin_; }
    Real cell_size() const { return h_; }
    std::size_t cell_count() const { return std::size_t(cells_.x()) * cells_.y() * cells_.z(); }

    ScalarGrid<Real>& face(int axis) { return axis == 0 ? u_ : axis == 1 ? v_ : w_; }
    const ScalarGrid<Real>& face(int axis) const { return axis == 0 ? u_ : axis == 1 ? v_ : w_; }

    /// A cell-centred grid of this MAC grid's layout (for pressure, labels, divergence).
    template <class T>
    ScalarGrid<T> make_cell_grid(T fill = T{}) const {
        return ScalarGrid<T>(cells_, origin_ + Vec3::Constant(h_ / 2), h_, fill);
    }

    /// Velocity at any point, each component interpolated from its own faces.
    Vec3 velocity(const Vec3& p) const { return {u_.sample(p), v_.sample(p), w_.sample(p)}; }

    /// Discrete divergence of cell (i, j, k), in 1/s.
    Real divergence(int i, int j, int k) const {
        return (u_(i + 1, j, k) - u_(i, j, k) + v_(i, j + 1, k) - v_(i, j, k) + w_(i, j, k + 1) -
                w_(i, j, k)) /
               h_;
    }

  private:
    Vec3i cells_ = Vec3i::Zero();
    Vec3 origin_ = Vec3::Zero();
    Real h_ = 1;
    ScalarGrid<Real> u_, v_, w_;
};

}  // namespace tide
