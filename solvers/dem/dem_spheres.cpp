#include "solvers/dem/dem_spheres.h"

#include <cmath>
#include <numbers>

#include "core/checkpoint.h"
#include "core/parallel.h"

namespace tide::solvers {
namespace {

/// Cundall & Strack's linear contact on the particle moving at v_rel relative to the other,
/// n pointing from the other towards it: spring k*delta against penetration delta, a dashpot
/// on the normal approach speed (v_rel.n < 0 when approaching), and tangential friction
/// opposing the sliding velocity, capped at mu * |F_n| (Coulomb).
Vec3 contact_force(Real delta, const Vec3& n, const Vec3& v_rel, Real k, Real c, Real mu) {
    const Real vn = v_rel.dot(n);
    // Not clamped at zero: the brief pull as a contact separates is what makes the linear
    // model's restitution exactly e (clamping it raises e = 0.3 to about 0.38).
    const Real fn = k * delta - c * vn;
    Vec3 vt = v_rel - vn * n;
    Vec3 f = fn * n;
    const Real vt_norm = vt.norm();
    if (vt_norm > Real(1e-12)) f -= std::min(mu * std::abs(fn), c * vt_norm) * (vt / vt_norm);
    return f;
}

}  // namespace

DemSpheres::DemSpheres(DemParams params, const SceneContext& context)
    : params_(std::move(params)), context_(context) {
    const Real r = params_.particle_radius;
    mass_ = Real(4.0 / 3.0 * std::numbers::pi) * r * r * r * params_.density;
    damping_pair_ = dashpot(params_.restitution, mass_ / 2);
    if (context_.obstacles)
        for (std::size_t i = 0; i < context_.obstacles->size(); ++i)
            damping_wall_.push_back(dashpot((*context_.obstacles)[i].contact.restitution, mass_));
    for (const auto& src : params_.sources)
        if (std::find(phases_.begin(), phases_.end(), src.fluid) == phases_.end())
            phases_.push_back(src.fluid);
}

/// Dashpot c_n giving restitution e for a contact of effective mass m (c = 2 zeta sqrt(m k)).
Real DemSpheres::dashpot(Real restitution, Real effective_mass) const {
    return 2 * restitution_damping_ratio(restitution) *
           std::sqrt(effective_mass * params_.stiffness);
}

DemParams DemSpheres::read_params(JsonReader& b) {
    DemParams p;
    b.read("particle_radius", p.particle_radius, Range::positive(),
           "particle radius r [m]; particles start on a lattice of spacing 2r");
    b.read("density", p.density, Range::positive(), "material density [kg/m^3]");
    b.read("stiffness", p.stiffness, Range::positive(), "normal contact spring k_n [N/m]");
    b.read("restitution", p.restitution, Range::closed(0.01, 1),
           "coefficient of restitution of particle-particle contacts [-]");
    b.read("friction", p.friction, Range::non_negative(), "Coulomb friction coefficient [-]");
    b.read("jitter", p.jitter, Range::closed(0, 0.5),
           "random offset of the start lattice [fraction of r]");
    b.read("seed", p.seed, Range::at_least(0), "seed of the start jitter");
    for (auto& s : b.objects("sources", "where particles start: spheres and boxes")) {
        DemSource src;
        src.region = read_region(s);
        s.read("fluid", src.fluid, "name of the fluid (one mesh and material per fluid)");
        s.finish();
        p.sources.push_back(src);
    }
    if (p.sources.empty()) b.fail("sources", "at least one source is needed");
    return p;
}

void DemSpheres::init(State& s) const {
    const Real r = params_.particle_radius, spacing = 2 * r;
    std::mt19937 rng(std::uint32_t(params_.seed));
    std::uniform_real_distribution<Real> jitter(-params_.jitter * r, params_.jitter * r);
    auto& p = s.particles;
    p = ParticleSet();
    std::vector<Vec3> velocity;
    std::vector<Real> phase;
    for (const auto& src : params_.sources) {
        const Aabb box = src.region.bounds();
        const Real id =
            Real(std::find(phases_.begin(), phases_.end(), src.fluid) - phases_.begin());
        // Position, velocity, phase and radius, the contact search and a frame's copy.
        check_lattice_budget(context_, "dem_spheres", box.size(), spacing, 24.0 * sizeof(Real));
        Vec3i n = ((box.size() / spacing).array().floor()).cast<int>().cwiseMax(1);
        for (int k = 0; k < n.z(); ++k)
            for (int j = 0; j < n.y(); ++j)
                for (int i = 0; i < n.x(); ++i) {
                    Vec3 x = box.min + spacing * Vec3(i + 0.5, j + 0.5, k + 0.5);
                    if (!src.region.contains(x)) continue;
                    x += Vec3(jitter(rng), jitter(rng), jitter(rng));
                    p.position.push_back(x);
                    velocity.push_back(src.region.velocity);
                    phase.push_back(id);
                }
    }
    p.add_vector("v") = velocity;
    p.add_scalar("phase") = phase;
    s.time = 0;
}

Real DemSpheres::max_stable_dt(const State& s) const {
    // A contact lasts t_c = pi sqrt(m_eff / k); resolve it with 20 steps (pairs: m_eff = m/2),
    // and move no particle by more than a fifth of its radius per step.
    const Real contact_time = Real(std::numbers::pi) * std::sqrt(mass_ / 2 / params_.stiffness);
    Real v_max = 0;
    for (const auto& v : s.particles.vector("v")) v_max = std::max(v_max, v.norm());
    // (and the surface of a moving obstacle, which the spheres meet)
    if (context_.obstacles) v_max = std::max(v_max, context_.obstacles->max_surface_speed());
    Real dt = contact_time / 20;
    if (v_max > 0) dt = std::min(dt, Real(0.2) * params_.particle_radius / v_max);
    return dt;
}

void DemSpheres::compute_forces(const State& s) {
    const auto& x = s.particles.position;
    const auto& v = s.particles.vector("v");
    const Real r = params_.particle_radius, k = params_.stiffness, mu = params_.friction;
    {
        auto t = timers_.time("neighbors");
        grid_.build(x, 2 * r);
    }
    auto t = timers_.time("contacts");
    force_.resize(x.size());
    const ObstacleSet* obstacles = context_.obstacles;
    parallel_for(
        0, x.size(),
        [&](std::size_t i) {
            Vec3 f = Vec3::Zero();
            grid_.for_each_neighbor(x[i], 2 * r, [&](std::uint32_t j, Real d2) {
                if (j == i || d2 <= Real(1e-24)) return;
                const Real d = std::sqrt(d2);
                const Vec3 n = (x[i] - x[j]) / d;
                f += contact_force(2 * r - d, n, v[i] - v[j], k, damping_pair_, mu);
            });
            if (obstacles && !obstacles->empty()) {
                ObstacleHit hit = obstacles->closest(x[i]);
                if (hit.distance < r) {
                    const Obstacle& o = (*obstacles)[std::size_t(hit.index)];
                    f += contact_force(r - hit.distance, hit.normal, v[i] - o.velocity(x[i]), k,
                                       damping_wall_[std::size_t(hit.index)], o.contact.friction);
                }
            }
            force_[i] = f;
        },
        512);
}

void DemSpheres::integrate(State& s, Real dt) const {
    auto& x = s.particles.position;
    auto& v = s.particles.vector("v");
    const Vec3 g = context_.gravity;
    const Aabb domain = context_.domain;
    // Symplectic Euler: v(t+dt) from forces at t, then x(t+dt) from v(t+dt).
    parallel_for(
        0, x.size(),
        [&](std::size_t i) {
            v[i] += dt * (force_[i] / mass_ + g);
            x[i] += dt * v[i];
        },
        2048);
    for (std::size_t i = 0; i < x.size(); ++i) {
        if (!x[i].allFinite() || !(v[i].norm() <= context_.max_speed))  // NaN fails too
            throw NumericalError(
                "dem_spheres: particle " + std::to_string(i) +
                (x[i].allFinite() && v[i].allFinite() ? " is faster than limits.max_speed"
                                                      : " has a non-finite position or velocity") +
                " at t = " + std::to_string(s.time) + " s; lower the time step or stiffness");
        if (!domain.contains(x[i]))
            throw NumericalError("dem_spheres: particle " + std::to_string(i) +
                                 " left the domain at (" + std::to_string(x[i].x()) + ", " +
                                 std::to_string(x[i].y()) + ", " + std::to_string(x[i].z()) +
                                 ") at t = " + std::to_string(s.time) +
                                 " s; enclose the scene with obstacles or enlarge the domain");
    }
}

void DemSpheres::step(State& s, Real dt) {
    compute_forces(s);
    {
        auto t = timers_.time("integrate");
        integrate(s, dt);
    }
    s.time += dt;
}

ParticleSet DemSpheres::frame(const State& s) const {
    ParticleSet out = s.particles;
    out.add_scalar("radius").assign(out.size(), params_.particle_radius);
    return out;
}

Json DemSpheres::stats(const State& s) const {
    const auto& v = s.particles.vector("v");
    double energy = 0;
    for (const Vec3& vi : v) energy += 0.5 * mass_ * double(vi.squaredNorm());
    return {{"mass_kg", double(mass_) * double(v.size())}, {"kinetic_energy_j", energy}};
}

void DemSpheres::save(const State& s, std::ostream& out) const {
    CheckpointWriter w(out);
    w.string("dem_spheres");
    w.pod(s.time);
    w.particles(s.particles);
}

DemSpheres::State DemSpheres::load(std::istream& in) const {
    CheckpointReader r(in);
    if (r.string() != "dem_spheres") throw IoError("checkpoint is not a dem_spheres state");
    State s;
    s.time = r.pod<Real>();
    s.particles = r.particles();
    if (!s.particles.has_vector("v") || !s.particles.has_scalar("phase"))
        throw IoError("dem_spheres checkpoint lacks velocity or phase");
    return s;
}

}  // namespace tide::solvers
