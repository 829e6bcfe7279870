#include "core/obstacles.h"

#include <assimp/postprocess.h>
#include <assimp/scene.h>
#include <spdlog/spdlog.h>

#include <Eigen/Geometry>
#include <algorithm>
#include <array>
#include <assimp/Importer.hpp>
#include <cmath>
#include <map>
#include <numbers>
#include <numeric>
#include <set>
#include <sstream>
#include <type_traits>
#include <unordered_map>
#include <utility>

#include "core/error.h"
#include "core/json_reader.h"
#include "core/parallel.h"

namespace tide {

Real restitution_damping_ratio(Real restitution) {
    const Real ln_e = std::log(std::max(restitution, Real(1e-4)));
    return -ln_e / std::sqrt(Real(std::numbers::pi * std::numbers::pi) + ln_e * ln_e);
}

namespace {

constexpr Real kInf = std::numeric_limits<Real>::infinity();

std::string fmt_vec(const Vec3& v) {
    std::ostringstream s;
    s << "[" << v.x() << ", " << v.y() << ", " << v.z() << "]";
    return s.str();
}

/// Normalises v, or returns +y when v has no usable direction (a point on a medial axis).
Vec3 unit_or_up(const Vec3& v) {
    const Real n = v.norm();
    return n > Real(0) && std::isfinite(n) ? Vec3(v / n) : Vec3(Vec3::UnitY());
}

/// Signed distance to the box [lo, hi] (components may be infinite) and its gradient.
/// Outside: distance to the nearest box point; inside: minus the distance to the nearest face.
Real box_sdf(const Vec3& p, const Vec3& lo, const Vec3& hi, Vec3* grad) {
    Vec3 q, s;  // per axis: excess beyond the nearer face (> 0 outside the slab), its side
    for (int a = 0; a < 3; ++a) {
        const Real below = lo[a] - p[a], above = p[a] - hi[a];
        if (below > above) {
            q[a] = below;
            s[a] = -1;
        } else {
            q[a] = above;
            s[a] = 1;
        }
    }
    const Vec3 out = q.cwiseMax(Real(0));
    if ((q.array() > Real(0)).any()) {
        const Real d = out.norm();
        if (grad) *grad = unit_or_up(out.cwiseProduct(s));
        return d;
    }
    int axis = 0;
    q.maxCoeff(&axis);
    if (grad) *grad = s[axis] * Vec3::Unit(axis);
    return q[axis];
}

void check_box(const std::string& what, const Vec3& lo, const Vec3& hi) {
    if (!((lo.array() < hi.array()).all()))
        throw ConfigError(what + ": min " + fmt_vec(lo) + " must be below max " + fmt_vec(hi) +
                          " on every axis");
}

}  // namespace

// ---------------------------------------------------------------------------------------------
// Obstacle

Vec3 Obstacle::normal(const Vec3& p) const {
    // Central differences; the step trades truncation against cancellation error.
    constexpr Real h = std::is_same_v<Real, float> ? Real(1e-3) : Real(1e-6);
    Vec3 g;
    for (int a = 0; a < 3; ++a) {
        Vec3 e = Vec3::Zero();
        e[a] = h;
        g[a] = distance(p + e) - distance(p - e);
    }
    return unit_or_up(g);
}

// ---------------------------------------------------------------------------------------------
// Primitives

PlaneObstacle::PlaneObstacle(std::string name, const Vec3& point, const Vec3& normal)
    : Obstacle(std::move(name)), point_(point) {
    const Real n = normal.norm();
    if (!(n > Real(0)) || !std::isfinite(n))
        throw ConfigError("plane '" + this->name() + "': normal " + fmt_vec(normal) +
                          " must be non-zero");
    normal_ = normal / n;
}

Real PlaneObstacle::distance(const Vec3& p) const { return normal_.dot(p - point_); }

Aabb PlaneObstacle::bounds() const {
    Aabb b{Vec3::Constant(-kInf), Vec3::Constant(kInf)};
    // An axis-aligned half-space is bounded on one side of that axis.
    for (int a = 0; a < 3; ++a) {
        if (normal_[a] == Real(1) && normal_.squaredNorm() == Real(1)) b.max[a] = point_[a];
        if (normal_[a] == Real(-1) && normal_.squaredNorm() == Real(1)) b.min[a] = point_[a];
    }
    return b;
}

BoxObstacle::BoxObstacle(std::string name, const Vec3& min, const Vec3& max)
    : Obstacle(std::move(name)), min_(min), max_(max) {
    check_box("box '" + this->name() + "'", min, max);
}

Real BoxObstacle::distance(const Vec3& p) const { return box_sdf(p, min_, max_, nullptr); }

Vec3 BoxObstacle::normal(const Vec3& p) const {
    Vec3 g;
    box_sdf(p, min_, max_, &g);
    return g;
}

BoxContainerObstacle::BoxContainerObstacle(std::string name, const Vec3& min, const Vec3& max,
                                           Real wall, bool open_top)
    : Obstacle(std::move(name)), min_(min), max_(max), wall_(wall), open_top_(open_top) {
    check_box("box_container '" + this->name() + "'", min, max);
    if (!(wall > Real(0)))
        throw ConfigError("box_container '" + this->name() + "': wall thickness " +
                          std::to_string(wall) + " must be positive");
    free_max_ = max_;
    if (open_top_) free_max_.y() = kInf;
}

// The solid is the complement of the free box, so its signed distance is the box's, negated.
Real BoxContainerObstacle::distance(const Vec3& p) const {
    return -box_sdf(p, min_, free_max_, nullptr);
}

Vec3 BoxContainerObstacle::normal(const Vec3& p) const {
    Vec3 g;
    box_sdf(p, min_, free_max_, &g);
    return -g;
}

Aabb BoxContainerObstacle::bounds() const { return {Vec3::Constant(-kInf), Vec3::Constant(kInf)}; }

Aabb BoxContainerObstacle::wall_bounds() const {
    Aabb b{min_.array() - wall_, max_.array() + wall_};
    if (open_top_) b.max.y() = max_.y();
    return b;
}

Real BoxContainerObstacle::wall_distance(const Vec3& p) const {
    const Aabb w = wall_bounds();
    return std::max(distance(p), box_sdf(p, w.min, w.max, nullptr));
}

SphereObstacle::SphereObstacle(std::string name, const Vec3& center, Real radius)
    : Obstacle(std::move(name)), center_(center), radius_(radius) {
    if (!(radius > Real(0)))
        throw ConfigError("sphere '" + this->name() + "': radius " + std::to_string(radius) +
                          " must be positive");
}

Real SphereObstacle::distance(const Vec3& p) const { return (p - center_).norm() - radius_; }
Vec3 SphereObstacle::normal(const Vec3& p) const { return unit_or_up(p - center_); }
Aabb SphereObstacle::bounds() const { return Aabb{center_, center_}.padded(radius_); }

CylinderObstacle::CylinderObstacle(std::string name, const Vec3& start, const Vec3& end,
                                   Real radius)
    : Obstacle(std::move(name)), center_(Real(0.5) * (start + end)), radius_(radius) {
    const Real length = (end - start).norm();
    if (!(length > Real(0)))
        throw ConfigError("cylinder '" + this->name() + "': start " + fmt_vec(start) + " and end " +
                          fmt_vec(end) + " must differ");
    if (!(radius > Real(0)))
        throw ConfigError("cylinder '" + this->name() + "': radius " + std::to_string(radius) +
                          " must be positive");
    axis_ = (end - start) / length;
    half_length_ = Real(0.5) * length;
}

// In the (radial, axial) half-plane the cylinder is a rectangle; its 2-D box distance is exact.
Real CylinderObstacle::distance(const Vec3& p) const {
    const Vec3 d = p - center_;
    const Real along = d.dot(axis_);
    const Real radial = (d - along * axis_).norm();
    const Real x = radial - radius_, y = std::abs(along) - half_length_;
    if (x > 0 || y > 0) return std::hypot(std::max(x, Real(0)), std::max(y, Real(0)));
    return std::max(x, y);
}

Vec3 CylinderObstacle::normal(const Vec3& p) const {
    const Vec3 d = p - center_;
    const Real along = d.dot(axis_);
    const Vec3 perp = d - along * axis_;
    const Real radial = perp.norm();
    Vec3 e_r;
    if (radial > Real(0)) {
        e_r = perp / radial;
    } else {  // on the axis: any direction perpendicular to it
        e_r = axis_.unitOrthogonal();
    }
    const Vec3 e_a = (along >= 0 ? Real(1) : Real(-1)) * axis_;
    const Real x = radial - radius_, y = std::abs(along) - half_length_;
    if (x > 0 || y > 0) return unit_or_up(std::max(x, Real(0)) * e_r + std::max(y, Real(0)) * e_a);
    return x > y ? e_r : e_a;
}

Aabb CylinderObstacle::bounds() const {
    // Each cap disc extends radius * sqrt(1 - axis_i^2) along axis i.
    const Vec3 ext = (Vec3::Ones() - axis_.cwiseAbs2()).cwiseMax(Real(0)).cwiseSqrt() * radius_;
    const Vec3 a = center_ - half_length_ * axis_, b = center_ + half_length_ * axis_;
    return {a.cwiseMin(b) - ext, a.cwiseMax(b) + ext};
}

CapsuleObstacle::CapsuleObstacle(std::string name, const Vec3& start, const Vec3& end, Real radius)
    : Obstacle(std::move(name)), start_(start), end_(end), radius_(radius) {
    if (!(radius > Real(0)))
        throw ConfigError("capsule '" + this->name() + "': radius " + std::to_string(radius) +
                          " must be positive");
}

Vec3 CapsuleObstacle::closest_on_segment(const Vec3& p) const {
    const Vec3 ab = end_ - start_;
    const Real len2 = ab.squaredNorm();
    const Real t = len2 > 0 ? std::clamp((p - start_).dot(ab) / len2, Real(0), Real(1)) : Real(0);
    return start_ + t * ab;
}

Real CapsuleObstacle::distance(const Vec3& p) const {
    return (p - closest_on_segment(p)).norm() - radius_;
}

Vec3 CapsuleObstacle::normal(const Vec3& p) const {
    const Vec3 d = p - closest_on_segment(p);
    if (d.squaredNorm() > 0) return d.normalized();
    const Vec3 ab = end_ - start_;  // on the segment: any direction perpendicular to it
    return ab.squaredNorm() > 0 ? Vec3(ab.unitOrthogonal()) : Vec3(Vec3::UnitY());
}

Aabb CapsuleObstacle::bounds() const {
    Aabb b{start_.cwiseMin(end_), start_.cwiseMax(end_)};
    return b.padded(radius_);
}

// ---------------------------------------------------------------------------------------------
// Triangle mesh

namespace {

using V3 = Eigen::Vector3d;

/// Which part of a triangle holds the closest point.
enum class Feature : std::uint8_t { face, edge, vertex };

struct ClosestOnTriangle {
    V3 point;
    Feature feature;
    int index;  // edge: 0 = ab, 1 = bc, 2 = ca; vertex: 0 = a, 1 = b, 2 = c
};

/// Closest point of triangle abc to p, with the Voronoi region it lies in.
/// @see C. Ericson, Real-Time Collision Detection, 2005, §5.1.5.
ClosestOnTriangle closest_on_triangle(const V3& p, const V3& a, const V3& b, const V3& c) {
    const V3 ab = b - a, ac = c - a, ap = p - a;
    const double d1 = ab.dot(ap), d2 = ac.dot(ap);
    if (d1 <= 0 && d2 <= 0) return {a, Feature::vertex, 0};
    const V3 bp = p - b;
    const double d3 = ab.dot(bp), d4 = ac.dot(bp);
    if (d3 >= 0 && d4 <= d3) return {b, Feature::vertex, 1};
    const double vc = d1 * d4 - d3 * d2;
    if (vc <= 0 && d1 >= 0 && d3 <= 0) return {a + (d1 / (d1 - d3)) * ab, Feature::edge, 0};
    const V3 cp = p - c;
    const double d5 = ab.dot(cp), d6 = ac.dot(cp);
    if (d6 >= 0 && d5 <= d6) return {c, Feature::vertex, 2};
    const double vb = d5 * d2 - d1 * d6;
    if (vb <= 0 && d2 >= 0 && d6 <= 0) return {a + (d2 / (d2 - d6)) * ac, Feature::edge, 2};
    const double va = d3 * d6 - d5 * d4;
    if (va <= 0 && (d4 - d3) >= 0 && (d5 - d6) >= 0)
        return {b + ((d4 - d3) / ((d4 - d3) + (d5 - d6))) * (c - b), Feature::edge, 1};
    const double denom = 1 / (va + vb + vc);
    return {a + ab * (vb * denom) + ac * (vc * denom), Feature::face, 0};
}

/// Solid angle of triangle abc seen from p, signed by orientation.
/// @see A. Van Oosterom, J. Strackee, The solid angle of a plane triangle, IEEE TBME 1983.
double solid_angle(const V3& p, const V3& a, const V3& b, const V3& c) {
    const V3 x = a - p, y = b - p, z = c - p;
    const double lx = x.norm(), ly = y.norm(), lz = z.norm();
    const double num = x.dot(y.cross(z));
    const double den = lx * ly * lz + x.dot(y) * lz + y.dot(z) * lx + z.dot(x) * ly;
    return 2 * std::atan2(num, den);
}

struct BvhNode {
    V3 lo = V3::Zero(), hi = V3::Zero();
    std::uint32_t first = 0;  // leaf: first triangle; inner: left child (right = first + 1)
    std::uint32_t count = 0;  // triangles in a leaf; 0 for an inner node
};

double box_dist2(const V3& p, const V3& lo, const V3& hi) {
    const V3 d = (lo - p).cwiseMax(p - hi).cwiseMax(0.0);
    return d.squaredNorm();
}

}  // namespace

struct MeshObstacle::Impl {
    std::vector<V3> vertices;
    std::vector<Tri> triangles;              // in BVH leaf order
    std::vector<std::array<V3, 3>> corners;  // triangle vertex positions, BVH leaf order
    std::vector<std::array<std::int32_t, 3>> tri_edges;  // edge ids of ab, bc, ca
    std::vector<V3> face_normals;                        // unit
    std::vector<V3> edge_normals;      // sum of the two face normals (direction only matters)
    std::vector<V3> vertex_normals;    // angle-weighted sum of face normals
    std::vector<std::int32_t> welded;  // welded vertex of each vertex as given
    std::vector<std::uint32_t> given;  // the first vertex as given of each welded vertex
    std::vector<V3> velocities;        // per welded vertex; empty: the mesh rests
    std::vector<BvhNode> nodes;
    V3 lo = V3::Constant(std::numeric_limits<double>::max());
    V3 hi = V3::Constant(std::numeric_limits<double>::lowest());

    struct Query {
        double dist2 = std::numeric_limits<double>::infinity();
        V3 point = V3::Zero();
        V3 pseudo_normal = V3::UnitY();
        std::int32_t triangle = -1;  // in BVH leaf order
    };

    void build(std::vector<V3> verts, std::vector<Tri> tris, const std::string& source);
    void build_bvh();
    /// Corners, pseudo-normals and the hierarchy's boxes from the vertices.
    void update_geometry();
    /// The closest point within sqrt(reach2) (triangle -1 when there is none).
    Query closest(const V3& p, double reach2 = std::numeric_limits<double>::infinity()) const;
    double signed_distance(const V3& p, Query* q = nullptr) const;
    /// The closest point's barycentric weights on its triangle.
    std::array<double, 3> barycentric(const Query& q) const;
};

void MeshObstacle::Impl::build(std::vector<V3> verts, std::vector<Tri> tris,
                               const std::string& source) {
    // Weld vertices at identical positions (OBJ groups and STL facets arrive unshared).
    std::map<std::array<double, 3>, std::int32_t> index_of;
    std::vector<std::int32_t>& remap = welded;
    remap.resize(verts.size());
    for (std::size_t i = 0; i < verts.size(); ++i) {
        if (!verts[i].allFinite())
            throw IoError("mesh '" + source + "': vertex " + std::to_string(i) + " is not finite");
        auto [it, added] = index_of.try_emplace({verts[i].x(), verts[i].y(), verts[i].z()},
                                                std::int32_t(vertices.size()));
        if (added) vertices.push_back(verts[i]), given.push_back(std::uint32_t(i));
        remap[i] = it->second;
    }
    for (const Tri& t : tris) {
        for (int k = 0; k < 3; ++k)
            if (t[k] < 0 || std::size_t(t[k]) >= verts.size())
                throw IoError("mesh '" + source + "': triangle index " + std::to_string(t[k]) +
                              " out of range");
        const Tri w(remap[t[0]], remap[t[1]], remap[t[2]]);
        if (w[0] == w[1] || w[1] == w[2] || w[2] == w[0]) continue;  // collapsed by welding
        triangles.push_back(w);
    }
    if (triangles.empty()) throw IoError("mesh '" + source + "': no triangles");

    // Closed and consistently oriented: every directed edge appears once and its reverse once.
    std::unordered_map<std::uint64_t, std::int32_t> directed;  // (from, to) -> count
    auto key = [](std::int32_t a, std::int32_t b) {
        return (std::uint64_t(std::uint32_t(a)) << 32) | std::uint32_t(b);
    };
    for (const Tri& t : triangles)
        for (int k = 0; k < 3; ++k) ++directed[key(t[k], t[(k + 1) % 3])];
    std::size_t bad = 0;
    std::string example;
    for (const auto& [k, n] : directed) {
        const auto a = std::int32_t(k >> 32), b = std::int32_t(k & 0xffffffffu);
        const auto rev = directed.find(key(b, a));
        if (n != 1 || rev == directed.end() || rev->second != 1) {
            if (bad++ == 0) {
                std::ostringstream s;
                s << " (e.g. the edge from [" << vertices[a].transpose() << "] to ["
                  << vertices[b].transpose() << "])";
                example = s.str();
            }
        }
    }
    if (bad > 0)
        throw IoError("mesh '" + source + "' is not closed and consistently oriented: " +
                      std::to_string(bad) + " open, non-manifold or flipped edges" + example);

    // Outward orientation: a closed mesh's signed volume must be positive.
    double volume = 0;
    for (const Tri& t : triangles)
        volume += vertices[t[0]].dot(vertices[t[1]].cross(vertices[t[2]])) / 6;
    if (volume < 0) {
        spdlog::warn("mesh '{}' is oriented inside out (volume {:.6g} m^3); flipping it", source,
                     volume);
        for (Tri& t : triangles) std::swap(t[1], t[2]);
    } else if (volume == 0) {
        throw IoError("mesh '" + source + "' encloses no volume");
    }

    build_bvh();

    // Which edge each triangle side is (the pseudo-normals of edges sum its two faces).
    const std::size_t nt = triangles.size();
    tri_edges.resize(nt);
    std::unordered_map<std::uint64_t, std::int32_t> edge_id;
    for (std::size_t i = 0; i < nt; ++i)
        for (int k = 0; k < 3; ++k) {
            const std::int32_t a = triangles[i][k], b = triangles[i][(k + 1) % 3];
            auto [it, added] = edge_id.try_emplace(key(std::min(a, b), std::max(a, b)),
                                                   std::int32_t(edge_id.size()));
            tri_edges[i][k] = it->second;
        }
    edge_normals.resize(edge_id.size());
    update_geometry();
}

void MeshObstacle::Impl::update_geometry() {
    const std::size_t nt = triangles.size();
    corners.resize(nt);
    face_normals.resize(nt);
    parallel_for(std::size_t(0), nt, [&](std::size_t i) {
        const Tri& t = triangles[i];
        for (int k = 0; k < 3; ++k) corners[i][k] = vertices[t[k]];
        const V3 n = (corners[i][1] - corners[i][0]).cross(corners[i][2] - corners[i][0]);
        face_normals[i] = n.norm() > 0 ? V3(n.normalized()) : V3::Zero();
    });
    // Angle-weighted pseudo-normals (Baerentzen & Aanaes 2005, §3).
    vertex_normals.assign(vertices.size(), V3::Zero());
    std::fill(edge_normals.begin(), edge_normals.end(), V3::Zero());
    for (std::size_t i = 0; i < nt; ++i)
        for (int k = 0; k < 3; ++k) {
            const V3 e1 = corners[i][(k + 1) % 3] - corners[i][k];
            const V3 e2 = corners[i][(k + 2) % 3] - corners[i][k];
            const double angle = std::atan2(e1.cross(e2).norm(), e1.dot(e2));
            vertex_normals[triangles[i][k]] += angle * face_normals[i];
            edge_normals[tri_edges[i][k]] += face_normals[i];
        }
    // The hierarchy's boxes over the same tree, leaves up (a child comes after its parent).
    for (std::size_t n = nodes.size(); n-- > 0;) {
        BvhNode& node = nodes[n];
        if (node.count > 0) {
            node.lo = V3::Constant(std::numeric_limits<double>::max());
            node.hi = -node.lo;
            for (std::uint32_t i = node.first; i < node.first + node.count; ++i)
                for (const V3& c : corners[i]) {
                    node.lo = node.lo.cwiseMin(c);
                    node.hi = node.hi.cwiseMax(c);
                }
        } else {
            node.lo = nodes[node.first].lo.cwiseMin(nodes[node.first + 1].lo);
            node.hi = nodes[node.first].hi.cwiseMax(nodes[node.first + 1].hi);
        }
    }
    lo = nodes[0].lo;
    hi = nodes[0].hi;
}

void MeshObstacle::Impl::build_bvh() {
    const std::size_t nt = triangles.size();
    std::vector<std::uint32_t> order(nt);
    std::iota(order.begin(), order.end(), 0u);
    std::vector<V3> centroid(nt), tlo(nt), thi(nt);
    for (std::size_t i = 0; i < nt; ++i) {
        const V3 &a = vertices[triangles[i][0]], &b = vertices[triangles[i][1]],
                 &c = vertices[triangles[i][2]];
        tlo[i] = a.cwiseMin(b).cwiseMin(c);
        thi[i] = a.cwiseMax(b).cwiseMax(c);
        centroid[i] = (a + b + c) / 3;
    }
    constexpr std::uint32_t kLeaf = 4;
    nodes.reserve(2 * nt / kLeaf + 2);
    nodes.push_back({});
    // Top-down median split along the longest axis of the centroid bounds.
    struct Task {
        std::uint32_t node, begin, end;
    };
    std::vector<Task> stack{{0, 0, std::uint32_t(nt)}};
    while (!stack.empty()) {
        const Task t = stack.back();
        stack.pop_back();
        V3 lo_b = V3::Constant(std::numeric_limits<double>::max()), hi_b = -lo_b;
        V3 clo = lo_b, chi = hi_b;
        for (std::uint32_t i = t.begin; i < t.end; ++i) {
            lo_b = lo_b.cwiseMin(tlo[order[i]]);
            hi_b = hi_b.cwiseMax(thi[order[i]]);
            clo = clo.cwiseMin(centroid[order[i]]);
            chi = chi.cwiseMax(centroid[order[i]]);
        }
        nodes[t.node].lo = lo_b;
        nodes[t.node].hi = hi_b;
        if (t.end - t.begin <= kLeaf) {
            nodes[t.node].first = t.begin;
            nodes[t.node].count = t.end - t.begin;
            continue;
        }
        // Binned surface-area heuristic (tight boxes prune closest-point queries well);
        // a median split on the longest centroid axis when no bin split separates anything.
        constexpr int kBins = 16;
        const V3 big = V3::Constant(std::numeric_limits<double>::max());
        auto area = [](const V3& lo, const V3& hi) {
            const V3 e = (hi - lo).cwiseMax(0.0);
            return e.x() * e.y() + e.y() * e.z() + e.z() * e.x();
        };
        auto bin_of = [&](std::uint32_t tri, int a) {
            const double f = (centroid[tri][a] - clo[a]) / (chi[a] - clo[a]);
            return std::clamp(int(f * kBins), 0, kBins - 1);
        };
        int axis = -1, split = 0;
        double best_cost = std::numeric_limits<double>::infinity();
        for (int a = 0; a < 3; ++a) {
            if (!(chi[a] - clo[a] > 0)) continue;
            V3 blo[kBins], bhi[kBins];
            std::uint32_t bn[kBins] = {};
            for (int b = 0; b < kBins; ++b) blo[b] = big, bhi[b] = -big;
            for (std::uint32_t i = t.begin; i < t.end; ++i) {
                const int b = bin_of(order[i], a);
                blo[b] = blo[b].cwiseMin(tlo[order[i]]);
                bhi[b] = bhi[b].cwiseMax(thi[order[i]]);
                ++bn[b];
            }
            double right_cost[kBins];  // area * count of bins [b, kBins)
            V3 rlo = big, rhi = -big;
            std::uint32_t rn = 0;
            for (int b = kBins - 1; b > 0; --b) {
                rlo = rlo.cwiseMin(blo[b]);
                rhi = rhi.cwiseMax(bhi[b]);
                rn += bn[b];
                right_cost[b] = rn > 0 ? area(rlo, rhi) * rn : 0;
            }
            V3 llo = big, lhi = -big;
            std::uint32_t ln = 0;
            for (int b = 1; b < kBins; ++b) {
                llo = llo.cwiseMin(blo[b - 1]);
                lhi = lhi.cwiseMax(bhi[b - 1]);
                ln += bn[b - 1];
                if (ln == 0 || ln == t.end - t.begin) continue;
                const double cost = area(llo, lhi) * ln + right_cost[b];
                if (cost < best_cost) best_cost = cost, axis = a, split = b;
            }
        }
        std::uint32_t mid;
        if (axis >= 0) {
            mid = std::uint32_t(
                std::partition(order.begin() + t.begin, order.begin() + t.end,
                               [&](std::uint32_t x) { return bin_of(x, axis) < split; }) -
                order.begin());
        } else {
            (chi - clo).maxCoeff(&axis);
            mid = t.begin + (t.end - t.begin) / 2;
            std::nth_element(order.begin() + t.begin, order.begin() + mid, order.begin() + t.end,
                             [&](std::uint32_t x, std::uint32_t y) {
                                 return centroid[x][axis] < centroid[y][axis];
                             });
        }
        const auto left = std::uint32_t(nodes.size());
        nodes.push_back({});
        nodes.push_back({});
        nodes[t.node].first = left;
        nodes[t.node].count = 0;
        stack.push_back({left, t.begin, mid});
        stack.push_back({left + 1, mid, t.end});
    }
    std::vector<Tri> sorted(nt);
    for (std::size_t i = 0; i < nt; ++i) sorted[i] = triangles[order[i]];
    triangles = std::move(sorted);
}

MeshObstacle::Impl::Query MeshObstacle::Impl::closest(const V3& p, double reach2) const {
    Query best;
    best.dist2 = reach2;
    std::int32_t best_tri = -1;
    ClosestOnTriangle best_hit{};
    std::uint32_t stack[64];
    int top = 0;
    stack[top++] = 0;
    while (top > 0) {
        const BvhNode& n = nodes[stack[--top]];
        if (box_dist2(p, n.lo, n.hi) >= best.dist2) continue;
        if (n.count > 0) {
            for (std::uint32_t i = n.first; i < n.first + n.count; ++i) {
                const auto& c = corners[i];
                // The distance to the triangle's plane is a cheap lower bound.
                const double h = face_normals[i].dot(p - c[0]);
                if (h * h >= best.dist2) continue;
                const ClosestOnTriangle hit = closest_on_triangle(p, c[0], c[1], c[2]);
                const double d2 = (p - hit.point).squaredNorm();
                if (d2 < best.dist2) {
                    best.dist2 = d2;
                    best_tri = std::int32_t(i);
                    best_hit = hit;
                }
            }
            continue;
        }
        // Visit the nearer child first (pushed last).
        const std::uint32_t l = n.first, r = n.first + 1;
        const double dl = box_dist2(p, nodes[l].lo, nodes[l].hi);
        const double dr = box_dist2(p, nodes[r].lo, nodes[r].hi);
        if (dl < dr) {
            if (dr < best.dist2) stack[top++] = r;
            if (dl < best.dist2) stack[top++] = l;
        } else {
            if (dl < best.dist2) stack[top++] = l;
            if (dr < best.dist2) stack[top++] = r;
        }
    }
    best.point = best_hit.point;
    best.triangle = best_tri;
    if (best_tri < 0) return best;
    switch (best_hit.feature) {
        case Feature::face:
            best.pseudo_normal = face_normals[best_tri];
            break;
        case Feature::edge:
            best.pseudo_normal = edge_normals[tri_edges[best_tri][best_hit.index]];
            break;
        case Feature::vertex:
            best.pseudo_normal = vertex_normals[triangles[best_tri][best_hit.index]];
            break;
    }
    return best;
}

double MeshObstacle::Impl::signed_distance(const V3& p, Query* out) const {
    const Query q = closest(p);
    const double d = std::sqrt(q.dist2);
    if (out) *out = q;
    return (p - q.point).dot(q.pseudo_normal) < 0 ? -d : d;
}

MeshObstacle::MeshObstacle(std::string name, const std::vector<Eigen::Vector3d>& vertices,
                           const std::vector<Tri>& triangles, const std::string& source)
    : Obstacle(std::move(name)), impl_(std::make_unique<Impl>()) {
    impl_->build(vertices, triangles, source);
}

MeshObstacle::MeshObstacle(std::string name, const TriangleMesh& mesh, const std::string& source)
    : Obstacle(std::move(name)), impl_(std::make_unique<Impl>()) {
    std::vector<V3> v(mesh.positions.size());
    for (std::size_t i = 0; i < v.size(); ++i) v[i] = mesh.positions[i].cast<double>();
    impl_->build(std::move(v), mesh.triangles, source);
}

MeshObstacle::~MeshObstacle() = default;

Real MeshObstacle::distance(const Vec3& p) const {
    return Real(impl_->signed_distance(p.cast<double>()));
}

Vec3 MeshObstacle::normal(const Vec3& p) const {
    const V3 pd = p.cast<double>();
    Impl::Query q;
    const double d = impl_->signed_distance(pd, &q);
    // Off the surface the gradient is exactly (p - c) / d; on it, the pseudo-normal.
    const double scale = (impl_->hi - impl_->lo).norm();
    if (std::abs(d) > 1e-12 * scale) return ((pd - q.point) / d).normalized().cast<Real>();
    return unit_or_up(q.pseudo_normal.cast<Real>());
}

std::array<double, 3> MeshObstacle::Impl::barycentric(const Query& q) const {
    // From the areas the closest point cuts.
    const auto& c = corners[std::size_t(q.triangle)];
    const V3 n = (c[1] - c[0]).cross(c[2] - c[0]);
    const double area2 = n.squaredNorm();
    if (!(area2 > 0)) return {1, 0, 0};
    std::array<double, 3> w;
    for (int k = 0; k < 3; ++k)
        w[k] = (c[(k + 1) % 3] - q.point).cross(c[(k + 2) % 3] - q.point).dot(n) / area2;
    return w;
}

Vec3 MeshObstacle::velocity(const Vec3& p) const {
    if (impl_->velocities.empty()) return Vec3::Zero();
    const Impl::Query q = impl_->closest(p.cast<double>());
    const std::array<double, 3> w = impl_->barycentric(q);
    const Tri& t = impl_->triangles[std::size_t(q.triangle)];
    V3 v = V3::Zero();
    for (int k = 0; k < 3; ++k) v += w[k] * impl_->velocities[t[k]];
    return v.cast<Real>();
}

std::optional<MeshObstacle::SurfacePoint> MeshObstacle::closest_point(const Vec3& p,
                                                                      Real reach) const {
    const V3 pd = p.cast<double>();
    const Impl::Query q = impl_->closest(pd, double(reach) * double(reach));
    if (q.triangle < 0) return std::nullopt;
    const double d = std::sqrt(q.dist2);
    const bool inside = (pd - q.point).dot(q.pseudo_normal) < 0;
    SurfacePoint out;
    out.distance = Real(inside ? -d : d);
    const double scale = (impl_->hi - impl_->lo).norm();
    out.normal = d > 1e-12 * scale ? ((inside ? -1.0 : 1.0) * (pd - q.point) / d).cast<Real>()
                                   : unit_or_up(q.pseudo_normal.cast<Real>());
    const std::array<double, 3> w = impl_->barycentric(q);
    const Tri& t = impl_->triangles[std::size_t(q.triangle)];
    for (int k = 0; k < 3; ++k)
        out.vertices[k] = impl_->given[std::size_t(t[k])], out.weights[k] = Real(w[k]);
    return out;
}

void MeshObstacle::refit(const std::vector<Eigen::Vector3d>& positions,
                         const std::vector<Eigen::Vector3d>& velocities) {
    Impl& m = *impl_;
    if (positions.size() != m.welded.size() || velocities.size() != m.welded.size())
        throw Error("mesh obstacle '" + name() + "': refit with " +
                    std::to_string(positions.size()) + " vertices, made with " +
                    std::to_string(m.welded.size()));
    m.velocities.resize(m.vertices.size());
    for (std::size_t i = 0; i < positions.size(); ++i) {
        m.vertices[m.welded[i]] = positions[i];
        m.velocities[m.welded[i]] = velocities[i];
    }
    m.update_geometry();
}

Aabb MeshObstacle::bounds() const { return {impl_->lo.cast<Real>(), impl_->hi.cast<Real>()}; }

double MeshObstacle::winding_number(const Vec3& p) const {
    const V3 pd = p.cast<double>();
    double sum = 0;
    for (const auto& c : impl_->corners) sum += solid_angle(pd, c[0], c[1], c[2]);
    return sum / (4 * std::numbers::pi);
}

std::size_t MeshObstacle::triangle_count() const { return impl_->triangles.size(); }

TriangleMesh MeshObstacle::triangle_mesh() const {
    TriangleMesh m;
    m.positions.reserve(impl_->vertices.size());
    for (const V3& v : impl_->vertices) m.positions.push_back(v.cast<float>());
    for (const V3& u : impl_->velocities) m.velocities.push_back(u.cast<float>());
    m.triangles = impl_->triangles;
    return m;
}

const std::vector<V3>& MeshObstacle::vertices() const { return impl_->vertices; }
const std::vector<Tri>& MeshObstacle::triangles() const { return impl_->triangles; }
const std::vector<V3>& MeshObstacle::vertex_velocities() const { return impl_->velocities; }

AnimatedMeshObstacle::AnimatedMeshObstacle(std::string name,
                                           std::shared_ptr<const MeshAnimation> animation,
                                           const Placement& placement, const std::string& source)
    : Obstacle(name), animation_(std::move(animation)), placement_(placement) {
    sample(placement_.time_offset, positions_);
    mesh_ = std::make_unique<MeshObstacle>(std::move(name), positions_, animation_->triangles(),
                                           source);
}

void AnimatedMeshObstacle::sample(double t, std::vector<V3>& positions) const {
    animation_->sample(placement_.clip, t, positions);
    const V3 offset = placement_.translate.cast<double>();
    for (V3& x : positions) x = double(placement_.scale) * x + offset;
}

void AnimatedMeshObstacle::set_time(Real t) {
    if (t == posed_time_) return;  // (the driver poses at a frame's end and the next start)
    posed_time_ = t;
    constexpr double kHalfStep = 1e-4;  // [s] of clip time
    const double tau = placement_.time_offset + double(placement_.time_scale) * t;
    const double end = animation_->duration(placement_.clip);
    sample(tau, positions_);
    velocities_.assign(positions_.size(), V3::Zero());
    max_speed_ = 0;
    const double a = std::max(tau - kHalfStep, 0.0), b = std::min(tau + kHalfStep, end);
    if (tau >= 0 && tau <= end && b > a) {
        sample(a, before_);
        sample(b, after_);
        const double rate = double(placement_.time_scale) / (b - a);
        for (std::size_t i = 0; i < positions_.size(); ++i) {
            velocities_[i] = rate * (after_[i] - before_[i]);
            max_speed_ = std::max(max_speed_, Real(velocities_[i].norm()));
        }
    }
    mesh_->refit(positions_, velocities_);
}

std::unique_ptr<MeshObstacle> load_mesh_obstacle(std::string name,
                                                 const std::filesystem::path& file, Real scale,
                                                 const Vec3& translation) {
    const std::string label = file.string();
    std::error_code ec;
    if (!std::filesystem::is_regular_file(file, ec))
        throw IoError("mesh obstacle '" + name + "': cannot open '" + label + "' (no such file)");
    Assimp::Importer importer;
    const aiScene* scene =
        importer.ReadFile(label, aiProcess_Triangulate | aiProcess_JoinIdenticalVertices |
                                     aiProcess_PreTransformVertices);
    if (!scene || (scene->mFlags & AI_SCENE_FLAGS_INCOMPLETE))
        throw IoError("mesh obstacle '" + name + "': cannot read '" + label +
                      "': " + importer.GetErrorString());
    std::vector<V3> vertices;
    std::vector<Tri> triangles;
    for (unsigned m = 0; m < scene->mNumMeshes; ++m) {
        const aiMesh* mesh = scene->mMeshes[m];
        const auto base = std::int32_t(vertices.size());
        for (unsigned i = 0; i < mesh->mNumVertices; ++i) {
            const aiVector3D& v = mesh->mVertices[i];
            vertices.push_back(double(scale) * V3(v.x, v.y, v.z) + translation.cast<double>());
        }
        for (unsigned f = 0; f < mesh->mNumFaces; ++f) {
            const aiFace& face = mesh->mFaces[f];
            if (face.mNumIndices != 3) continue;  // points and lines enclose nothing
            triangles.emplace_back(base + std::int32_t(face.mIndices[0]),
                                   base + std::int32_t(face.mIndices[1]),
                                   base + std::int32_t(face.mIndices[2]));
        }
    }
    return std::make_unique<MeshObstacle>(std::move(name), vertices, triangles, label);
}

// ---------------------------------------------------------------------------------------------
// Scene reading

namespace {

void require(JsonReader& r, const std::string& key, const std::string& type) {
    if (!r.has(key))
        r.fail(key, type.empty() ? "missing; every obstacle needs one"
                                 : "missing; required for an obstacle of type \"" + type + "\"");
}

/// The `animation` block of a mesh obstacle: which clip of its file plays, and when.
std::unique_ptr<Obstacle> read_mesh_animation(JsonReader& r, const std::string& name,
                                              const std::filesystem::path& file, Real scale,
                                              const Vec3& translate) {
    auto animation = std::make_shared<const MeshAnimation>(file);
    JsonReader a = r.object("animation",
                            "play the animation stored in the mesh file (glTF 2.0, FBX: node, "
                            "skinned and morph animation); absent: the mesh rests");
    std::string clip = animation->clips().front();
    a.read("clip", clip, "name of the clip to play; default the file's first");
    AnimatedMeshObstacle::Placement place;
    place.clip = animation->find_clip(clip);
    if (place.clip < 0) {
        std::string names;
        for (const auto& c : animation->clips()) names += (names.empty() ? "" : ", ") + c;
        a.fail("clip", "no clip \"" + clip + "\" in '" + file.filename().string() +
                           "'; its clips: " + names);
    }
    a.read("time_offset", place.time_offset, Range{},
           "clip time at the shot's start; before the clip and after it the mesh holds its "
           "first and last pose [s]");
    a.read("time_scale", place.time_scale, Range::positive(),
           "clip seconds played per shot second (2: twice as fast) [-]");
    a.finish();
    place.scale = scale;
    place.translate = translate;
    return std::make_unique<AnimatedMeshObstacle>(name, std::move(animation), place, file.string());
}

}  // namespace

std::unique_ptr<Obstacle> read_obstacle(JsonReader& r, const std::filesystem::path& scene_dir,
                                        const std::string& default_name) {
    static const std::vector<std::string> kTypes = {
        "plane", "box", "box_container", "sphere", "cylinder", "capsule", "mesh"};
    std::string type;
    require(r, "type", "");
    r.read_choice("type", type, kTypes, "obstacle shape");
    std::string name = default_name.empty() ? type : default_name;
    r.read("name", name, "obstacle name, used by render materials and logs");

    std::unique_ptr<Obstacle> ob;
    if (type == "plane") {
        Vec3 point = Vec3::Zero(), normal = Vec3::UnitY();
        r.read("point", point, Range{}, "a point on the plane [m]");
        r.read("normal", normal, Range::closed(-1, 1),
               "direction into free space, the solid lies below; normalised on reading [-]");
        if (!(normal.norm() > 0)) r.fail("normal", "must be non-zero");
        ob = std::make_unique<PlaneObstacle>(name, point, normal);
    } else if (type == "box" || type == "box_container") {
        require(r, "min", type);
        require(r, "max", type);
        Vec3 lo = Vec3::Zero(), hi = Vec3::Ones();
        const bool tank = type == "box_container";
        r.read("min", lo, Range{},
               tank ? "inner (free) corner with the smallest coordinates [m]"
                    : "corner with the smallest coordinates [m]");
        r.read("max", hi, Range{},
               tank ? "inner (free) corner with the largest coordinates [m]"
                    : "corner with the largest coordinates [m]");
        if (!(lo.array() < hi.array()).all())
            r.fail("max", "must exceed min " + fmt_vec(lo) + " on every axis, got " + fmt_vec(hi));
        if (tank) {
            Real wall = 0.02;
            bool open_top = false;
            r.read("wall", wall, Range::positive(),
                   "wall thickness outside [min, max], for bounds and drawing [m]");
            r.read("open_top", open_top,
                   "no lid: the free space extends upwards (+y) without bound");
            ob = std::make_unique<BoxContainerObstacle>(name, lo, hi, wall, open_top);
        } else {
            ob = std::make_unique<BoxObstacle>(name, lo, hi);
        }
    } else if (type == "sphere") {
        require(r, "center", type);
        require(r, "radius", type);
        Vec3 center = Vec3::Zero();
        Real radius = 0.1;
        r.read("center", center, Range{}, "sphere centre [m]");
        r.read("radius", radius, Range::positive(), "sphere radius [m]");
        ob = std::make_unique<SphereObstacle>(name, center, radius);
    } else if (type == "cylinder" || type == "capsule") {
        require(r, "start", type);
        require(r, "end", type);
        require(r, "radius", type);
        Vec3 start = Vec3::Zero(), end = Vec3::UnitY();
        Real radius = 0.1;
        const bool cyl = type == "cylinder";
        r.read("start", start, Range{},
               cyl ? "centre of the first cap [m]" : "first end of the core segment [m]");
        r.read("end", end, Range{},
               cyl ? "centre of the second cap [m]" : "second end of the core segment [m]");
        r.read("radius", radius, Range::positive(), "radius [m]");
        if (cyl && start == end) r.fail("end", "must differ from start " + fmt_vec(start));
        if (cyl)
            ob = std::make_unique<CylinderObstacle>(name, start, end, radius);
        else
            ob = std::make_unique<CapsuleObstacle>(name, start, end, radius);
    } else if (type == "mesh") {
        require(r, "file", type);
        std::string file;
        Real scale = 1;
        Vec3 translate = Vec3::Zero();
        r.read("file", file,
               "closed triangle mesh (OBJ, PLY, STL, glTF 2.0, FBX), relative to the scene "
               "file's folder");
        r.read("scale", scale, Range::positive(),
               "uniform scale applied to the file's coordinates, before translate [m per unit]");
        r.read("translate", translate, Range{}, "offset added after scaling [m]");
        if (file.empty()) r.fail("file", "must name a mesh file");
        const std::filesystem::path path = std::filesystem::path(file).is_absolute()
                                               ? std::filesystem::path(file)
                                               : scene_dir / file;
        if (r.has("animation") && r.has("motion"))
            r.fail("animation",
                   "a mesh plays its file's animation or a keyframed motion, "
                   "not both; remove one");
        try {
            if (r.has("animation"))
                ob = read_mesh_animation(r, name, path, scale, translate);
            else
                ob = load_mesh_obstacle(name, path, scale, translate);
        } catch (const IoError& e) {  // add where in the scene the file was named
            throw IoError(r.file() + ": " + r.key_path("file") + ": " + e.what());
        }
    }

    std::string boundary = "free_slip";
    // (read before the motion wraps it: the surface conditions belong to the body)
    r.read_choice("boundary", boundary, {"free_slip", "no_slip"},
                  "liquid velocity condition at the surface: free_slip (normal only) or no_slip");
    ob->boundary =
        boundary == "no_slip" ? BoundaryCondition::no_slip : BoundaryCondition::free_slip;
    r.read("restitution", ob->contact.restitution, Range::closed(0, 1),
           "fraction of the normal velocity kept after a contact [-]");
    r.read("friction", ob->contact.friction, Range::non_negative(),
           "Coulomb friction coefficient, tangential / normal impulse [-]");
    if (r.has("motion")) {
        const Aabb b = ob->display_bounds();
        Vec3 pivot = b.min.allFinite() && b.max.allFinite() ? b.center() : Vec3(Vec3::Zero());
        r.read("pivot", pivot, Range{},
               "centre of the motion's rotation and scale, in the scene's frame [m]",
               "the centre of the obstacle's bounds (the origin for an unbounded one)");
        JsonReader m = r.object("motion", "keyframed rigid motion; absent: the obstacle rests");
        Motion motion = read_motion(m, pivot);
        // Keys that never leave the pose as written are no motion: the same obstacle, the
        // same numbers, the same frames.
        const Keyframe& key = motion.keys().front();
        const bool as_written =
            key.translate == Vec3::Zero() && key.rotate_deg == Vec3::Zero() && key.scale == 1;
        if (motion.moves() || !as_written)
            ob = std::make_unique<MovingObstacle>(std::move(ob), std::move(motion));
    }
    r.finish();
    return ob;
}

std::vector<std::unique_ptr<Obstacle>> read_obstacles(JsonReader& parent,
                                                      const std::filesystem::path& scene_dir,
                                                      const std::string& key) {
    std::vector<std::unique_ptr<Obstacle>> out;
    std::map<std::string, std::string> path_of;  // name -> JSON path of its first use
    auto readers = parent.objects(key, "rigid obstacles (signed-distance solids)");
    for (std::size_t i = 0; i < readers.size(); ++i) {
        JsonReader& r = readers[i];
        std::string type = "obstacle";
        if (r.node().contains("type") && r.node()["type"].is_string())
            type = r.node()["type"].get<std::string>();
        auto ob = read_obstacle(r, scene_dir, type + "_" + std::to_string(i));
        auto [it, added] = path_of.try_emplace(ob->name(), r.path());
        if (!added)
            r.fail("name",
                   "duplicate obstacle name '" + ob->name() + "' (also at " + it->second + ")");
        out.push_back(std::move(ob));
    }
    return out;
}

// ---------------------------------------------------------------------------------------------
// MovingObstacle

MovingObstacle::MovingObstacle(std::unique_ptr<Obstacle> body, Motion motion)
    : Obstacle(body->name()), body_(std::move(body)), motion_(std::move(motion)) {
    boundary = body_->boundary;
    contact = body_->contact;
    pose_ = motion_.at(0);
}

Aabb MovingObstacle::posed(const Aabb& b) const {
    if (b.empty()) return b;
    const bool unbounded = !b.min.allFinite() || !b.max.allFinite();
    if (unbounded && !pose_.rotation.isIdentity(0))
        return {Vec3::Constant(-kInf), Vec3::Constant(kInf)};
    Aabb out;
    for (int c = 0; c < 8; ++c) {
        const Vec3 corner = b.corner(c);
        out.extend(unbounded ? Vec3(pose_.center + pose_.scale * (corner - pose_.pivot))
                             : pose_.to_world(corner));
    }
    return out;
}

Real MovingObstacle::max_surface_speed() const {
    const Aabb b = body_->display_bounds();
    Real reach = 0;  // the farthest drawn point from the pivot, in the body's frame
    for (int c = 0; c < 8 && !b.empty(); ++c)
        reach = std::max(reach, (b.corner(c) - pose_.pivot).norm());
    if (!std::isfinite(reach)) reach = 0;  // unbounded: the pivot's own speed
    return pose_.velocity.norm() +
           (pose_.omega.norm() * pose_.scale + std::abs(pose_.scale_rate)) * reach;
}

// ---------------------------------------------------------------------------------------------
// ObstacleSet

ObstacleSet::ObstacleSet(std::vector<std::unique_ptr<Obstacle>> obstacles) {
    for (auto& ob : obstacles) add(std::move(ob));
}

void ObstacleSet::add(std::unique_ptr<Obstacle> obstacle) {
    if (!obstacle) throw Error("ObstacleSet::add: null obstacle");
    bounds_.push_back(obstacle->bounds());
    obstacles_.push_back(std::move(obstacle));
}

int ObstacleSet::find(const std::string& name) const {
    for (std::size_t i = 0; i < obstacles_.size(); ++i)
        if (obstacles_[i]->name() == name) return int(i);
    return -1;
}

namespace {

// A lower bound of an obstacle's distance: the solid lies inside its bounds.
Real bounds_distance(const Vec3& p, const Aabb& b) {
    Real d2 = 0;
    for (int a = 0; a < 3; ++a) {
        const Real e = std::max({b.min[a] - p[a], p[a] - b.max[a], Real(0)});
        d2 += e * e;
    }
    return std::sqrt(d2);
}

}  // namespace

Real ObstacleSet::distance(const Vec3& p) const {
    Real best = kInf;
    for (std::size_t i = 0; i < obstacles_.size(); ++i) {
        if (bounds_distance(p, bounds_[i]) >= best) continue;
        best = std::min(best, obstacles_[i]->distance(p));
    }
    return best;
}

ObstacleHit ObstacleSet::closest(const Vec3& p) const {
    ObstacleHit hit;
    for (std::size_t i = 0; i < obstacles_.size(); ++i) {
        if (bounds_distance(p, bounds_[i]) >= hit.distance) continue;
        const Real d = obstacles_[i]->distance(p);
        if (d < hit.distance) {
            hit.distance = d;
            hit.index = int(i);
        }
    }
    if (hit.index >= 0) hit.normal = obstacles_[hit.index]->normal(p);
    return hit;
}

void ObstacleSet::set_time(Real t) {
    for (std::size_t i = 0; i < obstacles_.size(); ++i)
        if (obstacles_[i]->moves()) {
            obstacles_[i]->set_time(t);
            bounds_[i] = obstacles_[i]->bounds();
        }
}

bool ObstacleSet::moves() const {
    return std::any_of(obstacles_.begin(), obstacles_.end(),
                       [](const auto& o) { return o->moves(); });
}

Real ObstacleSet::max_surface_speed() const {
    Real fastest = 0;
    for (const auto& o : obstacles_) fastest = std::max(fastest, o->max_surface_speed());
    return fastest;
}

Aabb ObstacleSet::bounds() const {
    Aabb b;
    for (const Aabb& x : bounds_) b.extend(x);
    return b;
}

}  // namespace tide
