#pragma once
/// The pressure Poisson system of a MAC liquid and its preconditioned conjugate gradient
/// solver (multigrid or MIC(0)), stored as in Bridson's book: per cell the diagonal and the
/// couplings to the +x, +y and +z neighbours (the matrix is symmetric), so applying it needs
/// no sparse matrix structure.
///
/// @see R. Bridson, Fluid Simulation for Computer Graphics, 2nd ed. 2015, ch. 5
///      (matrix layout, MIC(0) with tau = 0.97 and sigma = 0.25, the PCG loop).
/// @see A. McAdams, E. Sifakis, J. Teran, A parallel multigrid Poisson solver for fluids
///      simulation on large grids, SCA 2010 (a V-cycle as CG's preconditioner).
/// @see P. Vanek, J. Mandel, M. Brezina, Algebraic multigrid by smoothed aggregation, 1996
///      (the Galerkin coarse operators of aggregates; here unsmoothed, halved).
#include <cstdint>
#include <vector>

#include "core/types.h"

namespace tide::solvers {

struct PoissonSystem {
    Vec3i dims = Vec3i::Zero();       ///< cells of the grid
    std::vector<std::uint32_t> rows;  ///< linear indices of the unknowns (FLUID cells), sorted
    std::vector<std::size_t> slab;    ///< rows[slab[k], slab[k+1]) are the cells of z slab k
    std::vector<Real> diag;           ///< A_cc per cell (0 off the unknowns)
    std::vector<Real> plus_x, plus_y, plus_z;  ///< A between c and its +x/+y/+z neighbour

    std::size_t cells() const { return diag.size(); }
    /// Sets dims, sizes the arrays and fills rows/slab from a per-cell unknown flag.
    void reset(const Vec3i& dims, const std::vector<std::uint8_t>& unknown);
    /// y = A x on the unknowns (x and y are full per-cell arrays). y is sized and zeroed
    /// when its size is not cells(); otherwise only the unknowns' entries are written.
    void apply(const std::vector<Real>& x, std::vector<Real>& y) const;
    /// Row c of A x without its diagonal: the couplings times x at the six neighbours.
    Real off_diagonal(const std::vector<Real>& x, std::uint32_t c) const;
};

/// How solve_pcg preconditions. `mic0`: modified incomplete Cholesky (Bridson 2015), cheap
/// per iteration but its iterations grow with the grid, and its triangular solves run on two
/// blocks only. `multigrid`: one symmetric V-cycle (McAdams, Sifakis & Teran 2010) on a
/// hierarchy of 2x2x2 aggregates, every level parallel, iterations nearly independent of the
/// grid's size.
enum class Preconditioner { mic0, multigrid };

/// One coarse level of the multigrid hierarchy: its operator and its vectors.
struct MultigridLevel {
    PoissonSystem A;
    std::vector<Real> x, b, r;
    std::vector<std::uint32_t> colours[2];  ///< its unknowns, red and black
};

/// Scratch arrays of solve_pcg, kept between solves so that a solve allocates (and the kernel
/// zero-fills) nothing once the grid size is reached.
struct PcgWorkspace {
    std::vector<Real> r, q, z, s, as, precon;
    std::vector<double> partial;
    std::vector<MultigridLevel> levels;          ///< the coarse levels (multigrid), finest first
    std::vector<Real> fine_r;                    ///< the finest level's residual in a V-cycle
    std::vector<std::uint32_t> fine_colours[2];  ///< the finest level's unknowns, red and black
};

struct PcgStats {
    int iterations = 0;
    double residual = 0;  ///< max |b - A p| at exit
    double rhs = 0;       ///< max |b|
    bool converged = true;
};

/// Solves A p = b (full per-cell arrays) with MIC(0)-preconditioned CG from p = 0. Stops at
/// max|r| <= tolerance * max|b| or after max_iterations. The dot products are summed per z
/// slab and then over slabs in order, so the result is the same for any thread count; the
/// MIC(0) preconditioner works on 2 fixed z blocks in parallel (couplings between blocks are
/// left out of it, not out of A). The multigrid preconditioner is deterministic too.
PcgStats solve_pcg(const PoissonSystem& A, const std::vector<Real>& b, std::vector<Real>& p,
                   Real tolerance, int max_iterations, PcgWorkspace& work,
                   Preconditioner preconditioner = Preconditioner::mic0);

/// The multigrid hierarchy of A in work.levels (its coarse levels: the Galerkin operators
/// P^T A P / 2 of piecewise-constant 2x2x2 aggregation), and z = M^-1 r by one symmetric
/// V-cycle from 0: red-black Gauss-Seidel before (red, black) and after (black, red) each
/// coarse correction, so M is symmetric and PCG applies. Public for tests.
void build_multigrid(const PoissonSystem& A, PcgWorkspace& work);
void apply_multigrid(const PoissonSystem& A, PcgWorkspace& work, const std::vector<Real>& r,
                     std::vector<Real>& z);

}  // namespace tide::solvers
