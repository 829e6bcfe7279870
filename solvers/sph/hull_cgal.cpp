// The only translation unit that includes CGAL (its headers cost about 15 s to compile).
#include <CGAL/Exact_predicates_inexact_constructions_kernel.h>
#include <CGAL/Surface_mesh.h>
#include <CGAL/convex_hull_3.h>

#include <vector>

#include "solvers/sph/hull.h"

namespace tide::solvers {

bool cgal_hull(const Vec3* points, int count, SmallHull& hull) {
    using Kernel = CGAL::Exact_predicates_inexact_constructions_kernel;
    using Point = Kernel::Point_3;
    const int n = std::min(count, SmallHull::kMaxPoints);
    if (n < 4) return false;
    std::vector<Point> input;
    input.reserve(std::size_t(n));
    for (int i = 0; i < n; ++i)
        input.emplace_back(double(points[i].x()), double(points[i].y()), double(points[i].z()));
    // A flat set has no 3-D hull (CGAL would return the polygon): find two distinct points,
    // a third off their line and a fourth off their plane.
    int b = 1, c = 0;
    while (b < n && input[std::size_t(b)] == input[0]) ++b;
    if (b == n) return false;
    while (c < n && CGAL::collinear(input[0], input[std::size_t(b)], input[std::size_t(c)])) ++c;
    if (c == n) return false;
    int d = 0;
    while (d < n && CGAL::coplanar(input[0], input[std::size_t(b)], input[std::size_t(c)],
                                   input[std::size_t(d)]))
        ++d;
    if (d == n) return false;
    CGAL::Surface_mesh<Point> mesh;
    CGAL::convex_hull_3(input.begin(), input.end(), mesh);
    // Hull vertices are input points: map each back to its index.
    auto index_of = [&](const Point& p) {
        for (int i = 0; i < n; ++i)
            if (input[std::size_t(i)] == p) return i;
        return -1;
    };
    std::vector<std::array<int, 3>> faces;
    for (auto f : mesh.faces()) {
        std::array<int, 3> t{};
        int k = 0;
        for (auto v : CGAL::vertices_around_face(mesh.halfedge(f), mesh)) {
            if (k == 3) return false;  // hulls of convex_hull_3 are triangulated
            t[std::size_t(k++)] = index_of(mesh.point(v));
        }
        if (k != 3 || t[0] < 0 || t[1] < 0 || t[2] < 0) return false;
        faces.push_back(t);
    }
    return hull.assign(points, n, faces.data(), int(faces.size()));
}

}  // namespace tide::solvers
