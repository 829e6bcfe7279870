#include "surfacing/marching_cubes.h"

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <limits>
#include <string>

#include "core/error.h"
#include "core/parallel.h"

namespace tide::surfacing {
namespace {

// ---------------------------------------------------------------------------------------------
// Case table, generated once from a face rule instead of typed in.
//
// On each cube face the crossed edges are joined into segments by a rule that looks only at
// that face's four corner signs; on an ambiguous face (two diagonal corners inside) the inside
// corners are always kept apart. The cube on the other side of the face sees the same signs,
// so it produces the same segments (reversed), which is what makes the mesh crack-free
// (Montani et al. 1994 use the same idea). Segments are oriented so that the surface is
// counter-clockwise seen from outside, chained into closed loops, and each loop is
// triangulated by a minimum-diagonal-length dynamic programme that never draws a diagonal
// between two vertices on one face: the neighbouring cube could draw the same diagonal, and
// that edge would then belong to four triangles.
// ---------------------------------------------------------------------------------------------

using Vec3d = Eigen::Vector3d;

Vec3d corner_position(int c) { return Vec3d(c & 1, (c >> 1) & 1, (c >> 2) & 1); }

std::array<CubeEdge, 12> make_cube_edges() {
    std::array<CubeEdge, 12> edges{};
    int n = 0;
    for (int axis = 0; axis < 3; ++axis)
        for (int c = 0; c < 8; ++c)
            if (!(c & (1 << axis))) edges[n++] = {c, axis};
    return edges;
}

struct CaseTable {
    std::array<std::uint16_t, 257> offset{};  // triangles of case m: [offset[m], offset[m+1])
    std::vector<std::array<std::uint8_t, 3>> triangles;  // cube-edge triples
};

int edge_between(const std::array<CubeEdge, 12>& edges, int a, int b) {
    for (int e = 0; e < 12; ++e) {
        int lo = edges[e].corner, hi = lo | (1 << edges[e].axis);
        if ((lo == a && hi == b) || (lo == b && hi == a)) return e;
    }
    throw Error("marching_cubes: corners " + std::to_string(a) + " and " + std::to_string(b) +
                " share no cube edge");
}

// Bit f set when cube edge e lies on face f (face = 2 * axis + side).
std::array<int, 12> edge_face_masks(const std::array<CubeEdge, 12>& edges) {
    std::array<int, 12> mask{};
    for (int e = 0; e < 12; ++e) {
        int a = edges[e].corner, b = a | (1 << edges[e].axis);
        for (int axis = 0; axis < 3; ++axis)
            for (int side = 0; side < 2; ++side)
                if (((a >> axis) & 1) == side && ((b >> axis) & 1) == side)
                    mask[e] |= 1 << (2 * axis + side);
    }
    return mask;
}

// Minimum-weight triangulation of a closed loop (Klincsek 1980 dynamic programme); chords
// between two vertices on one cube face are forbidden (infinite weight).
std::vector<std::array<std::uint8_t, 3>> triangulate_loop(const std::vector<int>& loop,
                                                          const std::array<Vec3d, 12>& mid,
                                                          const std::array<int, 12>& faces) {
    const int n = int(loop.size());
    const double inf = std::numeric_limits<double>::infinity();
    auto chord = [&](int i, int j) {
        if (j - i == 1 || (i == 0 && j == n - 1)) return 0.0;  // a loop segment
        if (faces[loop[i]] & faces[loop[j]]) return inf;
        return (mid[loop[i]] - mid[loop[j]]).norm();
    };
    std::vector<double> cost(n * n, 0.0);
    std::vector<int> split(n * n, -1);
    for (int len = 2; len < n; ++len)
        for (int i = 0; i + len < n; ++i) {
            int j = i + len;
            double best = inf;
            for (int k = i + 1; k < j; ++k) {
                double c = cost[i * n + k] + cost[k * n + j] + chord(i, k) + chord(k, j);
                if (c < best) best = c, split[i * n + j] = k;
            }
            cost[i * n + j] = best;
        }
    if (!std::isfinite(cost[n - 1]))
        throw Error("marching_cubes: a loop of " + std::to_string(n) +
                    " vertices has no valid triangulation");
    std::vector<std::array<std::uint8_t, 3>> tris;
    std::vector<std::pair<int, int>> stack{{0, n - 1}};
    while (!stack.empty()) {
        auto [i, j] = stack.back();
        stack.pop_back();
        if (j - i < 2) continue;
        int k = split[i * n + j];
        // Loop order is counter-clockwise seen from outside, and i < k < j keeps it.
        tris.push_back({std::uint8_t(loop[i]), std::uint8_t(loop[k]), std::uint8_t(loop[j])});
        stack.push_back({i, k});
        stack.push_back({k, j});
    }
    return tris;
}

std::vector<std::array<std::uint8_t, 3>> generate_case(int config,
                                                       const std::array<CubeEdge, 12>& edges) {
    auto inside = [&](int c) { return (config >> c) & 1; };
    std::array<Vec3d, 12> mid;
    for (int e = 0; e < 12; ++e)
        mid[e] = corner_position(edges[e].corner) + 0.5 * Vec3d::Unit(edges[e].axis);
    const std::array<int, 12> faces = edge_face_masks(edges);

    std::array<int, 12> next;
    next.fill(-1);
    auto add_segment = [&](int e1, int e2, const Vec3d& face_normal) {
        // Inside endpoint of e1: the segment must have it on its right seen from outside the
        // cube, i.e. ((q - p) x (c - p)) . n < 0; this makes a one-corner case wind
        // counter-clockwise around the outward surface normal.
        int c = edges[e1].corner;
        if (!inside(c)) c |= 1 << edges[e1].axis;
        Vec3d p = mid[e1], q = mid[e2];
        if ((q - p).cross(corner_position(c) - p).dot(face_normal) > 0) std::swap(e1, e2);
        if (next[e1] != -1) throw Error("marching_cubes: case table: edge used twice");
        next[e1] = e2;
    };

    for (int axis = 0; axis < 3; ++axis)
        for (int side = 0; side < 2; ++side) {
            int u = (axis + 1) % 3, v = (axis + 2) % 3;
            int base = side << axis;
            // The face's corners in cyclic order, and the edges between consecutive ones.
            int q[4] = {base, base | (1 << u), base | (1 << u) | (1 << v), base | (1 << v)};
            int fe[4];
            bool crossed[4];
            int ncrossed = 0;
            for (int k = 0; k < 4; ++k) {
                fe[k] = edge_between(edges, q[k], q[(k + 1) % 4]);
                crossed[k] = inside(q[k]) != inside(q[(k + 1) % 4]);
                ncrossed += crossed[k];
            }
            Vec3d normal = Vec3d::Unit(axis) * (side ? 1.0 : -1.0);
            if (ncrossed == 2) {
                int a = -1, b = -1;
                for (int k = 0; k < 4; ++k)
                    if (crossed[k]) (a < 0 ? a : b) = fe[k];
                add_segment(a, b, normal);
            } else if (ncrossed == 4) {
                // Ambiguous face: cut off each inside corner on its own (edges k-1 and k meet
                // at corner k).
                for (int k = 0; k < 4; ++k)
                    if (inside(q[k])) add_segment(fe[(k + 3) % 4], fe[k], normal);
            }
        }

    std::vector<std::array<std::uint8_t, 3>> tris;
    std::array<bool, 12> done{};
    for (int e = 0; e < 12; ++e) {
        if (next[e] < 0 || done[e]) continue;
        std::vector<int> loop;
        for (int x = e; !done[x]; x = next[x]) {
            if (next[x] < 0) throw Error("marching_cubes: case table: open loop");
            done[x] = true;
            loop.push_back(x);
        }
        if (loop.size() < 3) throw Error("marching_cubes: case table: degenerate loop");
        auto t = triangulate_loop(loop, mid, faces);
        tris.insert(tris.end(), t.begin(), t.end());
    }
    return tris;
}

const CaseTable& case_table() {
    static const CaseTable table = [] {
        CaseTable t;
        const auto& edges = cube_edges();
        for (int m = 0; m < 256; ++m) {
            t.offset[m] = std::uint16_t(t.triangles.size());
            auto tris = generate_case(m, edges);
            t.triangles.insert(t.triangles.end(), tris.begin(), tris.end());
        }
        t.offset[256] = std::uint16_t(t.triangles.size());
        return t;
    }();
    return table;
}

// ---------------------------------------------------------------------------------------------
// Grid traversal. Node indices run over [-1, n] per axis, -1 and n being the virtual outside
// layer. Crossed edges are stored per node layer k in [-1, nz - 1] (x and y edges in the layer,
// z edges from k to k + 1) as a row-sorted list of keys (i + 1) * 3 + axis with a start offset
// per row j in [-1, ny - 1]: memory follows the surface, plus one integer per row.
// ---------------------------------------------------------------------------------------------

struct EdgeLayer {
    std::vector<std::uint32_t> keys;
    std::vector<std::uint32_t> row_start;  // rows j = -1 .. ny - 1, plus the end
    std::vector<Vec3f> positions, normals;
    std::size_t base = 0;  // global index of this layer's first vertex
};

class Traversal {
  public:
    Traversal(const ScalarGrid<float>& f, float iso) : f_(f), iso_(iso), n_(f.dims()) {}

    // inside flags of node row (·, j, k) for i = -1 .. nx, stored at [i + 1].
    void load_row(int j, int k, std::uint8_t* out) const {
        const int nx = n_.x();
        if (j < 0 || k < 0 || j >= n_.y() || k >= n_.z()) {
            std::fill(out, out + nx + 2, std::uint8_t(0));
            return;
        }
        const float* row = f_.data() + f_.index(0, j, k);
        out[0] = out[nx + 1] = 0;
        for (int i = 0; i < nx; ++i) out[i + 1] = row[i] > iso_;
    }

    Vec3d gradient(int i, int j, int k) const {
        Vec3d g;
        const int idx[3] = {i, j, k};
        for (int a = 0; a < 3; ++a) {
            int lo[3] = {i, j, k}, hi[3] = {i, j, k};
            lo[a] = std::max(idx[a] - 1, 0);
            hi[a] = std::min(idx[a] + 1, n_[a] - 1);
            g[a] = hi[a] == lo[a] ? 0.0
                                  : (double(f_(hi[0], hi[1], hi[2])) - f_(lo[0], lo[1], lo[2])) /
                                        (hi[a] - lo[a]);
        }
        return g;
    }

    // Vertex on the crossed edge from node (i, j, k) along `axis`.
    void vertex(int i, int j, int k, int axis, Vec3f& pos, Vec3f& normal) const {
        int a[3] = {i, j, k}, b[3] = {i, j, k};
        b[axis] += 1;
        const bool real_a = f_.in_bounds(a[0], a[1], a[2]);
        const bool real_b = f_.in_bounds(b[0], b[1], b[2]);
        const float va = real_a ? f_(a[0], a[1], a[2]) : 0.f;
        const float vb = real_b ? f_(b[0], b[1], b[2]) : 0.f;
        const bool a_inside = real_a && va > iso_;
        double t = 0.5;  // edges to the virtual layer: halfway
        if (real_a && real_b) {
            t = (double(iso_) - va) / (double(vb) - va);
            if (!(t >= 0 && t <= 1)) t = 0.5;  // NaN values
        }
        Vec3d p = Vec3d(i, j, k);
        p[axis] += t;
        pos = (f_.origin().cast<double>() + double(f_.spacing()) * p).cast<float>();

        Vec3d g = Vec3d::Zero();
        if (real_a) g += (real_b ? 1 - t : 1.0) * gradient(a[0], a[1], a[2]);
        if (real_b) g += (real_a ? t : 1.0) * gradient(b[0], b[1], b[2]);
        double len = g.norm();
        if (len > 1e-30 && std::isfinite(len)) {
            normal = (-g / len).cast<float>();
        } else {  // flat or invalid field: point from the inside node to the outside one
            normal = Vec3f::Unit(axis) * (a_inside ? 1.f : -1.f);
        }
    }

    const Vec3i& dims() const { return n_; }

  private:
    const ScalarGrid<float>& f_;
    float iso_;
    Vec3i n_;
};

void find_crossings(const Traversal& tr, int k, EdgeLayer& layer) {
    const Vec3i n = tr.dims();
    const int nx = n.x(), ny = n.y();
    std::vector<std::uint8_t> buf(3 * std::size_t(nx + 2));
    std::uint8_t* cur = buf.data();
    std::uint8_t* nxt = cur + nx + 2;
    std::uint8_t* up = nxt + nx + 2;
    layer.row_start.assign(std::size_t(ny) + 2, 0);
    tr.load_row(-1, k, cur);
    for (int j = -1; j < ny; ++j) {
        tr.load_row(j + 1, k, nxt);
        tr.load_row(j, k + 1, up);
        layer.row_start[j + 1] = std::uint32_t(layer.keys.size());
        for (int i = -1; i < nx; ++i) {
            const std::uint8_t a = cur[i + 1];
            const std::uint32_t key = std::uint32_t(i + 1) * 3;
            if (a != cur[i + 2]) layer.keys.push_back(key + 0);
            if (a != nxt[i + 1]) layer.keys.push_back(key + 1);
            if (a != up[i + 1]) layer.keys.push_back(key + 2);
        }
        std::swap(cur, nxt);
    }
    layer.row_start[ny + 1] = std::uint32_t(layer.keys.size());

    layer.positions.resize(layer.keys.size());
    layer.normals.resize(layer.keys.size());
    for (int j = -1; j < ny; ++j)
        for (std::uint32_t v = layer.row_start[j + 1]; v < layer.row_start[j + 2]; ++v) {
            const std::uint32_t key = layer.keys[v];
            tr.vertex(int(key / 3) - 1, j, k, int(key % 3), layer.positions[v], layer.normals[v]);
        }
}

// Global index of the vertex on the edge from node (i, j) of `layer` along `axis`.
std::int32_t lookup(const EdgeLayer& layer, int i, int j, int axis) {
    const std::uint32_t key = std::uint32_t(i + 1) * 3 + axis;
    auto first = layer.keys.begin() + layer.row_start[j + 1];
    auto last = layer.keys.begin() + layer.row_start[j + 2];
    auto it = std::lower_bound(first, last, key);
    if (it == last || *it != key) throw Error("marching_cubes: internal error: missing edge");
    return std::int32_t(layer.base + (it - layer.keys.begin()));
}

void emit_triangles(const Traversal& tr, int k, const EdgeLayer& lo, const EdgeLayer* hi,
                    std::vector<Tri>& out) {
    const CaseTable& table = case_table();
    const auto& edges = cube_edges();
    const Vec3i n = tr.dims();
    const int nx = n.x(), ny = n.y();
    std::vector<std::uint8_t> buf(4 * std::size_t(nx + 2));
    std::uint8_t* r[4] = {buf.data(), buf.data() + (nx + 2), buf.data() + 2 * (nx + 2),
                          buf.data() + 3 * (nx + 2)};  // (dy, dz) = (0,0), (1,0), (0,1), (1,1)
    tr.load_row(-1, k, r[0]);
    tr.load_row(-1, k + 1, r[2]);
    for (int j = -1; j < ny; ++j) {
        tr.load_row(j + 1, k, r[1]);
        tr.load_row(j + 1, k + 1, r[3]);
        for (int i = -1; i < nx; ++i) {
            const int x = i + 1;
            const int config = r[0][x] | r[0][x + 1] << 1 | r[1][x] << 2 | r[1][x + 1] << 3 |
                               r[2][x] << 4 | r[2][x + 1] << 5 | r[3][x] << 6 | r[3][x + 1] << 7;
            if (config == 0 || config == 255) continue;
            std::int32_t vid[12];
            std::fill(vid, vid + 12, -1);
            for (int t = table.offset[config]; t < table.offset[config + 1]; ++t) {
                Tri tri;
                for (int c = 0; c < 3; ++c) {
                    const int e = table.triangles[t][c];
                    if (vid[e] < 0) {
                        const int corner = edges[e].corner;
                        const int dx = corner & 1, dy = (corner >> 1) & 1, dz = corner >> 2;
                        vid[e] = lookup(dz ? *hi : lo, i + dx, j + dy, edges[e].axis);
                    }
                    tri[c] = vid[e];
                }
                out.push_back(tri);
            }
        }
        std::swap(r[0], r[1]);
        std::swap(r[2], r[3]);
    }
}

}  // namespace

const std::array<CubeEdge, 12>& cube_edges() {
    static const std::array<CubeEdge, 12> edges = make_cube_edges();
    return edges;
}

std::vector<std::array<std::uint8_t, 3>> marching_cubes_case(int configuration) {
    if (configuration < 0 || configuration > 255)
        throw Error("marching_cubes_case: configuration " + std::to_string(configuration) +
                    " is not in [0, 255]");
    const CaseTable& t = case_table();
    return {t.triangles.begin() + t.offset[configuration],
            t.triangles.begin() + t.offset[configuration + 1]};
}

TriangleMesh marching_cubes(const ScalarGrid<float>& field, float iso) {
    TriangleMesh mesh;
    if (field.size() == 0) return mesh;
    const Vec3i n = field.dims();
    if (std::size_t(n.x() + 2) * 3 >= std::numeric_limits<std::uint32_t>::max())
        throw Error("marching_cubes: grid row of " + std::to_string(n.x()) + " nodes is too long");
    case_table();  // build before the parallel loops (static init is thread-safe anyway)
    Traversal tr(field, iso);

    // Pass 1: crossed edges and their vertices, per node layer k = -1 .. nz - 1.
    const int nlayers = n.z() + 1;
    std::vector<EdgeLayer> layers(nlayers);
    parallel_for(
        0, nlayers, [&](std::size_t l) { find_crossings(tr, int(l) - 1, layers[l]); }, 1);
    std::size_t nverts = 0;
    for (auto& l : layers) {
        l.base = nverts;
        nverts += l.keys.size();
    }
    if (nverts > std::size_t(std::numeric_limits<std::int32_t>::max()))
        throw Error("marching_cubes: " + std::to_string(nverts) +
                    " vertices exceed 32-bit triangle indices; use a coarser voxel size");

    // Pass 2: triangles per cube layer k = -1 .. nz - 1 (cube between node layers k, k + 1).
    std::vector<std::vector<Tri>> tris(nlayers);
    parallel_for(
        0, nlayers,
        [&](std::size_t l) {
            const EdgeLayer* hi = l + 1 < layers.size() ? &layers[l + 1] : nullptr;
            emit_triangles(tr, int(l) - 1, layers[l], hi, tris[l]);
        },
        1);

    // Concatenate in layer order, so the result does not depend on the schedule.
    std::vector<std::size_t> tri_base(nlayers + 1, 0);
    for (int l = 0; l < nlayers; ++l) tri_base[l + 1] = tri_base[l] + tris[l].size();
    mesh.positions.resize(nverts);
    mesh.normals.resize(nverts);
    mesh.triangles.resize(tri_base[nlayers]);
    parallel_for(
        0, nlayers,
        [&](std::size_t l) {
            std::copy(layers[l].positions.begin(), layers[l].positions.end(),
                      mesh.positions.begin() + layers[l].base);
            std::copy(layers[l].normals.begin(), layers[l].normals.end(),
                      mesh.normals.begin() + layers[l].base);
            std::copy(tris[l].begin(), tris[l].end(), mesh.triangles.begin() + tri_base[l]);
            layers[l] = EdgeLayer();  // free as we go
            tris[l] = std::vector<Tri>();
        },
        1);
    return mesh;
}

}  // namespace tide::surfacing
