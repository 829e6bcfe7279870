#include "core/mesh.h"

#include <Eigen/Geometry>
#include <algorithm>
#include <cstdint>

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

}  // namespace tide
