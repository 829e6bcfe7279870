#pragma once
/// The pressure Poisson system of a MAC liquid and its MIC(0)-preconditioned conjugate
/// gradient solver, stored as in Bridson's book: per cell the diagonal and the couplings to
/// the +x, +y and +z neighbours (the matrix is symmetric), so applying it needs no sparse
/// matrix structure.
///
/// @see R. Bridson, Fluid Simulation for Computer Graphics, 2nd ed. 2015, ch. 5
///      (matrix layout, MIC(0) with tau = 0.97 and sigma = 0.25, the PCG loop).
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
};

/// Scratch arrays of solve_pcg, kept between solves so that a solve allocates (and the kernel
/// zero-fills) nothing once the grid size is reached.
struct PcgWorkspace {
    std::vector<Real> r, q, z, s, as, precon;
    std::vector<double> partial;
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
/// left out of it, not out of A).
PcgStats solve_pcg(const PoissonSystem& A, const std::vector<Real>& b, std::vector<Real>& p,
                   Real tolerance, int max_iterations, PcgWorkspace& work);

}  // namespace tide::solvers
