#include "solvers/spring_mass/spring_mass.h"

#include <array>
#include <cmath>
#include <filesystem>
#include <numbers>
#include <set>

#include "core/checkpoint.h"
#include "core/log.h"
#include "core/neighbors.h"
#include "core/parallel.h"

namespace tide::solvers {
namespace {

constexpr const char* kName = "spring_mass";

/// The 13 lattice offsets of one half of the 26 neighbours: each spring is made once.
const std::array<Vec3i, 13> kHalfNeighbours = {
    Vec3i(1, 0, 0),  Vec3i(0, 1, 0),  Vec3i(0, 0, 1),   Vec3i(1, 1, 0),  Vec3i(1, -1, 0),
    Vec3i(1, 0, 1),  Vec3i(1, 0, -1), Vec3i(0, 1, 1),   Vec3i(0, 1, -1), Vec3i(1, 1, 1),
    Vec3i(1, 1, -1), Vec3i(1, -1, 1), Vec3i(1, -1, -1),
};

/// A box with every face cut into m x m squares (two triangles each), outward.
TriangleMesh subdivided_box_mesh(const Vec3f& lo, const Vec3f& hi, int m) {
    // The corners exactly, so that the faces share their edges' vertices bit for bit and the
    // mesh is closed (lo + (hi - lo) * 1 need not round to hi).
    auto along = [&](int axis, int a) {
        return a == 0   ? lo[axis]
               : a == m ? hi[axis]
                        : lo[axis] + (hi[axis] - lo[axis]) * float(a) / float(m);
    };
    TriangleMesh mesh;
    for (int axis = 0; axis < 3; ++axis)
        for (int side : {0, 1}) {
            const int u = (axis + 1) % 3, v = (axis + 2) % 3;
            const auto base = std::int32_t(mesh.positions.size());
            for (int b = 0; b <= m; ++b)
                for (int a = 0; a <= m; ++a) {
                    Vec3f p;
                    p[axis] = side ? hi[axis] : lo[axis];
                    p[u] = along(u, a);
                    p[v] = along(v, b);
                    mesh.positions.push_back(p);
                }
            for (int b = 0; b < m; ++b)
                for (int a = 0; a < m; ++a) {
                    const std::int32_t p00 = base + b * (m + 1) + a, p10 = p00 + 1,
                                       p01 = p00 + (m + 1), p11 = p01 + 1;
                    // (u, v, axis) is right-handed: counter-clockwise in (u, v) faces +axis.
                    if (side) {
                        mesh.triangles.emplace_back(p00, p10, p11);
                        mesh.triangles.emplace_back(p00, p11, p01);
                    } else {
                        mesh.triangles.emplace_back(p00, p11, p10);
                        mesh.triangles.emplace_back(p00, p01, p11);
                    }
                }
        }
    return mesh;
}

bool valid_name(const std::string& n) {
    if (n.empty()) return false;
    for (char c : n)
        if (!std::isalnum(static_cast<unsigned char>(c)) && c != '_') return false;
    return true;
}

}  // namespace

bool SolidSpec::contains(const Vec3& p) const {
    if (shape == "ball") return (p - center).squaredNorm() <= radius * radius;
    if (shape == "box") return (p.array() >= min.array()).all() && (p.array() <= max.array()).all();
    return mesh->bounds().contains(p) && mesh->distance(p) < 0;
}

Real SolidSpec::volume() const {
    if (shape == "ball") return Real(4.0 / 3.0 * std::numbers::pi) * radius * radius * radius;
    if (shape == "box") return (max - min).prod();
    return Real(mesh_volume(mesh->triangle_mesh()));
}

SpringMass::SpringMass(SpringMassParams params, const SceneContext& context)
    : params_(std::move(params)), context_(context) {
    const std::size_t solids = params_.solids.size();
    for (std::size_t i = 0; i < solids; ++i) build_solid(i);
    first_node_.push_back(rest_.size());
    node_k_.assign(mass_.size(), 0);
    node_damping_.assign(mass_.size(), 0);
    for (const Spring& sp : springs_) {
        node_k_[sp.i] += sp.k;
        node_k_[sp.j] += sp.k;
        node_damping_[sp.i] += sp.damping;
        node_damping_[sp.j] += sp.damping;
    }
    // Contact: each solid's surface as a closed mesh to query, and a node's contact
    // stiffness an eighth of its springs' mean sum: stiff enough to hold a body's weight on
    // a few nodes at a fraction of a spacing; softer, the contact would dominate the bodies'
    // own compliance and rebound alike. Two solids touch with the geometric mean of theirs:
    // with the softer one's a 4 kg steel ball went through a jelly ball to the floor, with
    // the stiffer one's it crushed the jelly's nodes locally into a tangle.
    body_mass_.assign(solids, 0);
    contact_k_.assign(solids, 0);
    for (std::size_t b = 0; b < solids; ++b) {
        const std::size_t first = first_node_[b], last = first_node_[b + 1];
        for (std::size_t n = first; n < last; ++n)
            body_mass_[b] += mass_[n], contact_k_[b] += node_k_[n];
        contact_k_[b] /= Real(8 * (last - first));
        stiffest_contact_ = std::max(stiffest_contact_, contact_k_[b]);
        contacts_ = contacts_ || params_.solids[b].self_contact;
        hulls_.push_back(std::make_unique<MeshObstacle>(params_.solids[b].name, surfaces_[b].rest,
                                                        "solid '" + params_.solids[b].name + "'"));
        hull_fit_.push_back(surfaces_[b].rest_vertices());
        vertex_position_.push_back(hull_fit_.back());
        vertex_velocity_.emplace_back(hull_fit_.back().size(), Vec3::Zero());
    }
    contacts_ = contacts_ || solids > 1;
}

void SpringMass::build_solid(std::size_t index) {
    const SolidSpec& spec = params_.solids[index];
    // Lattice: anchor + spacing * (i, j, k); the nodes are the lattice points inside the
    // shape (a ball keeps those within r - s/2, PHYSICS.md §1.5; a box has its nodes at the
    // centres of n^3 voxels; a mesh at the voxel centres inside it).
    const Vec3 extent = spec.shape == "ball"  ? Vec3::Constant(2 * spec.radius)
                        : spec.shape == "box" ? Vec3(spec.max - spec.min)
                                              : spec.mesh->bounds().size();
    // The node lookup over the lattice, then per node its state, springs and forces.
    check_lattice_budget(context_, "spring_mass", extent, spec.spacing, 4 + 40.0 * sizeof(Real));
    Vec3 anchor, step = Vec3::Constant(spec.spacing);
    Vec3i count;
    std::function<bool(const Vec3&)> keep;
    if (spec.shape == "ball") {
        const int n = int(std::ceil(spec.radius / spec.spacing));
        anchor = spec.center - spec.spacing * Vec3::Constant(Real(n));
        count = Vec3i::Constant(2 * n + 1);
        const Real r = std::max(spec.radius - spec.spacing / 2, Real(0));
        keep = [&, r](const Vec3& p) { return (p - spec.center).norm() <= r + Real(1e-9); };
    } else if (spec.shape == "box") {
        const Vec3 size = spec.max - spec.min;
        for (int a = 0; a < 3; ++a) {
            count[a] = std::max(1, int(std::lround(size[a] / spec.spacing)));
            step[a] = size[a] / Real(count[a]);
        }
        anchor = spec.min + step / 2;
        keep = [](const Vec3&) { return true; };
    } else {
        const Aabb b = spec.mesh->bounds();
        anchor = b.min + step / 2;
        count = ((b.max - b.min) / spec.spacing).array().ceil().cast<int>().max(1);
        keep = [&](const Vec3& p) { return spec.mesh->distance(p) < 0; };
    }
    const std::size_t first = rest_.size();
    first_node_.push_back(first);
    std::vector<std::int32_t> node_at(std::size_t(count.prod()), -1);
    auto lattice_index = [&](const Vec3i& c) {
        return (std::size_t(c.z()) * count.y() + c.y()) * count.x() + c.x();
    };
    std::vector<Vec3i> coords;
    for (int k = 0; k < count.z(); ++k)
        for (int j = 0; j < count.y(); ++j)
            for (int i = 0; i < count.x(); ++i) {
                const Vec3 p = anchor + step.cwiseProduct(Vec3(i, j, k));
                if (!keep(p)) continue;
                node_at[lattice_index({i, j, k})] = std::int32_t(rest_.size());
                rest_.push_back(p);
                coords.emplace_back(i, j, k);
                solid_of_.push_back(std::uint32_t(index));
            }
    const std::size_t nodes = rest_.size() - first;
    if (nodes == 0)
        throw ConfigError("solid '" + spec.name + "': no lattice node inside it; lower spacing " +
                          std::to_string(double(spec.spacing)) + " m");
    const Real m = spec.density * spec.volume() / Real(nodes);
    mass_.resize(rest_.size(), m);

    // Springs to the 26 lattice neighbours with rest length the initial distance. With all
    // springs equal, the lattice's Young modulus is 2.7 k / s (Poisson ratio 0.35: the
    // elastic constants C11 = 13/3 k/s, C12 = C44 = 7/3 k/s of the 6 + 12 + 8 springs).
    const Real s = step.mean();
    const Real k =
        spec.spring_stiffness > 0 ? spec.spring_stiffness : spec.youngs_modulus * s / Real(2.7);
    const Real damping = spec.spring_damping >= 0 ? spec.spring_damping
                                                  : 2 * spec.damping_ratio * std::sqrt(k * m / 2);
    for (std::size_t a = 0; a < nodes; ++a)
        for (const Vec3i& d : kHalfNeighbours) {
            const Vec3i c = coords[a] + d;
            if ((c.array() < 0).any() || (c.array() >= count.array()).any()) continue;
            const std::int32_t b = node_at[lattice_index(c)];
            if (b < 0) continue;
            const auto i = std::uint32_t(first + a), j = std::uint32_t(b);
            springs_.push_back({i, j, (rest_[i] - rest_[j]).norm(), k, damping});
        }

    // Surface mesh embedded in the lattice: each vertex follows its nearest node and that
    // node's axis neighbours towards it, with the affine weights of its rest offset, so a
    // translated, rotated or uniformly stretched lattice carries the mesh exactly.
    Embedding e;
    if (spec.shape == "ball")
        e.rest = icosphere_mesh(spec.center.cast<float>(), float(spec.radius), 3);
    else if (spec.shape == "box")
        e.rest = subdivided_box_mesh(spec.min.cast<float>(), spec.max.cast<float>(),
                                     std::max(4, count.maxCoeff()));
    else
        e.rest = spec.mesh->triangle_mesh();
    for (const Vec3f& vf : e.rest.positions) {
        const Vec3 v = vf.cast<Real>();
        std::size_t best = first;
        Real best_d2 = std::numeric_limits<Real>::infinity();
        for (std::size_t a = first; a < rest_.size(); ++a) {
            const Real d2 = (rest_[a] - v).squaredNorm();
            if (d2 < best_d2) best_d2 = d2, best = a;
        }
        std::array<std::uint32_t, 4> ids{std::uint32_t(best), std::uint32_t(best),
                                         std::uint32_t(best), std::uint32_t(best)};
        std::array<Real, 4> w{1, 0, 0, 0};
        const Vec3i c = coords[best - first];
        for (int axis = 0; axis < 3; ++axis) {
            const Real offset = v[axis] - rest_[best][axis];
            for (int sign : {offset >= 0 ? 1 : -1, offset >= 0 ? -1 : 1}) {
                const Vec3i q = c + sign * Vec3i::Unit(axis);
                if ((q.array() < 0).any() || (q.array() >= count.array()).any()) continue;
                const std::int32_t b = node_at[lattice_index(q)];
                if (b < 0) continue;
                const Real lambda = offset / (rest_[std::size_t(b)][axis] - rest_[best][axis]);
                ids[std::size_t(axis) + 1] = std::uint32_t(b);
                w[std::size_t(axis) + 1] = lambda;
                w[0] -= lambda;
                break;
            }
        }
        // An axis with no neighbour at all (a one-node-thick solid) follows the node; the
        // translation a missing axis cannot express is the rest offset the weights leave.
        e.nodes.push_back(ids);
        e.weights.push_back(w);
        Vec3 carried = Vec3::Zero();
        for (int q = 0; q < 4; ++q) carried += w[q] * rest_[ids[q]];
        e.offset.push_back(v - carried);
    }
    surfaces_.push_back(std::move(e));
}

std::vector<SolidSpec> SpringMass::read_solids(JsonReader& b) {
    std::vector<SolidSpec> solids;
    std::set<std::string> names;
    for (auto& r : b.objects("solids", "spring-mass solids: balls, boxes and closed meshes")) {
        SolidSpec s;
        s.name = "solid" + std::to_string(solids.size() + 1);
        r.read("name", s.name, "file stem and material name of the solid (letters, digits, _)");
        if (!valid_name(s.name)) r.fail("name", "'" + s.name + "' must be letters, digits or _");
        if (!names.insert(s.name).second) r.fail("name", "'" + s.name + "' is used twice");
        r.read_choice("shape", s.shape, {"ball", "box", "mesh"}, "shape of the solid");
        if (s.shape == "ball") {
            r.read("center", s.center, Range{}, "ball centre [m]");
            r.read("radius", s.radius, Range::positive(), "ball radius [m]");
        } else if (s.shape == "box") {
            r.read("min", s.min, Range{}, "box minimum corner [m]");
            r.read("max", s.max, Range{}, "box maximum corner [m]");
            if ((s.max.array() <= s.min.array()).any())
                r.fail("max", "must exceed min on every axis");
        } else {
            std::string file;
            Real scale = 1;
            Vec3 translate = Vec3::Zero();
            if (!r.has("file")) r.fail("file", "missing; required for a solid of shape \"mesh\"");
            r.read("file", file,
                   "closed triangle mesh (OBJ, PLY, STL), relative to the scene file");
            r.read("scale", scale, Range::positive(), "uniform scale of the file's coordinates");
            r.read("translate", translate, Range{}, "offset added after scaling [m]");
            std::filesystem::path path(file);
            if (path.is_relative()) path = std::filesystem::path(r.file()).parent_path() / path;
            try {
                s.mesh = load_mesh_obstacle(s.name, path, scale, translate);
            } catch (const IoError& e) {
                throw IoError(r.file() + ": " + r.key_path("file") + ": " + e.what());
            }
        }
        r.read("spacing", s.spacing, Range::positive(), "lattice spacing of the nodes s [m]");
        r.read("density", s.density, Range::positive(), "density rho_s [kg/m^3] (water: 1000)");
        r.read("youngs_modulus", s.youngs_modulus, Range::positive(),
               "Young's modulus E [Pa]: springs k = E s / 2.7 (rubber 1e5-1e6, jelly 1e3)");
        r.read("spring_stiffness", s.spring_stiffness, Range::non_negative(),
               "raw spring constant k [N/m]; overrides youngs_modulus when > 0");
        r.read("damping_ratio", s.damping_ratio, Range::non_negative(),
               "damping ratio zeta of each spring [-]: 0 rings, 1 is critical");
        r.read("spring_damping", s.spring_damping, Range{},
               "raw spring damping lambda [N s/m]; overrides damping_ratio when >= 0");
        r.read("velocity", s.velocity, Range{}, "initial velocity [m/s]");
        r.read("restitution", s.contact.restitution, Range::closed(0, 1),
               "normal velocity kept after hitting a wall, an obstacle or another solid (of "
               "two solids the lower) [-]");
        r.read("friction", s.contact.friction, Range::non_negative(),
               "Coulomb friction with walls, obstacles and other solids (of two solids the "
               "geometric mean) [-]");
        r.read("self_contact", s.self_contact,
               "nodes far apart in the lattice repel when they meet (a soft body folding onto "
               "itself)");
        r.finish();
        solids.push_back(s);
    }
    return solids;
}

SpringMassParams SpringMass::read_params(JsonReader& b) {
    SpringMassParams p;
    p.solids = read_solids(b);
    if (p.solids.empty()) b.fail("solids", "at least one solid is needed");
    return p;
}

void SpringMass::init(State& s) const {
    s = State();
    s.x = rest_;
    s.v.resize(rest_.size());
    for (std::size_t n = 0; n < rest_.size(); ++n) s.v[n] = params_.solids[solid_of_[n]].velocity;
    s.fitted.clear();
    for (const Embedding& e : surfaces_) s.fitted.push_back(e.rest_vertices());
}

Real SpringMass::max_stable_dt(const State& s) const {
    // Sub-cycling takes care of the springs; a step should still not carry a node through
    // more than half a lattice spacing between contact checks of the fluid or the walls.
    Real vmax = 0;
    for (const Vec3& v : s.v) vmax = std::max(vmax, v.norm());
    Real spacing = std::numeric_limits<Real>::infinity();
    for (const SolidSpec& spec : params_.solids) spacing = std::min(spacing, spec.spacing);
    const Real g = context_.gravity.norm();
    return Real(0.5) * spacing / (vmax + std::sqrt(g * spacing) + Real(1e-12));
}

int SpringMass::substeps(Real dt, Real extra_omega) const {
    Real h = std::numeric_limits<Real>::infinity();
    for (std::size_t n = 0; n < mass_.size(); ++n) {
        // A contact adds k_c (the stiffest solid's, at most) on the node and up to as much
        // again spread from the other side's nodes (Gershgorin); its dashpot is implicit
        // (contact_forces).
        const Real k_contact = contacts_ ? 2 * stiffest_contact_ : Real(0);
        const Real omega = std::sqrt(2 * (node_k_[n] + k_contact) / mass_[n]) + extra_omega;
        if (omega > 0) h = std::min(h, Real(0.5) / omega);
        if (node_damping_[n] > 0) h = std::min(h, mass_[n] / node_damping_[n]);
    }
    return std::max(1, int(std::ceil(dt / h - Real(1e-9))));
}

void SpringMass::spring_forces(const State& s, std::vector<Vec3>& f) const {
    f.assign(s.x.size(), Vec3::Zero());
    for (const Spring& sp : springs_) {
        const Vec3 d = s.x[sp.i] - s.x[sp.j];
        const Real len = d.norm();
        if (!(len > 0)) continue;
        const Vec3 n = d / len;
        // PHYSICS.md §1.5: f = -k (d - d0) - lambda d', positive pushes apart.
        const Real rate = (s.v[sp.i] - s.v[sp.j]).dot(n);
        const Real force = -sp.k * (len - sp.rest) - sp.damping * rate;
        f[sp.i] += force * n;
        f[sp.j] -= force * n;
    }
}

void SpringMass::substep(State& s, Real h, const std::vector<Vec3>* external) {
    std::vector<Vec3> f;
    {
        auto t = timers_.time("solids");
        spring_forces(s, f);
    }
    if (contacts_) {
        auto t = timers_.time("contact");
        contact_forces(s, h, f);
    }
    auto t = timers_.time("solids");
    const Vec3 g = context_.gravity;
    for (std::size_t n = 0; n < s.x.size(); ++n) {
        Vec3 a = g + f[n] / mass_[n];
        if (external) a += (*external)[n] / mass_[n];
        s.v[n] += h * a;  // symplectic Euler: velocity first, then position with it
        s.x[n] += h * s.v[n];
    }
    contact(s);
    s.time += h;
    for (std::size_t n = 0; n < s.x.size(); ++n)
        if (!s.x[n].allFinite() || !(s.v[n].norm() <= context_.max_speed))  // NaN fails too
            throw NumericalError(std::string(kName) + ": node " + std::to_string(n) +
                                 " of solid '" + params_.solids[solid_of_[n]].name + "' is " +
                                 (s.x[n].allFinite() && s.v[n].allFinite()
                                      ? "faster than limits.max_speed"
                                      : "non-finite") +
                                 " at t = " + std::to_string(double(s.time)) +
                                 " s; lower the stiffness or the coupling stiffness");
}

void SpringMass::contact(State& s) const {
    // A node is a ball of half a spacing, as in contact between solids: one within that of
    // a wall or an obstacle goes back to that distance; the normal velocity reverses with
    // the restitution, the tangential one loses at most mu times the normal change
    // (Coulomb). The domain box is a wall like the fluid's. (As points, the nodes let a
    // solid's surface, half a spacing out from them, sink that far into a floor.)
    const ObstacleSet* obstacles = context_.obstacles;
    const Aabb& d = context_.domain;
    for (std::size_t n = 0; n < s.x.size(); ++n) {
        const SolidSpec& spec = params_.solids[solid_of_[n]];
        const ContactParams& c = spec.contact;
        const Real radius = spec.spacing / 2;
        // (velocities relative to the surface, which may move)
        auto resolve = [&](Real depth, const Vec3& normal, const Vec3& surface) {
            s.x[n] += depth * normal;
            const Vec3 relative = s.v[n] - surface;
            const Real vn = relative.dot(normal);
            if (vn >= 0) return;
            Vec3 vt = relative - vn * normal;
            const Real dv = -(1 + c.restitution) * vn;
            const Real t = vt.norm();
            vt *= t > 0 ? std::max(Real(0), t - c.friction * dv) / t : Real(0);
            s.v[n] = surface + vt - c.restitution * vn * normal;
        };
        if (obstacles && !obstacles->empty()) {
            const ObstacleHit hit = obstacles->closest(s.x[n]);
            if (hit.index >= 0 && hit.distance < radius)
                resolve(radius - hit.distance, hit.normal,
                        (*obstacles)[std::size_t(hit.index)].velocity(s.x[n]));
        }
        const Vec3 still = Vec3::Zero();
        if (!d.empty())
            for (int a = 0; a < 3; ++a) {
                const Real lo = d.min[a] + radius, hi = d.max[a] - radius;
                if (s.x[n][a] < lo) resolve(lo - s.x[n][a], Vec3::Unit(a), still);
                if (s.x[n][a] > hi) resolve(s.x[n][a] - hi, -Vec3::Unit(a), still);
            }
    }
}

void SpringMass::pose_surface(State& s, std::size_t b) {
    // The vertices where the nodes carry them now; the hierarchy is refitted only once one
    // has moved a twentieth of a spacing from where it was fitted (the queries correct the
    // closest point by that offset): refitting at every substep, at the springs' pace, cost
    // more than the springs. The fit is the state's, so a resumed run queries the same.
    const Embedding& e = surfaces_[b];
    std::vector<Vec3>& x = vertex_position_[b];
    std::vector<Vec3>& fitted = s.fitted[b];
    const Real fit = params_.solids[b].spacing / 20;
    bool moved = false;
    for (std::size_t k = 0; k < x.size(); ++k) {
        x[k] = e.carried(k, s.x);
        vertex_velocity_[b][k] = e.carried(k, s.v, false);
        moved = moved || (x[k] - fitted[k]).squaredNorm() > fit * fit;
    }
    if (moved) fitted = x;
    if (fitted == hull_fit_[b]) return;
    std::vector<Eigen::Vector3d> xd(x.size()), vd(x.size());
    for (std::size_t k = 0; k < x.size(); ++k)
        xd[k] = fitted[k].cast<double>(), vd[k] = vertex_velocity_[b][k].cast<double>();
    hulls_[b]->refit(xd, vd);
    hull_fit_[b] = fitted;
}

/// A node touching another solid's surface (or, in self contact, another node): the other
/// side's nodes with the weights its reaction goes to them by (summing to 1), and the
/// contact's law.
struct SpringMass::Touch {
    std::uint32_t node = 0;
    Real depth = 0;  ///< how far the node is within its radius of the other side [m]
    Vec3 normal = Vec3::UnitY();
    Vec3 velocity = Vec3::Zero();  ///< the node's relative to the other side [m/s]
    std::array<std::uint32_t, 12> others{};
    std::array<Real, 12> weights{};
    int count = 0;
    Real k = 0;         ///< stiffness [N/m]
    Real c = 0;         ///< dashpot [N s/m] on `approach` [m/s], braking `braked` [kg]
    Real approach = 0;  ///< normal velocity the dashpot acts on (negative closing)
    Real braked = 0;
    Real friction = 0;
    Real reduced = 0;  ///< the node pair's reduced mass [kg], for the friction's bound

    void add_other(std::uint32_t n, Real w) {
        for (int i = 0; i < count; ++i)
            if (others[i] == n) {
                weights[i] += w;
                return;
            }
        others[count] = n, weights[count++] = w;
    }

    /// The penalty force [N] on the node with stiffness k_used: the spring k depth; the
    /// dashpot made implicit over the substep h for the mass it brakes (c v / (1 + c h / m):
    /// never more than stops that mass within the substep) and never more than the spring's
    /// force (unbounded, it jumps to c v at the first touch); Coulomb friction on the node's
    /// sliding, regularised the same way (at most the force that stops the sliding within
    /// two substeps). Zero when the dashpot would pull.
    Vec3 force(Real k_used, Real h) const {
        const Real spring = k_used * depth;
        const Real dashpot = std::clamp(c * approach / (1 + c * h / braked), -spring, spring);
        const Real fn = spring - dashpot;
        if (!(fn > 0)) return Vec3::Zero();
        const Vec3 vt = velocity - velocity.dot(normal) * normal;
        const Real slide = vt.norm();
        Vec3 f = fn * normal;
        if (slide > 0) f -= std::min(friction * fn, Real(0.5) * reduced * slide / h) / slide * vt;
        return f;
    }
};

void SpringMass::contact_forces(State& s, Real h, std::vector<Vec3>& f) {
    // Every node of solid a against solid b's closed surface as the nodes pose it: a node is
    // a ball of half a spacing, so the surfaces, which lie half a spacing out from the
    // outer nodes, meet as the node touches. Forces are equal and opposite: the surface
    // point's share goes to b's nodes by its barycentric and embedding weights (each set
    // sums to 1).
    const std::size_t solids = params_.solids.size();
    std::vector<Aabb> nodes(solids);
    for (std::size_t n = 0; n < s.x.size(); ++n) nodes[solid_of_[n]].extend(s.x[n]);
    auto reach = [&](std::size_t a) { return 2 * params_.solids[a].spacing; };
    // Broad phase: the pairs whose node boxes come within both reaches (a surface lies
    // within a spacing of its nodes), then b's surface posed once for all its pairs.
    std::vector<std::pair<std::size_t, std::size_t>> pairs;
    std::vector<bool> posed(solids, false);
    for (std::size_t a = 0; a < solids; ++a)
        for (std::size_t b = a + 1; b < solids; ++b)
            if (nodes[a].padded(reach(a) + reach(b)).overlaps(nodes[b])) {
                pairs.emplace_back(a, b), pairs.emplace_back(b, a);
                posed[a] = posed[b] = true;
            }
    for (std::size_t b = 0; b < solids; ++b)
        if (posed[b]) pose_surface(s, b);
    // Narrow phase, in parallel over each pair's nodes; kept in order (deterministic).
    std::vector<std::vector<Touch>> touches(pairs.size());
    std::vector<Touch> found;
    std::vector<std::uint8_t> hit;
    for (std::size_t p = 0; p < pairs.size(); ++p) {
        const std::size_t a = pairs[p].first, b = pairs[p].second;
        const Aabb near = hulls_[b]->bounds().padded(reach(a));
        const Real radius = params_.solids[a].spacing / 2;
        const std::size_t first = first_node_[a], count = first_node_[a + 1] - first;
        const Embedding& e = surfaces_[b];
        found.assign(count, Touch{});
        hit.assign(count, 0);
        parallel_for(
            0, count,
            [&](std::size_t k) {
                const std::size_t n = first + k;
                if (!near.contains(s.x[n])) return;
                const auto at = hulls_[b]->closest_point(s.x[n], reach(a));
                if (!at) return;
                // (the point where the nodes carry it now, not where the surface was fitted)
                Touch& t = found[k];
                Vec3 surface = Vec3::Zero(), moved = Vec3::Zero();
                for (int c = 0; c < 3; ++c) {
                    const std::uint32_t v = at->vertices[c];
                    surface += at->weights[c] * vertex_velocity_[b][v];
                    moved += at->weights[c] * (vertex_position_[b][v] - s.fitted[b][v]);
                    for (int q = 0; q < 4; ++q)
                        t.add_other(e.nodes[v][q], at->weights[c] * e.weights[v][q]);
                }
                const Real distance = at->distance - moved.dot(at->normal);
                if (!(distance < radius)) return;
                t.node = std::uint32_t(n);
                t.depth = radius - distance;
                t.normal = at->normal;
                t.velocity = s.v[n] - surface;
                hit[k] = 1;
            },
            1024);
        for (std::size_t k = 0; k < count; ++k)
            if (hit[k]) touches[p].push_back(found[k]);
    }
    // The bodies' centres of mass move at their momentum over their mass.
    std::vector<Vec3> centre_velocity(solids, Vec3::Zero());
    for (std::size_t n = 0; n < s.x.size(); ++n)
        centre_velocity[solid_of_[n]] += mass_[n] / body_mass_[solid_of_[n]] * s.v[n];
    std::vector<Touch> all;
    for (std::size_t p = 0; p < pairs.size(); ++p) {
        const std::size_t a = pairs[p].first, b = pairs[p].second;
        const SolidSpec &sa = params_.solids[a], &sb = params_.solids[b];
        // The pair's dashpot is a rigid contact's, 2 zeta sqrt(K mu) on the approach of the
        // two centres of mass (mu the bodies' reduced mass), shared by its N touching nodes
        // (K = N k), so that the bodies rebound near the lower of their restitutions however
        // large the patch. On the touching nodes' own approach it would stop them alone
        // while the bodies behind them went on: a ball rebounded at 0.93 whatever e.
        const std::size_t touching = touches[p].size() + touches[p ^ 1].size();
        const Real k = std::sqrt(contact_k_[a] * contact_k_[b]);
        const Real bodies = body_mass_[a] * body_mass_[b] / (body_mass_[a] + body_mass_[b]);
        const Real zeta =
            restitution_damping_ratio(std::min(sa.contact.restitution, sb.contact.restitution));
        const Vec3 closing = centre_velocity[a] - centre_velocity[b];
        const Real mb = mass_[first_node_[b]];
        for (Touch& t : touches[p]) {
            const Real ma = mass_[t.node];
            t.k = k;
            t.c = 2 * zeta * std::sqrt(k * bodies / Real(touching));
            t.approach = closing.dot(t.normal);
            t.braked = bodies / Real(touching);
            t.friction = std::sqrt(sa.contact.friction * sb.contact.friction);
            t.reduced = ma * mb / (ma + mb);
            all.push_back(t);
        }
    }
    for (std::size_t b = 0; b < solids; ++b)
        if (params_.solids[b].self_contact) self_touches(s, b, all);
    apply_touches(all, h, f);
}

void SpringMass::self_touches(const State& s, std::size_t b, std::vector<Touch>& out) const {
    // Nodes of one solid that were more than 1.9 spacings apart at rest (beyond the 26
    // neighbours the springs join) repel as balls of half a spacing when they meet: a soft
    // body folding onto itself. Node pairs, with the pair's own dashpot.
    const SolidSpec& spec = params_.solids[b];
    const std::size_t first = first_node_[b], last = first_node_[b + 1];
    const std::vector<Vec3> x(s.x.begin() + std::ptrdiff_t(first),
                              s.x.begin() + std::ptrdiff_t(last));
    NeighborGrid grid;
    grid.build(x, spec.spacing);
    const Real k = contact_k_[b], reduced = mass_[first] / 2;
    const Real c = 2 * restitution_damping_ratio(spec.contact.restitution) * std::sqrt(k * reduced);
    const Real far2 = Real(1.9 * 1.9) * spec.spacing * spec.spacing;
    for (std::size_t i = 0; i < x.size(); ++i)
        grid.for_each_neighbor(x[i], spec.spacing, [&](std::uint32_t j, Real d2) {
            if (j <= i || !(d2 > 0) || (rest_[first + i] - rest_[first + j]).squaredNorm() <= far2)
                return;
            const Real d = std::sqrt(d2);
            Touch t;
            t.node = std::uint32_t(first + i);
            t.add_other(std::uint32_t(first + j), 1);
            t.depth = spec.spacing - d;
            t.normal = (x[i] - x[j]) / d;
            t.velocity = s.v[first + i] - s.v[first + j];
            t.k = k, t.c = c, t.approach = t.velocity.dot(t.normal), t.braked = reduced;
            t.friction = spec.contact.friction, t.reduced = reduced;
            out.push_back(t);
        });
}

void SpringMass::apply_touches(const std::vector<Touch>& touches, Real h,
                               std::vector<Vec3>& f) const {
    // The stiffness the contacts add at each node, sum k w^2 (a reaction spread onto a
    // surface reaches a node through several vertices, by weights up to 1.6 where the
    // surface lies beyond the outer nodes), is held to what the substep keeps stable with
    // the same margin as the springs (substeps(): 2 (sum k + K) / m <= 1 / (4 h^2)); a
    // touch whose nodes would exceed it is softened by the ratio. A 4 kg steel ball on a
    // jelly ball of 81 nodes gave its nodes 10 times their own springs' stiffness.
    std::vector<Real> added(mass_.size(), 0);
    for (const Touch& t : touches) {
        added[t.node] += t.k;
        for (int i = 0; i < t.count; ++i) added[t.others[i]] += t.k * t.weights[i] * t.weights[i];
    }
    auto room = [&](std::uint32_t n) {
        const Real allowed = mass_[n] / (8 * h * h) - node_k_[n];
        return added[n] > allowed ? std::max(Real(0), allowed) / added[n] : Real(1);
    };
    for (const Touch& t : touches) {
        Real softened = room(t.node);
        for (int i = 0; i < t.count; ++i)
            if (std::abs(t.weights[i]) > Real(0.05))
                softened = std::min(softened, room(t.others[i]));
        const Vec3 force = t.force(softened * t.k, h);
        f[t.node] += force;
        for (int i = 0; i < t.count; ++i) f[t.others[i]] -= t.weights[i] * force;
    }
}

void SpringMass::step(State& s, Real dt) {
    const int n = substeps(dt);
    for (int i = 0; i < n; ++i) substep(s, dt / Real(n), nullptr);
}

double SpringMass::energy(const State& s) const {
    double e = 0;
    for (std::size_t n = 0; n < s.x.size(); ++n)
        e += 0.5 * double(mass_[n]) * double(s.v[n].squaredNorm()) -
             double(mass_[n]) * double(context_.gravity.dot(s.x[n]));
    for (const Spring& sp : springs_) {
        const double stretch = double((s.x[sp.i] - s.x[sp.j]).norm() - sp.rest);
        e += 0.5 * double(sp.k) * stretch * stretch;
    }
    return e;
}

ParticleSet SpringMass::frame(const State& s) const {
    ParticleSet out;
    out.position = s.x;
    out.add_vector("v") = s.v;
    auto& phase = out.add_scalar("phase");
    auto& radius = out.add_scalar("radius");
    for (std::size_t n = 0; n < s.x.size(); ++n) {
        phase[n] = Real(solid_of_[n]);
        radius[n] = params_.solids[solid_of_[n]].spacing / 2;
    }
    return out;
}

std::vector<std::string> SpringMass::solid_names() const {
    std::vector<std::string> names;
    for (const SolidSpec& s : params_.solids) names.push_back(s.name);
    return names;
}

std::vector<TriangleMesh> SpringMass::solid_meshes(const State& s) const {
    std::vector<TriangleMesh> out;
    for (const Embedding& e : surfaces_) {
        TriangleMesh m = e.rest;
        // (the velocities carried as the positions are: the renderer's motion blur)
        m.velocities.resize(m.positions.size());
        for (std::size_t v = 0; v < m.positions.size(); ++v) {
            m.positions[v] = e.carried(v, s.x).cast<float>();
            m.velocities[v] = e.carried(v, s.v, false).cast<float>();
        }
        m.normals.clear();
        compute_vertex_normals(m);
        out.push_back(std::move(m));
    }
    return out;
}

Json SpringMass::stats(const State& s) const {
    double mass = 0, energy = 0;
    for (std::size_t i = 0; i < s.v.size(); ++i) {
        mass += mass_[i];
        energy += 0.5 * mass_[i] * double(s.v[i].squaredNorm());
    }
    return {{"mass_kg", mass}, {"kinetic_energy_j", energy}};
}

void SpringMass::save(const State& s, std::ostream& out) const {
    CheckpointWriter w(out);
    w.string(kName);
    w.pod(s.time);
    w.array(s.x);
    w.array(s.v);
    for (const std::vector<Vec3>& fitted : s.fitted) w.array(fitted);
}

SpringMass::State SpringMass::load(std::istream& in) const {
    CheckpointReader r(in);
    if (r.string() != kName) throw IoError(std::string("checkpoint is not a ") + kName + " state");
    State s;
    s.time = r.pod<Real>();
    s.x = r.array<Vec3>();
    s.v = r.array<Vec3>();
    if (s.x.size() != rest_.size() || s.v.size() != rest_.size())
        throw IoError(std::string(kName) + " checkpoint has another node count than the scene");
    for (const Embedding& e : surfaces_) {
        s.fitted.push_back(r.array<Vec3>());
        if (s.fitted.back().size() != e.rest.positions.size())
            throw IoError(std::string(kName) + " checkpoint has another surface than the scene");
    }
    return s;
}

}  // namespace tide::solvers
