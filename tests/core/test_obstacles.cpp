// Signed-distance obstacles: analytic primitives, mesh SDF (exact distance, robust sign),
// loading errors and strict scene reading.
#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <cmath>
#include <cstdio>
#include <ctime>
#include <filesystem>
#include <fstream>
#include <map>
#include <numbers>
#include <random>

#include "core/error.h"
#include "core/json_reader.h"
#include "core/mesh.h"
#include "core/obstacles.h"

namespace tide {
namespace {

namespace fs = std::filesystem;

constexpr bool kDouble = std::is_same_v<Real, double>;
// Tolerance for comparing Real-valued distances that are exact in exact arithmetic.
const Real kEps = kDouble ? Real(1e-12) : Real(2e-6);
// Offset from the surface for the sign tests near edges and vertices.
const double kOffset = kDouble ? 1e-6 : 1e-4;

Vec3 v3(double x, double y, double z) { return Vec3(Real(x), Real(y), Real(z)); }

/// A fresh directory under the system temp dir, removed at the end of the test.
class TempDir {
  public:
    TempDir() {
        std::random_device rd;
        path_ = fs::temp_directory_path() / ("tide_obstacles_" + std::to_string(rd()));
        fs::create_directories(path_);
    }
    ~TempDir() {
        std::error_code ec;
        fs::remove_all(path_, ec);
    }
    const fs::path& path() const { return path_; }

  private:
    fs::path path_;
};

// --- mesh writers -----------------------------------------------------------------------------

struct RawMesh {
    std::vector<Eigen::Vector3d> v;
    std::vector<Tri> t;
};

RawMesh raw(const TriangleMesh& mesh) {
    RawMesh m;
    for (const auto& p : mesh.positions) m.v.push_back(p.cast<double>());
    m.t = mesh.triangles;
    return m;
}

RawMesh unit_cube() { return raw(box_mesh(Vec3f::Zero(), Vec3f::Ones())); }

/// core's icosphere; float vertices, held exactly in double.
RawMesh icosphere(int levels, double radius) {
    return raw(icosphere_mesh(Vec3f::Zero(), float(radius), levels));
}

/// Torus around the y axis, major radius R, minor radius r, nu x nv quads (2 nu nv triangles).
RawMesh torus(int nu, int nv, double R, double r) {
    RawMesh m;
    for (int i = 0; i < nu; ++i)
        for (int j = 0; j < nv; ++j) {
            const double u = 2 * std::numbers::pi * i / nu, w = 2 * std::numbers::pi * j / nv;
            const double rho = R + r * std::cos(w);
            m.v.emplace_back(rho * std::cos(u), r * std::sin(w), rho * std::sin(u));
        }
    auto id = [&](int i, int j) { return (i % nu) * nv + (j % nv); };
    for (int i = 0; i < nu; ++i)
        for (int j = 0; j < nv; ++j) {
            const int a = id(i, j), b = id(i + 1, j), c = id(i + 1, j + 1), d = id(i, j + 1);
            m.t.emplace_back(a, d, c);
            m.t.emplace_back(a, c, b);
        }
    return m;
}

void write_obj(const fs::path& file, const RawMesh& m) {
    std::ofstream f(file);
    f.precision(17);
    for (const auto& p : m.v) f << "v " << p.x() << " " << p.y() << " " << p.z() << "\n";
    for (const auto& t : m.t) f << "f " << t[0] + 1 << " " << t[1] + 1 << " " << t[2] + 1 << "\n";
}

void write_ascii_stl(const fs::path& file, const RawMesh& m) {
    std::ofstream f(file);
    f.precision(9);
    f << "solid test\n";
    for (const auto& t : m.t) {
        const Eigen::Vector3d n = (m.v[t[1]] - m.v[t[0]]).cross(m.v[t[2]] - m.v[t[0]]).normalized();
        f << " facet normal " << n.x() << " " << n.y() << " " << n.z() << "\n  outer loop\n";
        for (int k = 0; k < 3; ++k)
            f << "   vertex " << m.v[t[k]].x() << " " << m.v[t[k]].y() << " " << m.v[t[k]].z()
              << "\n";
        f << "  endloop\n endfacet\n";
    }
    f << "endsolid test\n";
}

void write_ascii_ply(const fs::path& file, const RawMesh& m) {
    std::ofstream f(file);
    f.precision(9);
    f << "ply\nformat ascii 1.0\nelement vertex " << m.v.size()
      << "\nproperty float x\nproperty float y\nproperty float z\nelement face " << m.t.size()
      << "\nproperty list uchar int vertex_indices\nend_header\n";
    for (const auto& p : m.v) f << p.x() << " " << p.y() << " " << p.z() << "\n";
    for (const auto& t : m.t) f << "3 " << t[0] << " " << t[1] << " " << t[2] << "\n";
}

/// A random point on triangle t of `mesh`, biased towards its edges and vertices: a third of
/// the points lie on a vertex, a third on an edge, a third anywhere.
Eigen::Vector3d surface_point(const TriangleMesh& mesh, std::mt19937& rng) {
    std::uniform_int_distribution<std::size_t> pick(0, mesh.triangles.size() - 1);
    std::uniform_real_distribution<double> u01(0, 1);
    const Tri& t = mesh.triangles[pick(rng)];
    const Eigen::Vector3d a = mesh.positions[t[0]].cast<double>(),
                          b = mesh.positions[t[1]].cast<double>(),
                          c = mesh.positions[t[2]].cast<double>();
    const int kind = int(u01(rng) * 3);
    if (kind == 0) return std::array{a, b, c}[rng() % 3];
    if (kind == 1) {
        const double s = u01(rng);
        return std::array{a + s * (b - a), b + s * (c - b), c + s * (a - c)}[rng() % 3];
    }
    double x = u01(rng), y = u01(rng);
    if (x + y > 1) x = 1 - x, y = 1 - y;
    return a + x * (b - a) + y * (c - a);
}

Eigen::Vector3d random_unit(std::mt19937& rng) {
    std::normal_distribution<double> n(0, 1);
    return Eigen::Vector3d(n(rng), n(rng), n(rng)).normalized();
}

// --- primitives -------------------------------------------------------------------------------

TEST(Obstacles, PlaneDistanceAndBounds) {
    PlaneObstacle plane("floor", v3(0, 0.1, 0), v3(0, 2, 0));
    EXPECT_NEAR(plane.distance(v3(0.3, 0.5, -7)), 0.4, kEps);
    EXPECT_NEAR(plane.distance(v3(5, -0.2, 1)), -0.3, kEps);
    EXPECT_NEAR(plane.distance(v3(1, 0.1, 1)), 0, kEps);
    EXPECT_TRUE(plane.normal(v3(1, 2, 3)).isApprox(v3(0, 1, 0)));
    EXPECT_EQ(plane.bounds().max.y(), Real(0.1));
    EXPECT_TRUE(std::isinf(plane.bounds().max.x()));
    EXPECT_TRUE(std::isinf(plane.bounds().min.y()));

    PlaneObstacle tilted("ramp", v3(0, 0, 0), v3(1, 1, 0));
    EXPECT_NEAR(tilted.distance(v3(1, 1, 5)), std::sqrt(2.0), kEps);
    EXPECT_TRUE(std::isinf(tilted.bounds().max.y()));
    EXPECT_THROW(PlaneObstacle("bad", v3(0, 0, 0), v3(0, 0, 0)), ConfigError);
}

TEST(Obstacles, BoxDistance) {
    BoxObstacle box("b", v3(0, 0, 0), v3(1, 2, 3));
    EXPECT_NEAR(box.distance(v3(0.5, 1, 1.5)), -0.5, kEps);  // centre: nearest face x
    EXPECT_NEAR(box.distance(v3(0.9, 1, 1.5)), -0.1, kEps);  // inside near +x
    EXPECT_NEAR(box.distance(v3(1.5, 1, 1.5)), 0.5, kEps);   // outside a face
    EXPECT_NEAR(box.distance(v3(1.3, 2.4, 1)), 0.5, kEps);   // outside an edge (3-4-5)
    EXPECT_NEAR(box.distance(v3(-1, -2, -2)), 3, kEps);      // outside a corner (1-2-2)
    EXPECT_NEAR(box.distance(v3(1, 1, 1)), 0, kEps);         // on a face
    EXPECT_NEAR(box.distance(v3(1, 2, 3)), 0, kEps);         // on a corner
    EXPECT_TRUE(box.normal(v3(0.9, 1, 1.5)).isApprox(v3(1, 0, 0)));
    EXPECT_TRUE(box.normal(v3(-1, -2, -2)).isApprox(v3(-1, -2, -2) / 3));
    EXPECT_TRUE(box.bounds().min.isApprox(v3(0, 0, 0)) && box.bounds().max.isApprox(v3(1, 2, 3)));
    EXPECT_THROW(BoxObstacle("bad", v3(0, 0, 0), v3(1, 0, 1)), ConfigError);
}

TEST(Obstacles, BoxContainerKeepsTankFreeAndWallsSolid) {
    BoxContainerObstacle tank("tank", v3(0, 0, 0), v3(1, 1, 1), 0.02, false);
    EXPECT_NEAR(tank.distance(v3(0.5, 0.5, 0.5)), 0.5, kEps);
    EXPECT_NEAR(tank.distance(v3(0.5, 0.1, 0.5)), 0.1, kEps);      // above the floor
    EXPECT_NEAR(tank.distance(v3(0.5, 0.99, 0.5)), 0.01, kEps);    // below the lid
    EXPECT_NEAR(tank.distance(v3(-0.01, 0.5, 0.5)), -0.01, kEps);  // in the wall
    EXPECT_NEAR(tank.distance(v3(0.5, -0.5, 0.5)), -0.5, kEps);    // far beyond: still solid
    EXPECT_NEAR(tank.distance(v3(2, 2, 0.5)), -std::sqrt(2.0), kEps);
    EXPECT_NEAR(tank.distance(v3(0.5, 1.5, 0.5)), -0.5, kEps);            // above the lid
    EXPECT_TRUE(tank.normal(v3(0.5, 0.1, 0.5)).isApprox(v3(0, 1, 0)));    // floor pushes up
    EXPECT_TRUE(tank.normal(v3(-0.01, 0.5, 0.5)).isApprox(v3(1, 0, 0)));  // wall pushes in
    EXPECT_TRUE(tank.normal(v3(2, 2, 0.5)).isApprox(v3(-1, -1, 0).normalized()));
    EXPECT_TRUE(std::isinf(tank.bounds().max.x()));
    EXPECT_TRUE(tank.wall_bounds().min.isApprox(v3(-0.02, -0.02, -0.02)));

    std::mt19937 rng(1);
    std::uniform_real_distribution<double> u(-0.5, 1.5);
    for (int i = 0; i < 2000; ++i) {
        const Vec3 p = v3(u(rng), u(rng), u(rng));
        const bool in_tank = (p.array() > 0).all() && (p.array() < 1).all();
        EXPECT_EQ(tank.distance(p) > 0, in_tank) << p.transpose();
    }

    BoxContainerObstacle open("open", v3(0, 0, 0), v3(1, 1, 1), 0.05, true);
    EXPECT_NEAR(open.distance(v3(0.5, 0.2, 0.5)), 0.2, kEps);   // floor
    EXPECT_NEAR(open.distance(v3(0.5, 0.95, 0.5)), 0.5, kEps);  // no lid: side walls nearest
    EXPECT_NEAR(open.distance(v3(0.5, 5, 0.5)), 0.5, kEps);     // chimney above the rim
    EXPECT_NEAR(open.distance(v3(0.2, 5, 0.5)), 0.2, kEps);
    EXPECT_NEAR(open.distance(v3(-0.1, 5, 0.5)), -0.1, kEps);
    EXPECT_NEAR(open.distance(v3(0.5, -0.3, 0.5)), -0.3, kEps);
    EXPECT_EQ(open.wall_bounds().max.y(), Real(1));
    // The drawn walls: solid only within the wall thickness, cut at the rim.
    EXPECT_NEAR(open.wall_distance(v3(-0.02, 0.5, 0.5)), -0.02, kEps);  // mid-wall
    EXPECT_NEAR(open.wall_distance(v3(-0.3, 0.5, 0.5)), 0.25, kEps);    // outside the tank
    EXPECT_NEAR(open.wall_distance(v3(0.5, 0.5, 0.5)), 0.5, kEps);      // inside the tank
    EXPECT_NEAR(open.wall_distance(v3(-0.02, 1.5, 0.5)), 0.5, kEps);    // above the rim
}

TEST(Obstacles, SphereCylinderCapsule) {
    SphereObstacle s("s", v3(1, 2, 3), 0.5);
    EXPECT_NEAR(s.distance(v3(1, 2, 3)), -0.5, kEps);
    EXPECT_NEAR(s.distance(v3(1, 2, 4)), 0.5, kEps);
    EXPECT_NEAR(s.distance(v3(1.5, 2, 3)), 0, kEps);
    EXPECT_NEAR(s.distance(v3(1, 1.8, 3)), -0.3, kEps);
    EXPECT_TRUE(s.normal(v3(1, 1.8, 3)).isApprox(v3(0, -1, 0)));

    // Axis from (0,0,0) to (0,2,0), radius 0.5.
    CylinderObstacle c("c", v3(0, 0, 0), v3(0, 2, 0), 0.5);
    EXPECT_NEAR(c.distance(v3(0, 1, 0)), -0.5, kEps);      // centre: radial wins
    EXPECT_NEAR(c.distance(v3(0, 1.9, 0.1)), -0.1, kEps);  // near the top cap
    EXPECT_NEAR(c.distance(v3(0.3, 1, 0.4)), 0, kEps);     // on the side
    EXPECT_NEAR(c.distance(v3(0, 1, 1.5)), 1, kEps);       // outside the side
    EXPECT_NEAR(c.distance(v3(0.2, -0.7, 0)), 0.7, kEps);  // below the bottom cap
    EXPECT_NEAR(c.distance(v3(0, 2.3, 0.9)), 0.5, kEps);   // outside the rim (3-4-5)
    EXPECT_TRUE(c.normal(v3(0, 2.3, 0.9)).isApprox(v3(0, 0.6, 0.8)));
    EXPECT_TRUE(c.normal(v3(0, 0.1, 0.05)).isApprox(v3(0, -1, 0)));
    EXPECT_TRUE(c.bounds().min.isApprox(v3(-0.5, 0, -0.5)));
    EXPECT_TRUE(c.bounds().max.isApprox(v3(0.5, 2, 0.5)));
    // A tilted cylinder agrees with the same cylinder built along y, rotated.
    const Eigen::Matrix<Real, 3, 3> rot =
        Eigen::AngleAxis<Real>(Real(0.7), v3(1, 2, 3).normalized()).toRotationMatrix();
    CylinderObstacle tilted("t", rot * v3(0, 0, 0), rot * v3(0, 2, 0), 0.5);
    std::mt19937 rng(2);
    std::uniform_real_distribution<double> u(-2, 3);
    for (int i = 0; i < 500; ++i) {
        const Vec3 p = v3(u(rng), u(rng), u(rng));
        EXPECT_NEAR(tilted.distance(rot * p), c.distance(p), kDouble ? 1e-9 : 1e-4);
    }

    CapsuleObstacle k("k", v3(0, 0, 0), v3(2, 0, 0), 0.25);
    EXPECT_NEAR(k.distance(v3(1, 0, 0)), -0.25, kEps);
    EXPECT_NEAR(k.distance(v3(1, 1, 0)), 0.75, kEps);
    EXPECT_NEAR(k.distance(v3(-1, 0, 0)), 0.75, kEps);  // beyond the end: spherical cap
    EXPECT_NEAR(k.distance(v3(2.25, 0, 0)), 0, kEps);
    EXPECT_TRUE(k.normal(v3(3, 0, 0)).isApprox(v3(1, 0, 0)));
    EXPECT_TRUE(k.bounds().max.isApprox(v3(2.25, 0.25, 0.25)));
}

// Every primitive's normal is unit length and matches central differences of distance()
// wherever the distance is differentiable (away from the medial axis).
TEST(Obstacles, NormalsAreUnitGradients) {
    std::vector<std::unique_ptr<Obstacle>> obs;
    obs.push_back(std::make_unique<PlaneObstacle>("p", v3(0, 0.2, 0), v3(0.3, 1, -0.2)));
    obs.push_back(std::make_unique<BoxObstacle>("b", v3(0.1, 0.2, 0.3), v3(0.7, 0.9, 0.6)));
    obs.push_back(std::make_unique<BoxContainerObstacle>("t", v3(0.1, 0.1, 0.1), v3(0.9, 0.9, 0.9),
                                                         0.02, true));
    obs.push_back(std::make_unique<SphereObstacle>("s", v3(0.5, 0.5, 0.5), 0.3));
    obs.push_back(
        std::make_unique<CylinderObstacle>("c", v3(0.2, 0.1, 0.3), v3(0.7, 0.8, 0.5), 0.2));
    obs.push_back(
        std::make_unique<CapsuleObstacle>("k", v3(0.2, 0.1, 0.3), v3(0.7, 0.8, 0.5), 0.2));
    const Real h = kDouble ? Real(1e-6) : Real(1e-3);
    std::mt19937 rng(3);
    std::uniform_real_distribution<double> u(-0.3, 1.3);
    for (const auto& ob : obs) {
        int checked = 0;
        for (int i = 0; i < 3000; ++i) {
            const Vec3 p = v3(u(rng), u(rng), u(rng));
            Vec3 fd;
            for (int a = 0; a < 3; ++a) {
                Vec3 e = Vec3::Zero();
                e[a] = h;
                fd[a] = (ob->distance(p + e) - ob->distance(p - e)) / (2 * h);
            }
            const Vec3 n = ob->normal(p);
            EXPECT_NEAR(n.norm(), 1, kDouble ? 1e-12 : 1e-5) << ob->name();
            if (std::abs(fd.norm() - 1) > 1e-4) continue;  // straddles a kink
            ++checked;
            EXPECT_LT((n - fd).norm(), kDouble ? 1e-5 : 2e-2)
                << ob->name() << " at " << p.transpose() << ": " << n.transpose() << " vs "
                << fd.transpose();
            // The base-class central-difference normal agrees too.
            EXPECT_LT((ob->Obstacle::normal(p) - n).norm(), kDouble ? 1e-5 : 2e-2) << ob->name();
        }
        EXPECT_GT(checked, 2500) << ob->name();
    }
}

// --- meshes -----------------------------------------------------------------------------------

TEST(Obstacles, MeshCubeFromObjMatchesBox) {
    TempDir dir;
    write_obj(dir.path() / "cube.obj", unit_cube());
    const auto mesh = load_mesh_obstacle("cube", dir.path() / "cube.obj");
    ASSERT_EQ(mesh->triangle_count(), 12u);
    BoxObstacle box("box", v3(0, 0, 0), v3(1, 1, 1));
    EXPECT_TRUE(mesh->bounds().min.isApprox(v3(0, 0, 0)));
    EXPECT_TRUE(mesh->bounds().max.isApprox(v3(1, 1, 1)));

    std::mt19937 rng(4);
    std::uniform_real_distribution<double> u(-0.7, 1.7);
    for (int i = 0; i < 5000; ++i) {
        const Vec3 p = v3(u(rng), u(rng), u(rng));
        ASSERT_NEAR(mesh->distance(p), box.distance(p), kDouble ? 1e-12 : 1e-6) << p.transpose();
        const Real d = box.distance(p);
        if (std::abs(d) > 1e-3) {
            const Vec3 n = mesh->normal(p);
            EXPECT_NEAR(n.norm(), 1, 1e-6);
            // Inside, the box gradient jumps on its medial axis; compare only off it.
            if (d > 0) {
                EXPECT_LT((n - box.normal(p)).norm(), 1e-6) << p.transpose();
            }
        }
    }

    // Sign 1e-6 off the surface next to edges and vertices, in every direction (1e-4 when
    // Real = float: its rounding of p is already ~6e-8).
    const TriangleMesh tm = mesh->triangle_mesh();
    int tested = 0;
    for (int i = 0; i < 20000; ++i) {
        const Eigen::Vector3d s = surface_point(tm, rng);
        const Vec3 p = (s + kOffset * random_unit(rng)).cast<Real>();
        const Real ref = box.distance(p);
        if (std::abs(ref) < 1e-3 * kOffset) continue;  // (almost) tangent offset: no reliable sign
        ++tested;
        ASSERT_EQ(mesh->distance(p) < 0, ref < 0)
            << "p = " << p.transpose() << " ref " << ref << " mesh " << mesh->distance(p);
        EXPECT_NEAR(mesh->distance(p), ref, kEps);
    }
    EXPECT_GT(tested, 19000);
}

TEST(Obstacles, MeshIcosphereFromStlMatchesSphere) {
    TempDir dir;
    const double R = 0.5;
    const RawMesh ico = icosphere(4, R);  // 5120 triangles
    write_ascii_stl(dir.path() / "ball.stl", ico);
    const auto mesh = load_mesh_obstacle("ball", dir.path() / "ball.stl");
    ASSERT_EQ(mesh->triangle_count(), ico.t.size());  // STL facets welded back together
    const TriangleMesh tm = mesh->triangle_mesh();

    // The faces lie between the inscribed and circumscribed spheres: d differs from the
    // sphere's by at most the sagitta R - min_face(inradius) (plus float rounding of STL).
    double sagitta = 0;
    std::vector<Eigen::Vector3d> fn(tm.triangles.size()), fp(tm.triangles.size());
    for (std::size_t i = 0; i < tm.triangles.size(); ++i) {
        const Tri& t = tm.triangles[i];
        const Eigen::Vector3d a = tm.positions[t[0]].cast<double>(),
                              b = tm.positions[t[1]].cast<double>(),
                              c = tm.positions[t[2]].cast<double>();
        fn[i] = (b - a).cross(c - a).normalized();
        fp[i] = a;
        sagitta = std::max(sagitta, R - fn[i].dot(a));
    }
    SphereObstacle sphere("s", v3(0, 0, 0), R);
    std::mt19937 rng(5);
    std::uniform_real_distribution<double> u(-0.8, 0.8);
    for (int i = 0; i < 5000; ++i) {
        const Vec3 p = v3(u(rng), u(rng), u(rng));
        ASSERT_NEAR(mesh->distance(p), sphere.distance(p), sagitta + 1e-6) << p.transpose();
        if (sphere.distance(p) > 0.05) {
            EXPECT_LT((mesh->normal(p) - sphere.normal(p)).norm(), 0.05);
        }
    }

    // Sign 1e-6 off the mesh next to its edges and vertices. The mesh is convex, so the exact
    // reference is: inside iff below every face plane.
    int tested = 0;
    for (int i = 0; i < 20000; ++i) {
        const Eigen::Vector3d p =
            (surface_point(tm, rng) + kOffset * random_unit(rng)).cast<Real>().cast<double>();
        double ref = -std::numeric_limits<double>::infinity();
        for (std::size_t f = 0; f < fn.size(); ++f) ref = std::max(ref, fn[f].dot(p - fp[f]));
        if (std::abs(ref) < 1e-4 * kOffset) continue;
        ++tested;
        ASSERT_EQ(mesh->distance(p.cast<Real>()) < 0, ref < 0)
            << "p = " << p.transpose() << " plane distance " << ref;
    }
    EXPECT_GT(tested, 19000);
}

// A non-convex mesh (saddle vertices, concave edges on the inner ring): the pseudo-normal sign
// agrees with the exact generalized winding number; also times the query on ~10k triangles.
TEST(Obstacles, MeshTorusFromPlySignMatchesWindingNumber) {
    TempDir dir;
    const double R = 0.35, r = 0.12;
    const RawMesh tor = torus(100, 50, R, r);  // 10000 triangles
    write_ascii_ply(dir.path() / "torus.ply", tor);
    const auto mesh =
        load_mesh_obstacle("torus", dir.path() / "torus.ply", 2, v3(0.5, 0.25, 0.5));  // scaled
    ASSERT_EQ(mesh->triangle_count(), 10000u);
    EXPECT_NEAR(mesh->bounds().max.x(), 0.5 + 2 * (R + r), 1e-6);
    EXPECT_NEAR(mesh->bounds().max.y(), 0.25 + 2 * r,
                2 * r * (1 - std::cos(std::numbers::pi / 50)));
    const TriangleMesh tm = mesh->triangle_mesh();

    // Against the analytic torus (scaled by 2 about the translated centre): chord error only.
    auto torus_sdf = [&](const Eigen::Vector3d& p) {
        const Eigen::Vector3d q = (p - Eigen::Vector3d(0.5, 0.25, 0.5)) / 2;
        return 2 * (std::hypot(std::hypot(q.x(), q.z()) - R, q.y()) - r);
    };
    const double chord = 2 * (R + r) * (1 - std::cos(std::numbers::pi / 100)) +
                         2 * r * (1 - std::cos(std::numbers::pi / 50)) + 1e-6;
    std::mt19937 rng(6);
    const Aabb box = mesh->bounds().padded(0.1);
    std::uniform_real_distribution<double> ux(box.min.x(), box.max.x()),
        uy(box.min.y(), box.max.y()), uz(box.min.z(), box.max.z());
    for (int i = 0; i < 2000; ++i) {
        const Eigen::Vector3d p(ux(rng), uy(rng), uz(rng));
        const Real d = mesh->distance(p.cast<Real>());
        ASSERT_NEAR(d, torus_sdf(p), chord) << p.transpose();
        if (std::abs(d) > 1e-3) {
            EXPECT_EQ(d<0, mesh->winding_number(p.cast<Real>())> 0.5) << p.transpose();
        }
    }

    {
        int tested = 0;
        for (int i = 0; i < 3000; ++i) {
            const Eigen::Vector3d p =
                (surface_point(tm, rng) + kOffset * random_unit(rng)).cast<Real>().cast<double>();
            const double w = mesh->winding_number(p.cast<Real>());
            ASSERT_TRUE(std::abs(w) < 1e-6 || std::abs(w - 1) < 1e-6) << w;
            const Real d = mesh->distance(p.cast<Real>());
            if (std::abs(d) < 1e-4 * kOffset) continue;
            ++tested;
            ASSERT_EQ(d<0, w> 0.5) << "p = " << p.transpose() << " d " << d << " w " << w;
        }
        EXPECT_GT(tested, 2900);
    }

    // Timing (process CPU time, so a loaded machine disturbs it less): random points in the
    // padded bounds, then points near the surface.
    std::vector<Vec3> pts(200000);
    for (auto& p : pts) p = v3(ux(rng), uy(rng), uz(rng));
    double sum = 0;
    const std::clock_t t0 = std::clock();
    for (const auto& p : pts) sum += mesh->distance(p);
    const std::clock_t t1 = std::clock();
    // Points within 1 cm of the surface (the solver's typical query).
    for (auto& p : pts) {
        const Eigen::Vector3d s = surface_point(tm, rng);
        p = (s + 0.01 * random_unit(rng)).cast<Real>();
    }
    const std::clock_t t2 = std::clock();
    for (const auto& p : pts) sum += mesh->distance(p);
    const std::clock_t t3 = std::clock();
    const double ns = 1e9 / CLOCKS_PER_SEC / double(pts.size());
    const double ns_box = double(t1 - t0) * ns, ns_near = double(t3 - t2) * ns;
    std::printf(
        "[ timing ] mesh SDF, %zu triangles: %.0f ns/query (bounds), %.0f ns/query "
        "(near surface)  [checksum %.15g]\n",
        mesh->triangle_count(), ns_box, ns_near, sum);
}

/// Squared distance from p to triangle abc, written independently of the library's routine:
/// the projection when it falls inside, else the nearest of the three edges.
double brute_tri_dist2(const Eigen::Vector3d& p, const Eigen::Vector3d& a, const Eigen::Vector3d& b,
                       const Eigen::Vector3d& c) {
    auto seg = [&](const Eigen::Vector3d& x, const Eigen::Vector3d& y) {
        const Eigen::Vector3d d = y - x;
        const double t = std::clamp((p - x).dot(d) / d.squaredNorm(), 0.0, 1.0);
        return (p - x - t * d).squaredNorm();
    };
    double best = std::min({seg(a, b), seg(b, c), seg(c, a)});
    const Eigen::Vector3d n = (b - a).cross(c - a).normalized();
    const Eigen::Vector3d q = p - n.dot(p - a) * n;
    auto side = [&](const Eigen::Vector3d& x, const Eigen::Vector3d& y) {
        return (y - x).cross(q - x).dot(n);
    };
    if (side(a, b) >= 0 && side(b, c) >= 0 && side(c, a) >= 0)
        best = std::min(best, (p - q).squaredNorm());
    return best;
}

// The BVH query returns exactly the brute-force minimum over all triangles.
TEST(Obstacles, MeshDistanceEqualsBruteForce) {
    const RawMesh tor = torus(40, 20, 0.35, 0.12);
    MeshObstacle mesh("torus", tor.v, tor.t, "torus");
    std::mt19937 rng(8);
    std::uniform_real_distribution<double> u(-0.6, 0.6);
    for (int i = 0; i < 2000; ++i) {
        const Eigen::Vector3d p(u(rng), 0.4 * u(rng), u(rng));
        double best = std::numeric_limits<double>::infinity();
        for (const Tri& t : tor.t)
            best = std::min(best, brute_tri_dist2(p, tor.v[t[0]], tor.v[t[1]], tor.v[t[2]]));
        ASSERT_NEAR(std::abs(mesh.distance(p.cast<Real>())), std::sqrt(best),
                    kDouble ? 1e-12 : 1e-6)
            << p.transpose();
    }
}

TEST(Obstacles, MeshLoadingErrorsNameTheFile) {
    TempDir dir;
    const fs::path missing = dir.path() / "no_such_mesh.obj";
    try {
        load_mesh_obstacle("m", missing);
        FAIL() << "expected IoError";
    } catch (const IoError& e) {
        EXPECT_NE(std::string(e.what()).find("no_such_mesh.obj"), std::string::npos) << e.what();
    }

    RawMesh open = unit_cube();
    open.t.pop_back();  // a hole
    write_obj(dir.path() / "open.obj", open);
    try {
        load_mesh_obstacle("m", dir.path() / "open.obj");
        FAIL() << "expected IoError";
    } catch (const IoError& e) {
        EXPECT_NE(std::string(e.what()).find("open.obj"), std::string::npos) << e.what();
        EXPECT_NE(std::string(e.what()).find("not closed"), std::string::npos) << e.what();
    }

    RawMesh points = unit_cube();
    points.t.clear();
    write_obj(dir.path() / "points.obj", points);
    try {
        load_mesh_obstacle("m", dir.path() / "points.obj");
        FAIL() << "expected IoError";
    } catch (const IoError& e) {
        EXPECT_NE(std::string(e.what()).find("points.obj"), std::string::npos) << e.what();
    }

    {
        std::ofstream f(dir.path() / "garbage.stl");
        f << "this is not a mesh\n";
    }
    EXPECT_THROW(load_mesh_obstacle("m", dir.path() / "garbage.stl"), IoError);

    // Inside-out meshes are flipped, not rejected.
    RawMesh inverted = unit_cube();
    for (auto& t : inverted.t) std::swap(t[1], t[2]);
    MeshObstacle flipped("f", inverted.v, inverted.t, "inverted");
    EXPECT_NEAR(flipped.distance(v3(0.5, 0.5, 0.5)), -0.5, kEps);
    EXPECT_NEAR(flipped.distance(v3(2, 0.5, 0.5)), 1, kEps);
}

// --- scene reading ----------------------------------------------------------------------------

std::unique_ptr<Obstacle> read_one(const std::string& text, const fs::path& dir = ".") {
    const Json j = Json::parse(text);
    JsonReader r(j, "scene.json", "/obstacles/0");
    return read_obstacle(r, dir);
}

/// Expects read_one(text) to throw ConfigError whose message names `/obstacles/0/<key>`.
void expect_config_error(const std::string& text, const std::string& key) {
    try {
        read_one(text);
        ADD_FAILURE() << "expected ConfigError for " << text;
    } catch (const ConfigError& e) {
        EXPECT_NE(std::string(e.what()).find("/obstacles/0/" + key), std::string::npos) << e.what();
    }
}

TEST(Obstacles, ReadEveryType) {
    TempDir dir;
    fs::create_directories(dir.path() / "assets");
    write_obj(dir.path() / "assets" / "cube.obj", unit_cube());

    auto s = read_one(R"({"type": "sphere", "name": "ball", "center": [1, 2, 3], "radius": 0.5,
                         "boundary": "no_slip", "restitution": 0.5, "friction": 0.1})");
    EXPECT_EQ(s->name(), "ball");
    EXPECT_STREQ(s->type(), "sphere");
    EXPECT_NEAR(s->distance(v3(1, 2, 4)), 0.5, kEps);
    EXPECT_EQ(s->boundary, BoundaryCondition::no_slip);
    EXPECT_NEAR(s->contact.restitution, 0.5, kEps);
    EXPECT_NEAR(s->contact.friction, 0.1, kEps);

    auto p = read_one(R"({"type": "plane", "point": [0, 0.1, 0]})");
    EXPECT_EQ(p->name(), "plane");
    EXPECT_NEAR(p->distance(v3(0, 1, 0)), 0.9, kEps);
    EXPECT_EQ(p->boundary, BoundaryCondition::free_slip);
    EXPECT_NEAR(p->contact.restitution, ContactParams{}.restitution, kEps);

    auto b = read_one(R"({"type": "box", "min": [0, 0, 0], "max": [1, 1, 1]})");
    EXPECT_NEAR(b->distance(v3(2, 0.5, 0.5)), 1, kEps);
    auto t = read_one(
        R"({"type": "box_container", "min": [0, 0, 0], "max": [1, 1, 1], "wall": 0.05,
            "open_top": true})");
    EXPECT_NEAR(t->distance(v3(0.5, 3, 0.5)), 0.5, kEps);
    EXPECT_NEAR(dynamic_cast<BoxContainerObstacle&>(*t).wall(), 0.05, kEps);
    auto c = read_one(R"({"type": "cylinder", "start": [0, 0, 0], "end": [0, 2, 0], "radius": 1})");
    EXPECT_NEAR(c->distance(v3(0, 3, 0)), 1, kEps);
    auto k = read_one(R"({"type": "capsule", "start": [0, 0, 0], "end": [0, 2, 0], "radius": 1})");
    EXPECT_NEAR(k->distance(v3(0, 4, 0)), 1, kEps);
    auto m = read_one(R"({"type": "mesh", "file": "assets/cube.obj", "scale": 2,
                          "translate": [1, 0, 0]})",
                      dir.path());
    EXPECT_STREQ(m->type(), "mesh");
    EXPECT_NEAR(m->distance(v3(2, 1, 1)), -1, 1e-6);
    EXPECT_NEAR(m->distance(v3(0, 1, 1)), 1, 1e-6);

    // A missing mesh file is an I/O error naming the resolved path.
    try {
        read_one(R"({"type": "mesh", "file": "assets/none.stl"})", dir.path());
        FAIL() << "expected IoError";
    } catch (const IoError& e) {
        EXPECT_NE(std::string(e.what()).find("none.stl"), std::string::npos) << e.what();
    }
}

TEST(Obstacles, ReadRejectsBadBlocksNamingThePath) {
    expect_config_error(R"({"type": "sphere", "center": [0, 0, 0], "radius": 1, "colour": 1})",
                        "colour");
    expect_config_error(R"({"type": "sphere", "center": [0, 0, 0], "radius": "big"})", "radius");
    expect_config_error(R"({"type": "sphere", "center": [0, 0], "radius": 1})", "center");
    expect_config_error(R"({"type": "sphere", "center": [0, 0, 0], "radius": -1})", "radius");
    expect_config_error(R"({"type": "sphere", "center": [0, 0, 0]})", "radius");  // required
    expect_config_error(R"({"type": "teapot"})", "type");
    expect_config_error(R"({"radius": 1})", "type");
    expect_config_error(R"({"type": 3})", "type");
    expect_config_error(R"({"type": "box", "min": [0, 0, 0], "max": [1, 0, 1]})", "max");
    expect_config_error(R"({"type": "plane", "normal": [0, 0, 0]})", "normal");
    expect_config_error(R"({"type": "cylinder", "start": [0, 1, 0], "end": [0, 1, 0],
                            "radius": 1})",
                        "end");
    expect_config_error(R"({"type": "plane", "boundary": "sticky"})", "boundary");
    expect_config_error(R"({"type": "plane", "restitution": 1.5})", "restitution");
    expect_config_error(R"({"type": "box_container", "min": [0, 0, 0], "max": [1, 1, 1],
                            "wall": 0})",
                        "wall");
    // Keys of another type are unknown here.
    expect_config_error(R"({"type": "plane", "radius": 1})", "radius");
}

TEST(Obstacles, ReadObstaclesAndObstacleSet) {
    const Json scene = Json::parse(R"({"obstacles": [
        {"type": "box_container", "name": "tank", "min": [0, 0, 0], "max": [1, 1, 1]},
        {"type": "sphere", "center": [0.5, 0.5, 0.5], "radius": 0.1},
        {"type": "sphere", "center": [0.2, 0.5, 0.5], "radius": 0.05}
    ]})");
    JsonReader root(scene, "scene.json");
    ObstacleSet set(read_obstacles(root, "."));
    root.finish();
    ASSERT_EQ(set.size(), 3u);
    EXPECT_EQ(set[0].name(), "tank");
    EXPECT_EQ(set[1].name(), "sphere_1");
    EXPECT_EQ(set[2].name(), "sphere_2");
    EXPECT_EQ(set.find("sphere_2"), 2);
    EXPECT_EQ(set.find("nope"), -1);

    EXPECT_NEAR(set.distance(v3(0.5, 0.7, 0.5)), 0.1, kEps);  // sphere_1 nearer than the lid
    const ObstacleHit hit = set.closest(v3(0.5, 0.7, 0.5));
    EXPECT_EQ(hit.index, 1);
    EXPECT_TRUE(hit.normal.isApprox(v3(0, 1, 0)));
    const ObstacleHit wall = set.closest(v3(0.5, 0.5, 0.97));
    EXPECT_EQ(wall.index, 0);
    EXPECT_NEAR(wall.distance, 0.03, kEps);
    EXPECT_TRUE(wall.normal.isApprox(v3(0, 0, -1)));
    // Outside the tank everything is solid, even far from every other obstacle's bounds.
    EXPECT_NEAR(set.distance(v3(3, 0.5, 0.5)), -2, kEps);
    EXPECT_EQ(set.closest(v3(3, 0.5, 0.5)).index, 0);
    // Agrees with the brute-force minimum.
    std::mt19937 rng(7);
    std::uniform_real_distribution<double> u(-0.5, 1.5);
    for (int i = 0; i < 1000; ++i) {
        const Vec3 p = v3(u(rng), u(rng), u(rng));
        Real best = std::numeric_limits<Real>::infinity();
        for (std::size_t j = 0; j < set.size(); ++j) best = std::min(best, set[j].distance(p));
        EXPECT_EQ(set.distance(p), best);
        EXPECT_EQ(set.closest(p).distance, best);
    }
    EXPECT_EQ(ObstacleSet().closest(v3(0, 0, 0)).index, -1);
    EXPECT_TRUE(std::isinf(ObstacleSet().distance(v3(0, 0, 0))));

    // Absent key: no obstacles.
    const Json empty = Json::parse("{}");
    JsonReader er(empty, "scene.json");
    EXPECT_TRUE(read_obstacles(er, ".").empty());

    const Json dup = Json::parse(R"({"obstacles": [
        {"type": "plane", "name": "floor"}, {"type": "plane", "name": "floor"}]})");
    JsonReader dr(dup, "scene.json");
    try {
        read_obstacles(dr, ".");
        FAIL() << "expected ConfigError";
    } catch (const ConfigError& e) {
        EXPECT_NE(std::string(e.what()).find("/obstacles/1/name"), std::string::npos) << e.what();
        EXPECT_NE(std::string(e.what()).find("floor"), std::string::npos) << e.what();
    }
}

}  // namespace
}  // namespace tide
