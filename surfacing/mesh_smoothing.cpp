#include "surfacing/mesh_smoothing.h"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <map>

#include "core/parallel.h"

namespace tide::surfacing {
namespace {

/// Each vertex's neighbours along the mesh's edges, compressed (CSR), without repeats.
struct Adjacency {
    std::vector<std::uint32_t> start;  ///< size vertices + 1
    std::vector<std::int32_t> neighbour;
};

Adjacency adjacency(const TriangleMesh& mesh) {
    const std::size_t nv = mesh.positions.size();
    Adjacency a;
    a.start.assign(nv + 1, 0);
    for (const Tri& t : mesh.triangles)
        for (int k = 0; k < 3; ++k) a.start[t[k] + 1] += 2;
    for (std::size_t v = 0; v < nv; ++v) a.start[v + 1] += a.start[v];
    a.neighbour.resize(a.start[nv]);
    std::vector<std::uint32_t> fill(a.start.begin(), a.start.end() - 1);
    for (const Tri& t : mesh.triangles)
        for (int k = 0; k < 3; ++k) {
            a.neighbour[fill[t[k]]++] = t[(k + 1) % 3];
            a.neighbour[fill[t[k]]++] = t[(k + 2) % 3];
        }
    // Each edge of a closed mesh is listed twice per end: keep one of each.
    std::uint32_t out = 0;
    for (std::size_t v = 0; v < nv; ++v) {
        auto first = a.neighbour.begin() + a.start[v], last = a.neighbour.begin() + a.start[v + 1];
        std::sort(first, last);
        last = std::unique(first, last);
        a.start[v] = out;
        for (auto it = first; it != last; ++it) a.neighbour[out++] = *it;
    }
    a.start[nv] = out;
    a.neighbour.resize(out);
    return a;
}

/// x <- x + factor * (mean of neighbours - x), in parallel, from `in` to `out`.
void umbrella_step(const Adjacency& a, const std::vector<Vec3f>& in, std::vector<Vec3f>& out,
                   float factor) {
    parallel_for_ranges(0, in.size(), [&](std::size_t b, std::size_t e) {
        for (std::size_t v = b; v < e; ++v) {
            const std::uint32_t s0 = a.start[v], s1 = a.start[v + 1];
            if (s0 == s1) {
                out[v] = in[v];
                continue;
            }
            Eigen::Vector3d mean = Eigen::Vector3d::Zero();
            for (std::uint32_t s = s0; s < s1; ++s) mean += in[a.neighbour[s]].cast<double>();
            mean /= double(s1 - s0);
            out[v] = (in[v].cast<double>() + factor * (mean - in[v].cast<double>())).cast<float>();
        }
    });
}

}  // namespace

void smooth_mesh(TriangleMesh& mesh, int iterations, float lambda, float mu) {
    if (iterations <= 0 || mesh.triangles.empty()) return;
    const Adjacency a = adjacency(mesh);
    std::vector<Vec3f> other(mesh.positions.size());
    for (int it = 0; it < iterations; ++it) {
        umbrella_step(a, mesh.positions, other, lambda);
        if (mu != 0)
            umbrella_step(a, other, mesh.positions, mu);
        else
            mesh.positions.swap(other);
    }
    compute_vertex_normals(mesh);
}

std::vector<double> component_volumes(const TriangleMesh& mesh, const std::vector<int>& component,
                                      int count) {
    // Signed tetrahedra against each component's first vertex (any origin gives a closed
    // surface's volume; a near one keeps the precision).
    std::vector<int> origin(count, -1);
    for (std::size_t v = 0; v < component.size(); ++v)
        if (component[v] >= 0 && origin[component[v]] < 0) origin[component[v]] = int(v);
    std::vector<double> volume(count, 0);
    for (const Tri& t : mesh.triangles) {
        const int c = component[t[0]];
        if (c < 0) continue;
        const Eigen::Vector3d o = mesh.positions[origin[c]].cast<double>();
        const Eigen::Vector3d a = mesh.positions[t[0]].cast<double>() - o,
                              b = mesh.positions[t[1]].cast<double>() - o,
                              d = mesh.positions[t[2]].cast<double>() - o;
        volume[c] += a.dot(b.cross(d)) / 6;
    }
    return volume;
}

void correct_volumes(TriangleMesh& mesh, const std::vector<int>& group,
                     const std::vector<double>& target, double max_step, int steps) {
    const int ngroups = int(target.size());
    if (ngroups == 0 || mesh.triangles.empty()) return;
    if (mesh.normals.size() != mesh.positions.size()) compute_vertex_normals(mesh);
    for (int step = 0; step < steps; ++step) {
        std::vector<double> volume = component_volumes(mesh, group, ngroups);
        std::vector<double> area(ngroups, 0);
        for (const Tri& t : mesh.triangles) {
            const int g = group[t[0]];
            if (g < 0) continue;
            const Eigen::Vector3d a = mesh.positions[t[0]].cast<double>(),
                                  b = mesh.positions[t[1]].cast<double>(),
                                  c = mesh.positions[t[2]].cast<double>();
            area[g] += 0.5 * (b - a).cross(c - a).norm();
        }
        std::vector<double> offset(ngroups, 0);
        bool moved = false;
        for (int g = 0; g < ngroups; ++g)
            if (target[g] > 0 && area[g] > 0) {
                offset[g] = std::clamp((target[g] - volume[g]) / area[g], -max_step, max_step);
                moved |= std::abs(offset[g]) > 1e-7 * max_step;
            }
        if (!moved) break;
        for (std::size_t v = 0; v < mesh.positions.size(); ++v)
            if (group[v] >= 0) mesh.positions[v] += float(offset[group[v]]) * mesh.normals[v];
        compute_vertex_normals(mesh);
    }
}

Roughness surface_roughness(const TriangleMesh& mesh, double patch,
                            const std::optional<Aabb>& window) {
    // Per square: the normal equations of y = a x + b z + c, summed in coordinates relative
    // to the square's corner.
    struct Fit {
        Eigen::Matrix3d ata = Eigen::Matrix3d::Zero();
        Eigen::Vector3d aty = Eigen::Vector3d::Zero();
        std::vector<Eigen::Vector3d> points;
    };
    std::map<std::pair<long, long>, Fit> squares;
    TriangleMesh with_normals;
    const TriangleMesh* m = &mesh;
    if (mesh.normals.size() != mesh.positions.size()) {
        with_normals = mesh;
        compute_vertex_normals(with_normals);
        m = &with_normals;
    }
    for (std::size_t v = 0; v < m->positions.size(); ++v) {
        if (m->normals[v].y() < 0.9f) continue;
        if (window && !window->contains(m->positions[v].cast<Real>())) continue;
        const Eigen::Vector3d p = m->positions[v].cast<double>();
        const long i = long(std::floor(p.x() / patch)), k = long(std::floor(p.z() / patch));
        Fit& f = squares[{i, k}];
        const Eigen::Vector3d row(p.x() - i * patch, p.z() - k * patch, 1);
        f.ata += row * row.transpose();
        f.aty += row * p.y();
        f.points.emplace_back(row.x(), row.y(), p.y());  // (x', z', y)
    }
    double sum2 = 0;
    std::size_t count = 0;
    for (const auto& [key, f] : squares) {
        if (f.points.size() < 8) continue;
        const Eigen::Vector3d abc = f.ata.ldlt().solve(f.aty);
        const double norm = std::sqrt(1 + abc[0] * abc[0] + abc[1] * abc[1]);
        for (const Eigen::Vector3d& q : f.points) {
            const double d = (q.z() - (abc[0] * q.x() + abc[1] * q.y() + abc[2])) / norm;
            sum2 += d * d;
            ++count;
        }
    }
    return {count ? std::sqrt(sum2 / double(count)) : 0, count};
}

std::map<std::pair<long, long>, double> top_heights(const TriangleMesh& mesh, const Aabb& window,
                                                    Real step) {
    std::map<std::pair<long, long>, double> height;
    for (const Tri& t : mesh.triangles) {
        const Vec3f a = mesh.positions[t[0]], b = mesh.positions[t[1]], c = mesh.positions[t[2]];
        const float area = (b.x() - a.x()) * (c.z() - a.z()) - (c.x() - a.x()) * (b.z() - a.z());
        if (!(std::abs(area) > 0) || !window.contains(a.cast<Real>())) continue;
        const long i0 = long(std::ceil(std::min({a.x(), b.x(), c.x()}) / step)),
                   i1 = long(std::floor(std::max({a.x(), b.x(), c.x()}) / step)),
                   k0 = long(std::ceil(std::min({a.z(), b.z(), c.z()}) / step)),
                   k1 = long(std::floor(std::max({a.z(), b.z(), c.z()}) / step));
        for (long i = i0; i <= i1; ++i)
            for (long k = k0; k <= k1; ++k) {
                const double x = i * step, z = k * step;
                // Barycentric coordinates in the x-z projection.
                const double u = ((b.x() - x) * (c.z() - z) - (c.x() - x) * (b.z() - z)) / area,
                             v = ((c.x() - x) * (a.z() - z) - (a.x() - x) * (c.z() - z)) / area;
                const double w = 1 - u - v;
                if (u < 0 || v < 0 || w < 0) continue;
                const double y = u * a.y() + v * b.y() + w * c.y();
                auto [it, fresh] = height.try_emplace({i, k}, y);
                if (!fresh) it->second = std::max(it->second, y);
            }
    }
    return height;
}

}  // namespace tide::surfacing
