#include "core/mesh.h"

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <map>

namespace tide {

double mesh_area(const TriangleMesh& mesh) {
    double area = 0;
    for (const Tri& t : mesh.triangles) {
        Eigen::Vector3d a = mesh.positions[t[0]].cast<double>();
        Eigen::Vector3d b = mesh.positions[t[1]].cast<double>();
        Eigen::Vector3d c = mesh.positions[t[2]].cast<double>();
        area += 0.5 * (b - a).cross(c - a).norm();
    }
    return area;
}

double mesh_volume(const TriangleMesh& mesh) {
    // Divergence theorem: sum of signed tetrahedra (origin, a, b, c). Taken relative to the
    // first vertex so that large coordinates do not cost precision.
    if (mesh.positions.empty()) return 0;
    const Eigen::Vector3d o = mesh.positions[0].cast<double>();
    double volume = 0;
    for (const Tri& t : mesh.triangles) {
        Eigen::Vector3d a = mesh.positions[t[0]].cast<double>() - o;
        Eigen::Vector3d b = mesh.positions[t[1]].cast<double>() - o;
        Eigen::Vector3d c = mesh.positions[t[2]].cast<double>() - o;
        volume += a.dot(b.cross(c));
    }
    return volume / 6;
}

std::size_t mesh_open_or_inconsistent_edges(const TriangleMesh& mesh) {
    // Each directed edge a -> b becomes (min, max, direction); a good undirected edge appears
    // exactly twice, once in each direction.
    std::vector<std::uint64_t> half;
    half.reserve(mesh.triangles.size() * 3);
    for (const Tri& t : mesh.triangles)
        for (int k = 0; k < 3; ++k) {
            std::uint32_t a = std::uint32_t(t[k]), b = std::uint32_t(t[(k + 1) % 3]);
            std::uint64_t lo = std::min(a, b), hi = std::max(a, b);
            half.push_back((lo << 32 | hi) << 1 | (a > b ? 1u : 0u));
        }
    std::sort(half.begin(), half.end());
    std::size_t bad = 0;
    for (std::size_t i = 0; i < half.size();) {
        std::size_t j = i;
        while (j < half.size() && (half[j] >> 1) == (half[i] >> 1)) ++j;
        const std::uint64_t key = half[i] >> 1;
        const bool degenerate = (key >> 32) == (key & 0xffffffffu);
        if (degenerate || j - i != 2 || (half[i] & 1) == (half[i + 1] & 1)) ++bad;
        i = j;
    }
    return bad;
}

void compute_vertex_normals(TriangleMesh& mesh) {
    // The unnormalised cross product is twice the triangle area along its normal, so summing
    // it weights each face by area.
    std::vector<Eigen::Vector3d> sum(mesh.positions.size(), Eigen::Vector3d::Zero());
    for (const Tri& t : mesh.triangles) {
        Eigen::Vector3d a = mesh.positions[t[0]].cast<double>();
        Eigen::Vector3d b = mesh.positions[t[1]].cast<double>();
        Eigen::Vector3d c = mesh.positions[t[2]].cast<double>();
        Eigen::Vector3d n = (b - a).cross(c - a);
        for (int k = 0; k < 3; ++k) sum[t[k]] += n;
    }
    mesh.normals.resize(mesh.positions.size());
    for (std::size_t v = 0; v < sum.size(); ++v) {
        double len = sum[v].norm();
        mesh.normals[v] = len > 0 ? (sum[v] / len).cast<float>() : Vec3f(0, 0, 1);
    }
}

TriangleMesh box_mesh(const Vec3f& min, const Vec3f& max) {
    TriangleMesh m;
    for (int c = 0; c < 8; ++c)
        m.positions.emplace_back(c & 1 ? max.x() : min.x(), c & 2 ? max.y() : min.y(),
                                 c & 4 ? max.z() : min.z());
    // Each face as a quad, counter-clockwise seen from outside, split in two.
    const int quads[6][4] = {{0, 2, 3, 1}, {4, 5, 7, 6}, {0, 1, 5, 4},
                             {2, 6, 7, 3}, {0, 4, 6, 2}, {1, 3, 7, 5}};
    for (const auto& q : quads) {
        m.triangles.emplace_back(q[0], q[1], q[2]);
        m.triangles.emplace_back(q[0], q[2], q[3]);
    }
    return m;
}

TriangleMesh tank_mesh(const Vec3f& inner_min, const Vec3f& inner_max, float wall, bool open_top) {
    Vec3f outer_max = inner_max + Vec3f::Constant(wall);
    if (open_top) outer_max.y() = inner_max.y();
    TriangleMesh m = box_mesh(inner_min - Vec3f::Constant(wall), outer_max);
    const TriangleMesh inner = box_mesh(inner_min, inner_max);
    constexpr int kTopQuad = 3;  // box_mesh's face {2, 6, 7, 3}: y = max
    auto keep = [&](std::size_t t) { return !open_top || t / 2 != kTopQuad; };
    std::vector<Tri> tris;
    for (std::size_t t = 0; t < m.triangles.size(); ++t)
        if (keep(t)) tris.push_back(m.triangles[t]);
    // The cavity: the inner box turned inside out (its faces look into the tank).
    for (std::size_t t = 0; t < inner.triangles.size(); ++t)
        if (keep(t)) {
            const Tri& f = inner.triangles[t];
            tris.emplace_back(f[0] + 8, f[2] + 8, f[1] + 8);
        }
    m.positions.insert(m.positions.end(), inner.positions.begin(), inner.positions.end());
    if (open_top) {
        // The rim between the outer and inner top edges, facing up.
        const int ring[4] = {2, 6, 7, 3};
        for (int k = 0; k < 4; ++k) {
            const int o0 = ring[k], o1 = ring[(k + 1) % 4], i0 = o0 + 8, i1 = o1 + 8;
            for (Tri t : {Tri(o0, o1, i1), Tri(o0, i1, i0)}) {
                const Vec3f n =
                    (m.positions[std::size_t(t[1])] - m.positions[std::size_t(t[0])])
                        .cross(m.positions[std::size_t(t[2])] - m.positions[std::size_t(t[0])]);
                if (n.y() < 0) std::swap(t[1], t[2]);
                tris.push_back(t);
            }
        }
    }
    m.triangles = std::move(tris);
    return m;
}

TriangleMesh icosphere_mesh(const Vec3f& center, float radius, int levels) {
    const float g = (1.0f + std::sqrt(5.0f)) / 2.0f;
    std::vector<Vec3f> p = {{-1, g, 0}, {1, g, 0}, {-1, -g, 0}, {1, -g, 0},
                            {0, -1, g}, {0, 1, g}, {0, -1, -g}, {0, 1, -g},
                            {g, 0, -1}, {g, 0, 1}, {-g, 0, -1}, {-g, 0, 1}};
    for (auto& v : p) v.normalize();
    std::vector<Tri> f = {{0, 11, 5}, {0, 5, 1},  {0, 1, 7},   {0, 7, 10}, {0, 10, 11},
                          {1, 5, 9},  {5, 11, 4}, {11, 10, 2}, {10, 7, 6}, {7, 1, 8},
                          {3, 9, 4},  {3, 4, 2},  {3, 2, 6},   {3, 6, 8},  {3, 8, 9},
                          {4, 9, 5},  {2, 4, 11}, {6, 2, 10},  {8, 6, 7},  {9, 8, 1}};
    for (int l = 0; l < levels; ++l) {
        std::map<std::pair<int, int>, int> mid;
        auto midpoint = [&](int a, int b) {
            auto key = std::minmax(a, b);
            auto it = mid.find(key);
            if (it != mid.end()) return it->second;
            p.push_back((p[a] + p[b]).normalized());
            return mid[key] = int(p.size()) - 1;
        };
        std::vector<Tri> next;
        for (const Tri& t : f) {
            const int a = midpoint(t[0], t[1]), b = midpoint(t[1], t[2]), c = midpoint(t[2], t[0]);
            next.insert(next.end(), {{t[0], a, c}, {t[1], b, a}, {t[2], c, b}, {a, b, c}});
        }
        f = std::move(next);
    }
    TriangleMesh m;
    m.normals = p;
    for (const auto& v : p) m.positions.push_back(center + radius * v);
    m.triangles = std::move(f);
    // The base icosahedron's faces are listed clockwise seen from outside: flip them all.
    const Tri& t0 = m.triangles[0];
    if ((p[t0[1]] - p[t0[0]]).cross(p[t0[2]] - p[t0[0]]).dot(p[t0[0]]) < 0)
        for (Tri& t : m.triangles) std::swap(t[1], t[2]);
    return m;
}

}  // namespace tide
