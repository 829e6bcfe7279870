#include "solvers/mac_liquid/pressure_solver.h"

#include <cmath>

#include "core/parallel.h"

namespace tide::solvers {
namespace {

/// Calls body(row) for every unknown, slab by slab in parallel (in order on a small system,
/// where the threads would cost more than the work: the multigrid's coarse levels).
template <class Body>
void for_rows(const PoissonSystem& A, Body&& body) {
    if (A.rows.size() < 8192) {
        for (std::uint32_t c : A.rows) body(c);
        return;
    }
    parallel_for(
        0, std::size_t(A.dims.z()),
        [&](std::size_t k) {
            for (std::size_t r = A.slab[k]; r < A.slab[k + 1]; ++r) body(A.rows[r]);
        },
        1);
}

/// Sum over the unknowns of f(c), per slab then over slabs in order (thread-count
/// independent), accumulated in double.
template <class F>
double sum_rows(const PoissonSystem& A, std::vector<double>& partial, F&& f) {
    partial.assign(std::size_t(A.dims.z()), 0.0);
    parallel_for(
        0, std::size_t(A.dims.z()),
        [&](std::size_t k) {
            double s = 0;
            for (std::size_t r = A.slab[k]; r < A.slab[k + 1]; ++r) s += f(A.rows[r]);
            partial[k] = s;
        },
        1);
    double total = 0;
    for (double s : partial) total += s;
    return total;
}

double max_abs(const PoissonSystem& A, const std::vector<Real>& x) {
    double m = 0;
    for (std::uint32_t c : A.rows) m = std::max(m, double(std::abs(x[c])));
    return m;
}

/// The preconditioner is MIC(0) of each of kBlocks z ranges on its own (A restricted to the
/// block: couplings across a block boundary are dropped), so the blocks factor and solve in
/// parallel. The blocks depend on the grid only, never on the thread count, so results are
/// the same on any machine; the dropped couplings cost a few iterations.
constexpr int kBlocks = 2;

/// Calls body(z_begin, z_end) for each block, in parallel.
template <class Body>
void for_blocks(const PoissonSystem& A, Body&& body) {
    const int nz = A.dims.z(), blocks = std::min(kBlocks, nz);
    parallel_for(
        0, std::size_t(blocks),
        [&](std::size_t b) { body(int(b) * nz / blocks, (int(b) + 1) * nz / blocks); }, 1);
}

/// MIC(0) factor E^-1 per cell (Bridson 2015, Fig. 5.7), block by block.
void mic0(const PoissonSystem& A, std::vector<Real>& precon) {
    const Real tau = Real(0.97), sigma = Real(0.25);
    const std::size_t sx = 1, sy = std::size_t(A.dims.x()),
                      sz = std::size_t(A.dims.x()) * std::size_t(A.dims.y());
    precon.resize(A.cells());  // read only at unknowns, all written below before use
    auto sq = [](Real x) { return x * x; };
    for_blocks(A, [&](int z0, int z1) {
        // +z coupling of cell c within the block (0 from its last slab).
        auto up = [&](std::size_t c) { return int(c / sz) + 1 < z1 ? A.plus_z[c] : Real(0); };
        for (std::size_t r = A.slab[std::size_t(z0)]; r < A.slab[std::size_t(z1)]; ++r) {
            const std::uint32_t c = A.rows[r];
            const bool below = int(c / sz) > z0;  // the -z neighbour is in the block
            // -x and -y neighbours inside the grid (never a wrapped index, which may lie in
            // the other block while its thread writes it).
            const bool left = c % sy >= sx, front = c % sz >= sy;
            Real e = A.diag[c];
            // Neighbours off the unknowns have zero couplings and factors.
            const Real pi = left ? precon[c - sx] : 0, ax = left ? A.plus_x[c - sx] : 0;
            const Real pj = front ? precon[c - sy] : 0, ay = front ? A.plus_y[c - sy] : 0;
            const Real pk = below ? precon[c - sz] : 0, az = below ? A.plus_z[c - sz] : 0;
            e -= sq(ax * pi) + sq(ay * pj) + sq(az * pk);
            if (left) e -= tau * ax * (A.plus_y[c - sx] + up(c - sx)) * pi * pi;
            if (front) e -= tau * ay * (A.plus_x[c - sy] + up(c - sy)) * pj * pj;
            if (below) e -= tau * az * (A.plus_x[c - sz] + A.plus_y[c - sz]) * pk * pk;
            if (!(e >= sigma * A.diag[c])) e = A.diag[c];
            // A cell walled in on all six sides has a zero row: leave it out (0, not inf).
            precon[c] = e > 0 ? 1 / std::sqrt(e) : Real(0);
        }
    });
}

/// z = M^-1 r for M = (F + E) E^-2 (F + E)^T of each block: forward then backward
/// substitution.
void apply_mic0(const PoissonSystem& A, const std::vector<Real>& precon, const std::vector<Real>& r,
                std::vector<Real>& q, std::vector<Real>& z) {
    const std::size_t sx = 1, sy = std::size_t(A.dims.x()),
                      sz = std::size_t(A.dims.x()) * std::size_t(A.dims.y());
    for_blocks(A, [&](int z0, int z1) {
        const std::size_t first = A.slab[std::size_t(z0)], last = A.slab[std::size_t(z1)];
        for (std::size_t i = first; i < last; ++i) {
            const std::uint32_t c = A.rows[i];
            Real t = r[c];
            if (c % sy >= sx) t -= A.plus_x[c - sx] * precon[c - sx] * q[c - sx];
            if (c % sz >= sy) t -= A.plus_y[c - sy] * precon[c - sy] * q[c - sy];
            if (int(c / sz) > z0) t -= A.plus_z[c - sz] * precon[c - sz] * q[c - sz];
            q[c] = t * precon[c];
        }
        for (std::size_t i = last; i-- > first;) {
            const std::uint32_t c = A.rows[i];
            Real t = q[c];
            if (c % sy + sx < sy) t -= A.plus_x[c] * precon[c] * z[c + sx];
            if (c % sz + sy < sz) t -= A.plus_y[c] * precon[c] * z[c + sy];
            if (int(c / sz) + 1 < z1) t -= A.plus_z[c] * precon[c] * z[c + sz];
            z[c] = t * precon[c];
        }
    });
}

/// A V-cycle's smoothing: red-black Gauss-Seidel sweeps (a red then a black half each)
/// before the coarse correction, black-red ones after it.
constexpr int kSmoothingSweeps = 2;
/// Coarsening stops at this many unknowns, which kCoarsestSweeps symmetric sweeps solve.
constexpr std::size_t kCoarsestUnknowns = 64;
constexpr int kCoarsestSweeps = 8;
/// Piecewise-constant aggregation makes P^T A P twice as stiff as the coarse grid's own
/// Laplacian (its coarse correction comes out half as large); halving it is the usual remedy.
constexpr Real kGalerkinScale = Real(0.5);

Vec3i coords(const Vec3i& dims, std::size_t c) {
    return {int(c % std::size_t(dims.x())), int(c / std::size_t(dims.x()) % std::size_t(dims.y())),
            int(c / (std::size_t(dims.x()) * std::size_t(dims.y())))};
}

std::size_t index(const Vec3i& dims, const Vec3i& q) {
    return (std::size_t(q.z()) * std::size_t(dims.y()) + std::size_t(q.y())) *
               std::size_t(dims.x()) +
           std::size_t(q.x());
}

/// The coarse level of `fine`: 2x2x2 cells aggregated, the Galerkin operator P^T A P (scaled)
/// of piecewise-constant prolongation, which keeps the 7-point layout: a coarse coupling
/// sums the fine couplings across the coarse face, a coarse diagonal the children's
/// diagonals and twice their couplings among themselves.
void coarsen(const PoissonSystem& fine, PoissonSystem& coarse) {
    const Vec3i cd = (fine.dims + Vec3i::Ones()) / 2;
    std::vector<std::uint8_t> unknown(std::size_t(cd.prod()), 0);
    for (std::uint32_t c : fine.rows) unknown[index(cd, coords(fine.dims, c) / 2)] = 1;
    coarse.reset(cd, unknown);
    for_rows(coarse, [&](std::uint32_t parent) {
        const Vec3i base = 2 * coords(cd, parent);
        Real diag = 0, plus[3] = {0, 0, 0};
        for (int child = 0; child < 8; ++child) {
            const Vec3i d(child & 1, child >> 1 & 1, child >> 2);
            const Vec3i f = base + d;
            if ((f.array() >= fine.dims.array()).any()) continue;
            const std::size_t c = index(fine.dims, f);
            diag += fine.diag[c];
            const Real couplings[3] = {fine.plus_x[c], fine.plus_y[c], fine.plus_z[c]};
            for (int a = 0; a < 3; ++a)
                (d[a] == 0 ? diag : plus[a]) += (d[a] == 0 ? 2 : 1) * couplings[a];
        }
        coarse.diag[parent] = kGalerkinScale * diag;
        coarse.plus_x[parent] = kGalerkinScale * plus[0];
        coarse.plus_y[parent] = kGalerkinScale * plus[1];
        coarse.plus_z[parent] = kGalerkinScale * plus[2];
    });
}

/// The unknowns of A split by the parity of i + j + k (red 0, black 1), in row order.
void split_colours(const PoissonSystem& A, std::vector<std::uint32_t> (&colours)[2]) {
    const std::size_t sy = std::size_t(A.dims.x()), sz = sy * std::size_t(A.dims.y());
    colours[0].clear(), colours[1].clear();
    for (std::uint32_t c : A.rows)
        colours[(c % sy + c / sy % std::size_t(A.dims.y()) + c / sz) % 2].push_back(c);
}

/// One half sweep of red-black Gauss-Seidel over the unknowns of one colour, each from its
/// neighbours of the other (so the half sweep is parallel and its result independent of the
/// order). A zero row (a cell walled in) is left as it is.
void gauss_seidel(const PoissonSystem& A, const std::vector<Real>& b, std::vector<Real>& x,
                  const std::vector<std::uint32_t>& colour) {
    auto relax = [&](std::size_t r) {
        const std::uint32_t c = colour[r];
        if (A.diag[c] > 0) x[c] = (b[c] - A.off_diagonal(x, c)) / A.diag[c];
    };
    if (colour.size() < 4096)
        for (std::size_t r = 0; r < colour.size(); ++r) relax(r);
    else
        parallel_for(0, colour.size(), relax, 2048);
}

/// r = b - A x on the unknowns.
void residual(const PoissonSystem& A, const std::vector<Real>& b, const std::vector<Real>& x,
              std::vector<Real>& r) {
    for_rows(A, [&](std::uint32_t c) { r[c] = b[c] - A.diag[c] * x[c] - A.off_diagonal(x, c); });
}

/// x = the V-cycle's approximation of A^-1 b from x = 0, at `level` of the hierarchy
/// (0 = A itself, whose b, x and residual scratch the caller gives).
void v_cycle(const PoissonSystem& A0, PcgWorkspace& w, std::size_t level,
             const std::vector<Real>& b, std::vector<Real>& x, std::vector<Real>& r) {
    const PoissonSystem& A = level == 0 ? A0 : w.levels[level - 1].A;
    const auto& [red, black] = level == 0 ? w.fine_colours : w.levels[level - 1].colours;
    for (std::uint32_t c : A.rows) x[c] = 0;
    const int sweeps = level == w.levels.size() ? kCoarsestSweeps : kSmoothingSweeps;
    for (int sweep = 0; sweep < sweeps; ++sweep)
        gauss_seidel(A, b, x, red), gauss_seidel(A, b, x, black);
    if (level == w.levels.size()) {
        for (int sweep = 0; sweep < sweeps; ++sweep)
            gauss_seidel(A, b, x, black), gauss_seidel(A, b, x, red);
        return;
    }
    residual(A, b, x, r);
    // Restrict (P^T: the sum of the children's residuals), solve coarse, prolong (copy the
    // coarse value to the children). Zero rows take no part either way.
    MultigridLevel& coarse = w.levels[level];
    const Vec3i cd = coarse.A.dims;
    for_rows(coarse.A, [&](std::uint32_t parent) {
        const Vec3i base = 2 * coords(cd, parent);
        Real sum = 0;
        for (int child = 0; child < 8; ++child) {
            const Vec3i f = base + Vec3i(child & 1, child >> 1 & 1, child >> 2);
            if ((f.array() >= A.dims.array()).any()) continue;
            const std::size_t c = index(A.dims, f);
            if (A.diag[c] > 0) sum += r[c];
        }
        coarse.b[parent] = sum;
    });
    v_cycle(A0, w, level + 1, coarse.b, coarse.x, coarse.r);
    for_rows(A, [&](std::uint32_t c) {
        if (A.diag[c] > 0) x[c] += coarse.x[index(cd, coords(A.dims, c) / 2)];
    });
    for (int sweep = 0; sweep < sweeps; ++sweep)
        gauss_seidel(A, b, x, black), gauss_seidel(A, b, x, red);
}

}  // namespace

void build_multigrid(const PoissonSystem& A, PcgWorkspace& w) {
    split_colours(A, w.fine_colours);
    std::size_t count = 0;
    auto finest = [&]() -> const PoissonSystem& { return count == 0 ? A : w.levels[count - 1].A; };
    while (finest().rows.size() > kCoarsestUnknowns && (finest().dims.array() > 1).any()) {
        if (w.levels.size() <= count) w.levels.emplace_back();  // (may move the levels)
        MultigridLevel& level = w.levels[count];
        coarsen(finest(), level.A);
        split_colours(level.A, level.colours);
        for (auto* v : {&level.x, &level.b, &level.r})
            if (v->size() != level.A.cells()) v->assign(level.A.cells(), Real(0));
        ++count;
    }
    w.levels.resize(count);
}

void apply_multigrid(const PoissonSystem& A, PcgWorkspace& w, const std::vector<Real>& r,
                     std::vector<Real>& z) {
    if (w.fine_r.size() != A.cells()) w.fine_r.assign(A.cells(), Real(0));
    if (z.size() != A.cells()) z.assign(A.cells(), Real(0));
    v_cycle(A, w, 0, r, z, w.fine_r);
}

void PoissonSystem::reset(const Vec3i& d, const std::vector<std::uint8_t>& unknown) {
    dims = d;
    const std::size_t n = unknown.size();
    diag.assign(n, Real(0));
    plus_x.assign(n, Real(0));
    plus_y.assign(n, Real(0));
    plus_z.assign(n, Real(0));
    rows.clear();
    slab.assign(std::size_t(d.z()) + 1, 0);
    const std::size_t per_slab = std::size_t(d.x()) * std::size_t(d.y());
    for (std::size_t c = 0; c < n; ++c)
        if (unknown[c]) {
            rows.push_back(std::uint32_t(c));
            ++slab[c / per_slab + 1];
        }
    for (std::size_t k = 0; k < std::size_t(d.z()); ++k) slab[k + 1] += slab[k];
}

Real PoissonSystem::off_diagonal(const std::vector<Real>& x, std::uint32_t c) const {
    // (a neighbour index that wraps to another row or slab has a zero coupling)
    const std::size_t sx = 1, sy = std::size_t(dims.x()),
                      sz = std::size_t(dims.x()) * std::size_t(dims.y()), n = cells();
    Real v = 0;
    if (c >= sx) v += plus_x[c - sx] * x[c - sx];
    if (c + sx < n) v += plus_x[c] * x[c + sx];
    if (c >= sy) v += plus_y[c - sy] * x[c - sy];
    if (c + sy < n) v += plus_y[c] * x[c + sy];
    if (c >= sz) v += plus_z[c - sz] * x[c - sz];
    if (c + sz < n) v += plus_z[c] * x[c + sz];
    return v;
}

void PoissonSystem::apply(const std::vector<Real>& x, std::vector<Real>& y) const {
    if (y.size() != cells()) y.assign(cells(), Real(0));
    for_rows(*this, [&](std::uint32_t c) { y[c] = diag[c] * x[c] + off_diagonal(x, c); });
}

PcgStats solve_pcg(const PoissonSystem& A, const std::vector<Real>& b, std::vector<Real>& p,
                   Real tolerance, int max_iterations, PcgWorkspace& w,
                   Preconditioner preconditioner) {
    const std::size_t n = A.cells();
    PcgStats stats;
    p.assign(n, Real(0));
    stats.rhs = max_abs(A, b);
    stats.residual = stats.rhs;
    if (stats.rhs == 0) return stats;
    const double target = double(tolerance) * stats.rhs;
    // Only the unknowns' entries are read and written, except that the off-grid-neighbour
    // reads of the triangular solves and of apply() see whatever the arrays hold at cells
    // that are not unknowns: those must be 0, so the arrays are zeroed on a size change and
    // their unknown entries reset after the solve.
    for (auto* v : {&w.r, &w.q, &w.z, &w.s, &w.as})
        if (v->size() != n) v->assign(n, Real(0));
    for (std::uint32_t c : A.rows) w.r[c] = b[c];
    const bool multigrid = preconditioner == Preconditioner::multigrid;
    auto precondition = [&] {  // z = M^-1 r
        if (multigrid)
            apply_multigrid(A, w, w.r, w.z);
        else
            apply_mic0(A, w.precon, w.r, w.q, w.z);
    };
    if (multigrid)
        build_multigrid(A, w);
    else
        mic0(A, w.precon);
    precondition();
    for (std::uint32_t c : A.rows) w.s[c] = w.z[c];
    double sigma = sum_rows(A, w.partial, [&](std::uint32_t c) { return double(w.z[c]) * w.r[c]; });
    stats.converged = false;
    for (int it = 1; it <= max_iterations; ++it) {
        A.apply(w.s, w.as);
        const double sas =
            sum_rows(A, w.partial, [&](std::uint32_t c) { return double(w.as[c]) * w.s[c]; });
        if (!(sas > 0)) break;  // breakdown (exact solution reached or round-off)
        const Real alpha = Real(sigma / sas);
        for_rows(A, [&](std::uint32_t c) {
            p[c] += alpha * w.s[c];
            w.r[c] -= alpha * w.as[c];
        });
        stats.iterations = it;
        stats.residual = max_abs(A, w.r);
        if (stats.residual <= target) {
            stats.converged = true;
            break;
        }
        precondition();
        const double sigma_new =
            sum_rows(A, w.partial, [&](std::uint32_t c) { return double(w.z[c]) * w.r[c]; });
        const Real beta = Real(sigma_new / sigma);
        for_rows(A, [&](std::uint32_t c) { w.s[c] = w.z[c] + beta * w.s[c]; });
        sigma = sigma_new;
    }
    for (auto* v : {&w.r, &w.q, &w.z, &w.s, &w.as})
        for (std::uint32_t c : A.rows) (*v)[c] = 0;
    return stats;
}

}  // namespace tide::solvers
