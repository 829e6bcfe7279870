#include "solvers/viscous/viscous_kim2000.h"

#include <cmath>

#include "core/checkpoint.h"
#include "core/parallel.h"

namespace tide::solvers {

ViscousKim2000::ViscousKim2000(ViscousParams params, const SceneContext& context)
    : params_(std::move(params)), context_(context) {
    const Real spacing = params_.spacing;
    mass_ = params_.density * spacing * spacing * spacing;
    // m = 4, n = 2; B = kappa d0^3 / 2 and A = B d0^2 give phi'(d0) = -kappa (§3.1). The
    // shift that makes phi(d_c) = 0 moves the rest distance out to d_rest > d0; the lattice
    // starts at rest, so d0 is chosen to put d_rest at `spacing` (else the blob would burst
    // from its first step).
    auto set_potential = [&](Real d0) {
        B_ = params_.pair_stiffness * d0 * d0 * d0 / 2;
        A_ = B_ * d0 * d0;
        dc_ = params_.cutoff * d0;
        shift_ = A_ / std::pow(dc_, 4) - B_ / (dc_ * dc_);
    };
    set_potential(1);
    Real lo = 1, hi = params_.cutoff * (1 - 1e-9);  // phi(lo) > 0 > phi(hi)
    for (int i = 0; i < 100; ++i) {
        const Real mid = 0.5 * (lo + hi);
        (A_ / std::pow(mid, 4) - B_ / (mid * mid) - shift_ > 0 ? lo : hi) = mid;
    }
    rest_ratio_ = 0.5 * (lo + hi);
    set_potential(spacing / rest_ratio_);
    for (const auto& src : params_.sources) {
        auto it = std::find(phases_.begin(), phases_.end(), src.fluid);
        if (it == phases_.end()) {
            phases_.push_back(src.fluid);
            stickiness_.push_back(src.stickiness >= 0 ? src.stickiness : params_.stickiness);
        }
    }
    // rho_ref: the density weight sum of the rest packing (the start lattice).
    rho_ref_ = 0;
    const int n = int(std::ceil(params_.cutoff));
    for (int i = -n; i <= n; ++i)
        for (int j = -n; j <= n; ++j)
            for (int k = -n; k <= n; ++k)
                if (i || j || k)
                    rho_ref_ += weight(spacing * std::sqrt(Real(i * i + j * j + k * k)));
}

ViscousParams ViscousKim2000::read_params(JsonReader& b) {
    ViscousParams p;
    b.read("spacing", p.spacing, Range::positive(),
           "rest distance of the particle network and its start lattice [m]");
    b.read("density", p.density, Range::positive(), "liquid density; mass = density d0^3 [kg/m^3]");
    b.read("pair_stiffness", p.pair_stiffness, Range::positive(),
           "kappa: stiffness of the attraction-repulsion force, its slope at d0 [N/m]");
    b.read("cutoff", p.cutoff, Range::closed(1.5, 3), "interaction radius d_c / d0 [-]");
    b.read("friction", p.friction, Range::non_negative(),
           "alpha_0: density-dependent pair friction, the viscosity [N s/m]");
    b.read("contact_stiffness", p.contact_stiffness, Range::positive(),
           "k_c: obstacle penalty spring [N/m]");
    b.read("contact_damping", p.contact_damping, Range::non_negative(),
           "c_c: damping of the normal approach to obstacles [N s/m]");
    b.read("contact_friction", p.contact_friction, Range::non_negative(),
           "mu_t: damping of sliding along obstacles [N s/m]");
    b.read("stickiness", p.stickiness, Range::non_negative(),
           "sigma_s: glue per unit mass; above g a blob holds to a ceiling [m/s^2]");
    b.read("cfl", p.cfl, Range::closed(0.01, 1), "largest move per step as a fraction of d0");
    for (auto& s : b.objects("sources", "blobs of liquid: boxes, spheres, meshes")) {
        ViscousSource src;
        src.region = read_region(s);
        s.read("fluid", src.fluid, "name of the substance (one surface and material each)");
        s.read("stickiness", src.stickiness, Range::at_least(-1),
               "this substance's sigma_s [m/s^2]; -1 takes the solver's");
        s.finish();
        p.sources.push_back(src);
    }
    if (p.sources.empty()) b.fail("sources", "at least one source is needed");
    return p;
}

Real ViscousKim2000::pair_force(Real d) const { return pair_force_squared(d * d); }

Real ViscousKim2000::pair_force_squared(Real d2) const {
    if (d2 >= dc_ * dc_) return 0;
    // Clamped below spacing / 2: no blow-up when two particles come too close.
    d2 = std::max(d2, params_.spacing * params_.spacing / 4);
    return A_ / (d2 * d2) - B_ / d2 - shift_;
}

Real ViscousKim2000::weight(Real d) const { return weight_squared(d * d); }

Real ViscousKim2000::weight_squared(Real d2) const {
    if (d2 >= dc_ * dc_) return 0;
    const Real q = 1 - d2 / (dc_ * dc_);
    return q * q * q;
}

void ViscousKim2000::init(State& s) const {
    const Real d0 = params_.spacing;
    auto& p = s.particles;
    p = ParticleSet();
    std::vector<Vec3> velocity;
    std::vector<Real> phase;
    for (const auto& src : params_.sources) {
        const Aabb box = src.region.bounds();
        const Real id =
            Real(std::find(phases_.begin(), phases_.end(), src.fluid) - phases_.begin());
        // A hair over the division: 0.08 / 0.01 must give 8 cells, not 7.99999 -> 7.
        check_lattice_budget(context_, "viscous_kim2000", box.size(), d0, 40.0 * sizeof(Real));
        const Vec3i n = ((box.size() / d0).array() + 1e-6).floor().cast<int>().cwiseMax(1);
        for (int k = 0; k < n.z(); ++k)
            for (int j = 0; j < n.y(); ++j)
                for (int i = 0; i < n.x(); ++i) {
                    const Vec3 x = box.min + d0 * Vec3(i + 0.5, j + 0.5, k + 0.5);
                    if (!src.region.contains(x)) continue;
                    p.position.push_back(x);
                    velocity.push_back(src.region.velocity);
                    phase.push_back(id);
                }
    }
    p.add_vector("v") = velocity;
    p.add_scalar("phase") = phase;
    p.add_scalar("stuck").assign(p.size(), 0);
    p.add_scalar("contacts").assign(p.size(), 0);
    s.history.clear();
    s.time = 0;
}

Real ViscousKim2000::max_stable_dt(const State& s) const {
    // §3.7: the pair network (omega^2 ~ 12 kappa / m), the explicit friction (dt < m / sum
    // alpha w, at twice the rest density), the contact penalty, and a move of cfl d0.
    const Real omega = std::sqrt(12 * params_.pair_stiffness / mass_);
    Real dt = 0.5 / omega;
    if (params_.friction > 0)
        dt = std::min(dt, Real(0.5) * mass_ / (params_.friction * 2 * rho_ref_ * 2));
    dt = std::min(dt, Real(0.25) * std::sqrt(mass_ / params_.contact_stiffness));
    Real v_max = 0;
    for (const auto& v : s.particles.vector("v")) v_max = std::max(v_max, v.norm());
    // (and the surface of a moving obstacle, which the particles meet)
    if (context_.obstacles) v_max = std::max(v_max, context_.obstacles->max_surface_speed());
    if (v_max > 0) dt = std::min(dt, params_.cfl * params_.spacing / v_max);
    return dt;
}

/// The pull on each particle: pair forces, density-dependent friction, gravity (§3.1).
void ViscousKim2000::forces(const State& s) {
    const auto& x = s.particles.position;
    const auto& v = s.particles.vector("v");
    {
        auto t = timers_.time("neighbors");
        grid_.build(x, dc_);
    }
    auto t = timers_.time("forces");
    density_.resize(x.size());
    parallel_for(
        0, x.size(),
        [&](std::size_t i) {
            Real rho = 0;
            grid_.for_each_neighbor(x[i], dc_, [&](std::uint32_t j, Real d2) {
                if (j != i) rho += weight_squared(d2);
            });
            density_[i] = rho;
        },
        512);
    pull_.resize(x.size());
    const Vec3 gravity = mass_ * context_.gravity;
    parallel_for(
        0, x.size(),
        [&](std::size_t i) {
            Vec3 f = gravity;
            grid_.for_each_neighbor(x[i], dc_, [&](std::uint32_t j, Real d2) {
                if (j == i || d2 <= Real(1e-24)) return;
                const Real d = std::sqrt(d2);
                const Vec3 n = (x[i] - x[j]) / d;
                const Real w = weight(d);
                const Real alpha = params_.friction * (density_[i] + density_[j]) / (2 * rho_ref_);
                f += pair_force(d) * n - alpha * w * (v[i] - v[j]);
            });
            pull_[i] = f;
        },
        512);
}

/// Penalty contact, stickiness and its release, the collision history (§3.2); then
/// symplectic Euler.
void ViscousKim2000::contacts(State& s) {
    auto t = timers_.time("contacts");
    auto& x = s.particles.position;
    auto& v = s.particles.vector("v");
    auto& stuck = s.particles.scalar("stuck");
    auto& count = s.particles.scalar("contacts");
    const auto& phase = s.particles.scalar("phase");
    const ObstacleSet* obstacles = context_.obstacles;
    const Real r_p = 0.6 * params_.spacing;    // the contact radius: the layer's thickness e
    const Real reach = 0.1 * params_.spacing;  // "in contact" a little before touching
    events_.resize(x.size());
    new_contact_.assign(x.size(), 0);
    parallel_for(
        0, x.size(),
        [&](std::size_t i) {
            Vec3 f = pull_[i];
            if (obstacles && !obstacles->empty()) {
                const ObstacleHit hit = obstacles->closest(x[i]);
                const Real delta = r_p - hit.distance;
                if (hit.index >= 0 && delta > -reach) {
                    const Obstacle& o = (*obstacles)[std::size_t(hit.index)];
                    const Vec3& N = hit.normal;
                    const Vec3 vr = v[i] - o.velocity(x[i]);
                    const Vec3 vt = vr - vr.dot(N) * N;
                    if (delta > 0)
                        f += (params_.contact_stiffness * delta -
                              params_.contact_damping * vr.dot(N)) *
                             N;
                    const Real glue = stickiness_[std::size_t(std::lround(phase[i]))] * mass_;
                    if (stuck[i] != 0 && pull_[i].dot(N) > glue) {
                        stuck[i] = 0;  // pulled off harder than the glue holds
                    } else if (glue > 0) {
                        if (stuck[i] == 0) {
                            stuck[i] = 1;
                            new_contact_[i] = 1;
                            events_[i] = {s.time, std::uint32_t(i), hit.index,
                                          x[i] - hit.distance * N};
                        }
                        f -= glue * N;
                    }
                    if (delta > 0 || stuck[i] != 0) f -= params_.contact_friction * vt;
                } else {
                    stuck[i] = 0;  // nothing near: free
                }
            }
            pull_[i] = f;  // now the total force
        },
        512);
    for (std::size_t i = 0; i < x.size(); ++i)
        if (new_contact_[i]) {
            s.history.push_back(events_[i]);
            count[i] += 1;
        }
}

void ViscousKim2000::step(State& s, Real dt) {
    forces(s);
    contacts(s);
    auto t = timers_.time("integrate");
    auto& x = s.particles.position;
    auto& v = s.particles.vector("v");
    parallel_for(
        0, x.size(),
        [&](std::size_t i) {
            v[i] += dt * pull_[i] / mass_;
            x[i] += dt * v[i];
        },
        2048);
    for (std::size_t i = 0; i < x.size(); ++i) {
        if (!x[i].allFinite() || !(v[i].norm() <= context_.max_speed))
            throw NumericalError("viscous_kim2000: particle " + std::to_string(i) +
                                 (x[i].allFinite() && v[i].allFinite()
                                      ? " is faster than limits.max_speed"
                                      : " has a non-finite position or velocity") +
                                 " at t = " + std::to_string(s.time) +
                                 " s; lower pair_stiffness or contact_stiffness");
        if (!context_.domain.contains(x[i]))
            throw NumericalError("viscous_kim2000: particle " + std::to_string(i) +
                                 " left the domain at t = " + std::to_string(s.time) +
                                 " s; enclose the scene or enlarge the domain");
    }
    s.time += dt;
}

ParticleSet ViscousKim2000::frame(const State& s) const {
    ParticleSet out = s.particles;
    out.add_scalar("radius").assign(out.size(), params_.spacing / 2);
    // The collision history per particle: time and point of its latest first contact.
    auto& when = out.add_scalar("contact_time");
    auto& where = out.add_vector("contact_point");
    when.assign(out.size(), -1);
    where.assign(out.size(), Vec3::Zero());
    for (const ContactEvent& e : s.history) {
        when[e.particle] = e.time;
        where[e.particle] = e.point;
    }
    return out;
}

Json ViscousKim2000::stats(const State& s) const {
    const auto& v = s.particles.vector("v");
    const auto& stuck = s.particles.scalar("stuck");
    double energy = 0;
    long stuck_count = 0;
    for (std::size_t i = 0; i < v.size(); ++i) {
        energy += 0.5 * mass_ * double(v[i].squaredNorm());
        stuck_count += stuck[i] > 0;
    }
    return {{"mass_kg", double(mass_) * double(v.size())},
            {"kinetic_energy_j", energy},
            {"stuck_particles", stuck_count}};
}

void ViscousKim2000::save(const State& s, std::ostream& out) const {
    CheckpointWriter w(out);
    w.string("viscous_kim2000");
    w.pod(s.time);
    w.particles(s.particles);
    w.array(s.history);
}

ViscousKim2000::State ViscousKim2000::load(std::istream& in) const {
    CheckpointReader r(in);
    if (r.string() != "viscous_kim2000") throw IoError("checkpoint is not a viscous_kim2000 state");
    State s;
    s.time = r.pod<Real>();
    s.particles = r.particles();
    s.history = r.array<ContactEvent>();
    for (const char* a : {"phase", "stuck", "contacts"})
        if (!s.particles.has_scalar(a))
            throw IoError(std::string("viscous_kim2000 checkpoint lacks ") + a);
    return s;
}

}  // namespace tide::solvers
