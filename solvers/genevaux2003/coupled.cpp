#include "solvers/genevaux2003/coupled.h"

#include <Eigen/Eigenvalues>
#include <cmath>

#include "core/checkpoint.h"
#include "core/neighbors.h"

namespace tide::solvers {
namespace {

constexpr const char* kName = "genevaux2003";

/// The inverse of a symmetric positive semi-definite matrix on its range (a flat lattice of
/// one layer has no spread across it, and gets no affine motion across it).
Mat3 pseudo_inverse(const Mat3& m) {
    const Eigen::SelfAdjointEigenSolver<Mat3> eigen(m);
    const Vec3 values = eigen.eigenvalues();
    Vec3 inverse = Vec3::Zero();
    for (int a = 0; a < 3; ++a)
        if (values[a] > Real(1e-6) * values.maxCoeff()) inverse[a] = 1 / values[a];
    return eigen.eigenvectors() * inverse.asDiagonal() * eigen.eigenvectors().transpose();
}

}  // namespace

Genevaux2003::Genevaux2003(Genevaux2003Params params, const SceneContext& context)
    : params_(std::move(params)), fluid_(params_.liquid, context), solid_(params_.solids, context) {
    Real spacing = std::numeric_limits<Real>::infinity();
    for (const SolidSpec& spec : params_.solids.solids) spacing = std::min(spacing, spec.spacing);
    // PHYSICS.md §1.6: R > (sqrt 3 / 2) s closes the gaps between the node balls; d_int = R
    // makes the force purely repulsive and continuous at R.
    radius_ = params_.coupling.radius > 0
                  ? params_.coupling.radius
                  : std::max(Real(0.9) * spacing, Real(0.75) * params_.liquid.cell_size);
    const int all = params_.liquid.markers_per_cell;
    const int used = params_.coupling.interface_markers_per_cell > 0
                         ? params_.coupling.interface_markers_per_cell
                         : all;
    k_ = params_.coupling.stiffness * Real(all) / Real(used);
    damping_ = params_.coupling.damping * Real(all) / Real(used);
}

Genevaux2003Params Genevaux2003::read_params(JsonReader& b) {
    Genevaux2003Params p;
    p.liquid = MacLiquid::read_params(b);
    p.solids.solids = SpringMass::read_solids(b);
    if (p.solids.solids.empty()) b.fail("solids", "at least one solid is needed");
    JsonReader c = b.object("coupling", "the marker-node force of Genevaux et al. 2003, §3");
    c.read("radius", p.coupling.radius, Range::non_negative(),
           "cut-off R = rest distance of the marker-node force [m]; 0 = max(0.9 s, 0.75 h)");
    c.read("stiffness", p.coupling.stiffness, Range::positive(),
           "k_int [N/m]: stiff enough that markers stay out of the solid");
    c.read("damping", p.coupling.damping, Range::non_negative(), "lambda_int [N s/m]");
    c.read("interface_markers_per_cell", p.coupling.interface_markers_per_cell,
           Range::closed(0, 64),
           "markers per cell taking part, so the interface stays the same when markers_per_cell "
           "grows; 0 = all");
    if (p.coupling.interface_markers_per_cell > p.liquid.markers_per_cell)
        c.fail("interface_markers_per_cell", "cannot exceed markers_per_cell");
    c.finish();
    return p;
}

void Genevaux2003::init(State& s) const {
    s = State();
    fluid_.init(s.fluid);
    solid_.init(s.solid);
    // The liquid starts outside the solids.
    std::vector<std::uint8_t> keep(s.fluid.markers.size(), 1);
    for (std::size_t m = 0; m < keep.size(); ++m)
        for (const SolidSpec& spec : params_.solids.solids)
            if (spec.contains(s.fluid.markers.position[m])) keep[m] = 0;
    s.fluid.markers.keep_if(keep);
    fluid_.label_cells(s.fluid);
}

Real Genevaux2003::max_stable_dt(const State& s) const {
    // PHYSICS.md §1.10: the solids move at most a quarter cell per step (the paper's
    // displacement bound with margin), and the coupling spring on the fluid side,
    // omega_f^2 = k_int n_c n_j / (rho h^3) with n_c interface markers per cell and about
    // n_j = 2 nodes per marker, stays below omega_f dt = 1.5 (explicit: stable below 2).
    const Real h = params_.liquid.cell_size;
    Real vmax = 0;
    for (const Vec3& v : s.solid.v) vmax = std::max(vmax, v.norm());
    const int per_cell = params_.coupling.interface_markers_per_cell > 0
                             ? params_.coupling.interface_markers_per_cell
                             : params_.liquid.markers_per_cell;
    const Real omega_f = std::sqrt(k_ * Real(per_cell) * 2 / (params_.liquid.density * h * h * h));
    Real dt = std::min(fluid_.max_stable_dt(s.fluid), Real(1.5) / omega_f);
    if (vmax > 0) dt = std::min(dt, Real(0.25) * h / vmax);
    return dt;
}

void Genevaux2003::pair_forces(const SpringMass::State& solid, const std::vector<Vec3>& x,
                               const std::vector<Vec3>& v, std::vector<Vec3>& node_force,
                               std::vector<Vec3>& marker_force, std::size_t* pairs,
                               std::vector<std::uint32_t>* per_node) const {
    NeighborGrid nodes;
    nodes.build(solid.x, radius_);
    node_force.assign(solid.x.size(), Vec3::Zero());
    marker_force.assign(x.size(), Vec3::Zero());
    if (per_node) per_node->assign(solid.x.size(), 0);
    std::size_t count = 0;
    // Sequential, in marker order: the sums are the same on every run and thread count.
    for (std::size_t i = 0; i < x.size(); ++i)
        nodes.for_each_neighbor(x[i], radius_, [&](std::uint32_t j, Real d2) {
            const Real d = std::sqrt(d2);
            if (!(d > 0)) return;
            const Vec3 n = (x[i] - solid.x[j]) / d;  // from the node to the marker
            // PHYSICS.md §1.6: f = -k_int (d - d_int) - lambda_int d', d_int = R.
            const Real rate = (v[i] - solid.v[j]).dot(n);
            const Real f = -k_ * (d - radius_) - damping_ * rate;
            marker_force[i] += f * n;
            node_force[j] -= f * n;
            ++count;
            if (per_node) ++(*per_node)[j];
        });
    if (pairs) *pairs = count;
}

void Genevaux2003::exclude_solid_cells(const State& s) {
    // Cells within R of a node are the solid's: reseeding must not fill them with liquid.
    const MacGrid& g = s.fluid.grid;
    const Real h = g.cell_size();
    const Vec3i n = g.cells();
    auto& mask = fluid_.reseed_exclusion();
    mask.assign(g.cell_count(), 0);
    for (const Vec3& x : s.solid.x) {
        const Vec3i lo = ((x - g.origin()).array() / h - radius_ / h).floor().cast<int>().max(0);
        const Vec3i hi =
            ((x - g.origin()).array() / h + radius_ / h).floor().cast<int>().min(n.array() - 1);
        for (int k = lo.z(); k <= hi.z(); ++k)
            for (int j = lo.y(); j <= hi.y(); ++j)
                for (int i = lo.x(); i <= hi.x(); ++i)
                    mask[(std::size_t(k) * n.y() + j) * n.x() + i] = 1;
    }
}

void Genevaux2003::immerse_solids(const std::vector<Vec3>& x, const std::vector<Vec3>& v) {
    ImmersedSolids& im = fluid_.immersed_solids();
    const MacGrid& g = fluid_.external_acceleration();  // the liquid's layout
    if (im.empty()) {
        im.mass = im.volume = im.momentum = MacGrid(g.cells(), g.origin(), g.cell_size());
        im.cell_volume = g.make_cell_grid<Real>();
    }
    for (MacGrid* grid : {&im.mass, &im.volume, &im.momentum})
        for (int a = 0; a < 3; ++a)
            std::fill(grid->face(a).values().begin(), grid->face(a).values().end(), Real(0));
    std::fill(im.cell_volume.values().begin(), im.cell_volume.values().end(), Real(0));
    const auto& solids = params_.solids.solids;
    for (std::size_t n = 0; n < x.size(); ++n) {
        const Real m = solid_.masses()[n];
        const Real volume = m / solids[solid_.solid_of()[n]].density;
        for (int a = 0; a < 3; ++a) {
            im.mass.face(a).splat(x[n], m);
            im.volume.face(a).splat(x[n], volume);
            im.momentum.face(a).splat(x[n], m * v[n][a]);
        }
        im.cell_volume.splat(x[n], volume);
    }
}

void Genevaux2003::apply_pressure_impulse(const std::vector<Vec3>& x, std::vector<Vec3>& v) const {
    // Per node, the pressure's impulse on the solids' share of the faces, gathered with the
    // weights it was splatted with. Per solid, only its affine part is applied (the mass-
    // weighted least-squares fit dv = dV + A (x - c)): a projection in the mass inner product
    // onto a space that holds the translations and rotations, so the solid receives exactly
    // the impulse and the angular impulse of the pressure, and a uniform squeeze or shear,
    // while the lattice's node-scale modes, which the grid cannot resolve, are left alone
    // (applied node by node, its noise kept them ringing and crumpled a floating ball).
    const MacGrid& change = fluid_.solid_velocity_change();
    const auto& masses = solid_.masses();
    const auto& solid_of = solid_.solid_of();
    const std::size_t solids = params_.solids.solids.size();
    std::vector<Real> mass(solids, 0);
    std::vector<Vec3> centre(solids, Vec3::Zero()), mean(solids, Vec3::Zero());
    std::vector<Vec3> dv(x.size());
    for (std::size_t n = 0; n < x.size(); ++n) {
        dv[n] = change.velocity(x[n]);
        const std::uint32_t b = solid_of[n];
        mass[b] += masses[n];
        centre[b] += masses[n] * x[n];
        mean[b] += masses[n] * dv[n];
    }
    std::vector<Mat3> spread(solids, Mat3::Zero()), moment(solids, Mat3::Zero());
    for (std::size_t b = 0; b < solids; ++b) {
        centre[b] /= mass[b];
        mean[b] /= mass[b];
    }
    for (std::size_t n = 0; n < x.size(); ++n) {
        const std::uint32_t b = solid_of[n];
        const Vec3 r = x[n] - centre[b];
        spread[b] += masses[n] * r * r.transpose();
        moment[b] += masses[n] * (dv[n] - mean[b]) * r.transpose();
    }
    std::vector<Mat3> affine(solids);
    for (std::size_t b = 0; b < solids; ++b) affine[b] = moment[b] * pseudo_inverse(spread[b]);
    for (std::size_t n = 0; n < x.size(); ++n) {
        const std::uint32_t b = solid_of[n];
        v[n] += mean[b] + affine[b] * (x[n] - centre[b]);
    }
}

void Genevaux2003::step(State& s, Real dt) {
    exchange_ = Exchange();
    // The nodes where the step starts: the liquid's cells are labelled from its markers there,
    // so the solids enter its pressure solve there too.
    const std::vector<Vec3> start = s.solid.x;
    std::vector<Vec3> x, v, node_force, marker_force, marker_sum;
    {
        auto t = timers_.time("coupling");
        // Interface markers: those near a node (within the nodes' bounds padded by R), the
        // first interface_markers_per_cell of each cell when a subset is asked for.
        Aabb near;
        for (const Vec3& p : s.solid.x) near.extend(p);
        near.min.array() -= radius_;
        near.max.array() += radius_;
        const MacGrid& g = s.fluid.grid;
        const int limit = params_.coupling.interface_markers_per_cell;
        std::vector<std::uint8_t> taken(limit > 0 ? g.cell_count() : 0, 0);
        const auto cell = g.make_cell_grid<std::uint8_t>();
        for (const Vec3& p : s.fluid.markers.position) {
            if (limit > 0) {
                const Vec3i c = ((p - g.origin()) / g.cell_size()).array().floor().cast<int>();
                if (!cell.in_bounds(c.x(), c.y(), c.z())) continue;
                auto& n = taken[cell.index(c.x(), c.y(), c.z())];
                if (n >= limit) continue;
                ++n;
            }
            if (!near.contains(p)) continue;
            x.push_back(p);
            v.push_back(g.velocity(p));
        }
    }
    // Sub-cycle the solids with the markers frozen (PHYSICS.md §1.10): the coupling spring
    // on a node, omega^2 = k_int n / m with its n markers, joins the network's own bound.
    std::vector<std::uint32_t> per_node;
    {
        auto t = timers_.time("coupling");
        pair_forces(s.solid, x, v, node_force, marker_force, &exchange_.pairs, &per_node);
    }
    Real extra = 0;
    for (std::size_t j = 0; j < per_node.size(); ++j) {
        const Real m = solid_.masses()[j];
        extra = std::max(extra,
                         std::sqrt(k_ * Real(per_node[j]) / m) + damping_ * Real(per_node[j]) / m);
    }
    const int n_sub = solid_.substeps(dt, extra);
    exchange_.substeps = n_sub;
    marker_sum.assign(x.size(), Vec3::Zero());
    for (int sub = 0; sub < n_sub; ++sub) {
        if (sub > 0) {
            auto t = timers_.time("coupling");
            pair_forces(s.solid, x, v, node_force, marker_force, nullptr, nullptr);
        }
        for (std::size_t i = 0; i < x.size(); ++i) marker_sum[i] += marker_force[i];
        for (const Vec3& f : node_force) exchange_.force_on_nodes += f / Real(n_sub);
        solid_.substep(s.solid, dt / Real(n_sub), &node_force);
    }
    {
        auto t = timers_.time("coupling");
        // Marker -> cell -> faces (eq. 3: a face takes half of each neighbouring cell's force
        // component along its axis), then a = F / (rho h^3), the cell's fluid mass.
        MacGrid& ext = fluid_.external_acceleration();
        for (int a = 0; a < 3; ++a)
            std::fill(ext.face(a).values().begin(), ext.face(a).values().end(), Real(0));
        const Real h = ext.cell_size();
        const Real inv_mass = 1 / (params_.liquid.density * h * h * h);
        const auto cell = ext.make_cell_grid<std::uint8_t>();
        for (std::size_t i = 0; i < x.size(); ++i) {
            const Vec3 f = marker_sum[i] / Real(n_sub);
            exchange_.force_on_markers += f;
            const Vec3i c = ((x[i] - ext.origin()) / h).array().floor().cast<int>();
            if (!cell.in_bounds(c.x(), c.y(), c.z())) continue;
            for (int a = 0; a < 3; ++a) {
                const Vec3i hi = c + Vec3i::Unit(a);
                ext.face(a)(c.x(), c.y(), c.z()) += Real(0.5) * f[a] * inv_mass;
                ext.face(a)(hi.x(), hi.y(), hi.z()) += Real(0.5) * f[a] * inv_mass;
            }
        }
        for (int a = 0; a < 3; ++a)
            for (Real acc : ext.face(a).values()) exchange_.face_force[a] += acc / inv_mass;
        exclude_solid_cells(s);
    }
    immerse_solids(start, s.solid.v);
    fluid_.step(s.fluid, dt);
    {
        auto t = timers_.time("coupling");
        apply_pressure_impulse(start, s.solid.v);
    }
    s.time += dt;
    // The shared clock is the fluid's; the solid's substeps sum to the same up to round-off.
    s.solid.time = s.time;
}

const StageTimers& Genevaux2003::timers() const {
    all_timers_ = timers_;
    for (const auto& [name, e] : fluid_.timers().entries()) all_timers_.add(name, e.seconds);
    for (const auto& [name, e] : solid_.timers().entries()) all_timers_.add(name, e.seconds);
    return all_timers_;
}

ParticleSet Genevaux2003::frame(const State& s) const {
    ParticleSet out = fluid_.frame(s.fluid);
    const std::size_t markers = out.size();
    const ParticleSet nodes = solid_.frame(s.solid);
    out.resize(markers + nodes.size());
    const Real fluids = Real(phase_names().size());
    auto& v = out.vector("v");
    auto& phase = out.scalar("phase");
    auto& radius = out.scalar("radius");
    for (std::size_t n = 0; n < nodes.size(); ++n) {
        out.position[markers + n] = nodes.position[n];
        v[markers + n] = nodes.vector("v")[n];
        phase[markers + n] = fluids + nodes.scalar("phase")[n];
        radius[markers + n] = nodes.scalar("radius")[n];
    }
    return out;
}

Json Genevaux2003::stats(const State& s) const {
    Json out = fluid_.stats(s.fluid);
    out["solids"] = solid_.stats(s.solid);
    return out;
}

void Genevaux2003::save(const State& s, std::ostream& out) const {
    CheckpointWriter w(out);
    w.string(kName);
    w.pod(s.time);
    fluid_.save(s.fluid, out);
    solid_.save(s.solid, out);
}

Genevaux2003::State Genevaux2003::load(std::istream& in) const {
    CheckpointReader r(in);
    if (r.string() != kName) throw IoError(std::string("checkpoint is not a ") + kName + " state");
    State s;
    s.time = r.pod<Real>();
    s.fluid = fluid_.load(in);
    s.solid = solid_.load(in);
    return s;
}

}  // namespace tide::solvers
