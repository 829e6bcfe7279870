#include "core/ply.h"

#include <cmath>
#include <cstring>
#include <fstream>
#include <map>
#include <sstream>

#include "core/error.h"
#include "core/files.h"

namespace tide {
namespace {

static_assert(sizeof(float) == 4 && sizeof(double) == 8);

/// A PLY value type, resolved once from its name in the header (not once per value).
struct ValueType {
    enum Kind : std::uint8_t { none, i8, u8, i16, u16, i32, u32, f32, f64 } kind = none;
    int size = 0;  ///< bytes in binary files
};

/// The type of a PLY type name; kind none for a name PLY does not define.
ValueType value_type(const std::string& name) {
    static const std::map<std::string, ValueType> types = {
        {"char", {ValueType::i8, 1}},    {"int8", {ValueType::i8, 1}},
        {"uchar", {ValueType::u8, 1}},   {"uint8", {ValueType::u8, 1}},
        {"short", {ValueType::i16, 2}},  {"int16", {ValueType::i16, 2}},
        {"ushort", {ValueType::u16, 2}}, {"uint16", {ValueType::u16, 2}},
        {"int", {ValueType::i32, 4}},    {"int32", {ValueType::i32, 4}},
        {"uint", {ValueType::u32, 4}},   {"uint32", {ValueType::u32, 4}},
        {"float", {ValueType::f32, 4}},  {"float32", {ValueType::f32, 4}},
        {"double", {ValueType::f64, 8}}, {"float64", {ValueType::f64, 8}}};
    auto it = types.find(name);
    return it == types.end() ? ValueType{} : it->second;
}

/// One property of a PLY element, as read: scalar values or, for list properties, lists.
struct PlyProperty {
    std::string name;
    ValueType type;        ///< value type
    ValueType count_type;  ///< kind none unless a list property
    std::vector<double> values;
    std::vector<std::vector<std::int64_t>> lists;
    bool is_list() const { return count_type.kind != ValueType::none; }
};

struct PlyElement {
    std::string name;
    std::size_t count = 0;
    std::vector<PlyProperty> properties;
    const PlyProperty* find(const std::string& n) const {
        for (const auto& p : properties)
            if (p.name == n) return &p;
        return nullptr;
    }
};

struct PlyFile {
    std::vector<PlyElement> elements;
    PlyComments comments;
    const PlyElement* find(const std::string& n) const {
        for (const auto& e : elements)
            if (e.name == n) return &e;
        return nullptr;
    }
};

double decode(ValueType t, const char* p) {
    auto get = [p](auto v) {
        std::memcpy(&v, p, sizeof v);
        return double(v);
    };
    switch (t.kind) {
        case ValueType::i8:
            return get(std::int8_t{});
        case ValueType::u8:
            return get(std::uint8_t{});
        case ValueType::i16:
            return get(std::int16_t{});
        case ValueType::u16:
            return get(std::uint16_t{});
        case ValueType::i32:
            return get(std::int32_t{});
        case ValueType::u32:
            return get(std::uint32_t{});
        case ValueType::f32:
            return get(float{});
        default:
            return get(double{});
    }
}

PlyFile read_ply(const std::filesystem::path& path) {
    std::ifstream in(path, std::ios::binary);
    if (!in) throw IoError(path.string() + ": cannot open for reading");
    auto fail = [&](const std::string& why) -> IoError {
        return IoError(path.string() + ": not a valid PLY file: " + why);
    };
    std::string line;
    if (!std::getline(in, line) || line.substr(0, 3) != "ply") throw fail("missing 'ply' magic");
    PlyFile ply;
    std::string format;
    while (std::getline(in, line)) {
        if (!line.empty() && line.back() == '\r') line.pop_back();
        std::istringstream s(line);
        std::string word;
        s >> word;
        if (word == "format") {
            s >> format;
        } else if (word == "comment") {
            std::string key, value;
            s >> key;
            std::getline(s >> std::ws, value);
            ply.comments.entries.emplace_back(key, value);
        } else if (word == "element") {
            PlyElement e;
            s >> e.name >> e.count;
            if (!s) throw fail("bad element line '" + line + "'");
            ply.elements.push_back(e);
        } else if (word == "property") {
            if (ply.elements.empty()) throw fail("property before any element");
            PlyProperty p;
            std::string t, count_type, type;
            s >> t;
            if (t == "list")
                s >> count_type >> type >> p.name;
            else {
                type = t;
                s >> p.name;
            }
            p.type = value_type(type);
            if (t == "list") p.count_type = value_type(count_type);
            if (!s || !p.type.size || (t == "list" && !p.count_type.size))
                throw fail("bad property line '" + line + "'");
            ply.elements.back().properties.push_back(p);
        } else if (word == "end_header") {
            break;
        } else if (!word.empty() && word != "obj_info") {
            throw fail("unknown header line '" + line + "'");
        }
    }
    if (format != "binary_little_endian" && format != "ascii")
        throw fail("unsupported format '" + format + "' (binary_little_endian or ascii)");
    const bool binary = format == "binary_little_endian";
    const auto file_size = std::filesystem::file_size(path);
    // Bytes left to read: no count may promise more data than that (a corrupt or hostile
    // header must not make the reader allocate gigabytes before it finds the file short).
    auto remaining = [&]() -> std::uintmax_t {
        const auto at = in.tellg();
        return at < 0 ? 0 : file_size - std::uintmax_t(at);
    };
    // Every value takes at least its type's size in binary, one character in ASCII.
    auto min_size = [&](ValueType type) { return binary ? type.size : 1; };
    // Values stored as integers (list lengths and entries): checked before the cast.
    auto integer = [&](double v, const std::string& what) {
        if (!(std::abs(v) < 9.2e18)) throw fail(what + " " + std::to_string(v) + " out of range");
        return std::int64_t(v);
    };

    for (auto& e : ply.elements) {
        // An element without properties stores nothing, whatever count it claims.
        if (e.properties.empty()) continue;
        std::uintmax_t min_record = 0;
        for (auto& p : e.properties) min_record += min_size(p.is_list() ? p.count_type : p.type);
        if (min_record > 0 && e.count > remaining() / min_record)
            throw fail("element " + e.name + " claims " + std::to_string(e.count) +
                       " records, more than the file holds");
        for (auto& p : e.properties) {
            if (!p.is_list())
                p.values.resize(e.count);
            else
                p.lists.resize(e.count);
        }
        // Fast path: a fixed-size binary record.
        std::size_t record = 0;
        bool fixed = binary;
        for (auto& p : e.properties) {
            fixed = fixed && !p.is_list();
            record += p.type.size;
        }
        if (fixed) {
            std::vector<char> buf(record * e.count);
            in.read(buf.data(), std::streamsize(buf.size()));
            if (std::size_t(in.gcount()) != buf.size()) throw fail("truncated " + e.name + " data");
            for (std::size_t i = 0; i < e.count; ++i) {
                const char* p = buf.data() + i * record;
                for (auto& prop : e.properties) {
                    prop.values[i] = decode(prop.type, p);
                    p += prop.type.size;
                }
            }
            continue;
        }
        for (std::size_t i = 0; i < e.count; ++i) {
            for (auto& prop : e.properties) {
                auto next = [&](ValueType t) {
                    if (!binary) {
                        double v;
                        if (!(in >> v)) throw fail("truncated " + e.name + " data");
                        return v;
                    }
                    char b[8];
                    in.read(b, t.size);
                    if (!in) throw fail("truncated " + e.name + " data");
                    return decode(t, b);
                };
                if (!prop.is_list()) {
                    prop.values[i] = next(prop.type);
                } else {
                    const auto n = integer(next(prop.count_type), "list length");
                    if (n < 0 || n > 1 << 20 ||
                        std::uintmax_t(n) > remaining() / min_size(prop.type))
                        throw fail("bad list length " + std::to_string(n));
                    auto& list = prop.lists[i];
                    list.resize(std::size_t(n));
                    for (auto& v : list) v = integer(next(prop.type), "list entry");
                }
            }
        }
    }
    return ply;
}

void write_header_start(std::ostream& out, const std::string& what, const PlyComments& comments) {
    out << "ply\nformat binary_little_endian 1.0\ncomment tide " << what << "\n";
    for (const auto& [k, v] : comments.entries) out << "comment " << k << " " << v << "\n";
}

template <class T>
void put(std::string& buf, T v) {
    char b[sizeof(T)];
    std::memcpy(b, &v, sizeof(T));
    buf.append(b, sizeof(T));
}

}  // namespace

std::string PlyComments::get(const std::string& key, const std::string& fallback) const {
    for (const auto& [k, v] : entries)
        if (k == key) return v;
    return fallback;
}

void write_particles_ply(const std::filesystem::path& path, const ParticleSet& particles,
                         const PlyComments& comments) {
    const std::size_t n = particles.size();
    std::string body;
    std::size_t record = 4 * (3 + particles.scalars().size() + 3 * particles.vectors().size());
    body.reserve(record * n);
    for (std::size_t i = 0; i < n; ++i) {
        for (int a = 0; a < 3; ++a) put(body, float(particles.position[i][a]));
        for (const auto& [name, v] : particles.vectors())
            for (int a = 0; a < 3; ++a) put(body, float(v[i][a]));
        for (const auto& [name, v] : particles.scalars()) put(body, float(v[i]));
    }
    write_file_atomic(path, [&](std::ostream& out) {
        write_header_start(out, "particles", comments);
        out << "element vertex " << n << "\n";
        out << "property float x\nproperty float y\nproperty float z\n";
        for (const auto& [name, v] : particles.vectors())
            for (const char* axis : {"x", "y", "z"})
                out << "property float " << name << axis << "\n";
        for (const auto& [name, v] : particles.scalars()) out << "property float " << name << "\n";
        out << "end_header\n";
        out.write(body.data(), std::streamsize(body.size()));
    });
}

ParticleSet read_particles_ply(const std::filesystem::path& path, PlyComments* comments) {
    PlyFile ply = read_ply(path);
    const PlyElement* v = ply.find("vertex");
    if (!v) throw IoError(path.string() + ": PLY has no vertex element");
    const PlyProperty *x = v->find("x"), *y = v->find("y"), *z = v->find("z");
    if (!x || !y || !z) throw IoError(path.string() + ": PLY vertices lack x, y or z");
    ParticleSet set;
    set.resize(v->count);
    for (std::size_t i = 0; i < v->count; ++i)
        set.position[i] = Vec3(Real(x->values[i]), Real(y->values[i]), Real(z->values[i]));
    const auto& props = v->properties;
    for (std::size_t k = 0; k < props.size(); ++k) {
        const std::string& name = props[k].name;
        if (name == "x" || name == "y" || name == "z" || props[k].is_list()) continue;
        std::string stem = name.substr(0, name.size() - 1);
        if (k + 2 < props.size() && name.back() == 'x' && props[k + 1].name == stem + "y" &&
            props[k + 2].name == stem + "z") {
            auto& vec = set.add_vector(stem);
            for (std::size_t i = 0; i < v->count; ++i)
                vec[i] = Vec3(Real(props[k].values[i]), Real(props[k + 1].values[i]),
                              Real(props[k + 2].values[i]));
            k += 2;
            continue;
        }
        auto& s = set.add_scalar(name);
        for (std::size_t i = 0; i < v->count; ++i) s[i] = Real(props[k].values[i]);
    }
    if (comments) *comments = ply.comments;
    return set;
}

void write_mesh_ply(const std::filesystem::path& path, const TriangleMesh& mesh) {
    const bool normals = mesh.normals.size() == mesh.positions.size() && !mesh.positions.empty();
    const bool velocities =
        mesh.velocities.size() == mesh.positions.size() && !mesh.positions.empty();
    std::string body;
    body.reserve(mesh.positions.size() * (12 + (normals ? 12 : 0) + (velocities ? 12 : 0)) +
                 mesh.triangles.size() * 13);
    for (std::size_t i = 0; i < mesh.positions.size(); ++i) {
        for (int a = 0; a < 3; ++a) put(body, mesh.positions[i][a]);
        if (normals)
            for (int a = 0; a < 3; ++a) put(body, mesh.normals[i][a]);
        if (velocities)
            for (int a = 0; a < 3; ++a) put(body, mesh.velocities[i][a]);
    }
    for (const auto& t : mesh.triangles) {
        put(body, std::uint8_t(3));
        for (int a = 0; a < 3; ++a) put(body, std::int32_t(t[a]));
    }
    write_file_atomic(path, [&](std::ostream& out) {
        write_header_start(out, "mesh", {});
        out << "element vertex " << mesh.positions.size() << "\n";
        out << "property float x\nproperty float y\nproperty float z\n";
        if (normals) out << "property float nx\nproperty float ny\nproperty float nz\n";
        if (velocities) out << "property float vx\nproperty float vy\nproperty float vz\n";
        out << "element face " << mesh.triangles.size() << "\n";
        out << "property list uchar int vertex_indices\nend_header\n";
        out.write(body.data(), std::streamsize(body.size()));
    });
}

TriangleMesh read_mesh_ply(const std::filesystem::path& path) {
    PlyFile ply = read_ply(path);
    const PlyElement* v = ply.find("vertex");
    if (!v) throw IoError(path.string() + ": PLY has no vertex element");
    const PlyProperty *x = v->find("x"), *y = v->find("y"), *z = v->find("z");
    if (!x || !y || !z) throw IoError(path.string() + ": PLY vertices lack x, y or z");
    TriangleMesh mesh;
    mesh.positions.resize(v->count);
    for (std::size_t i = 0; i < v->count; ++i)
        mesh.positions[i] = Vec3f(float(x->values[i]), float(y->values[i]), float(z->values[i]));
    auto triple = [&](const char* name, std::vector<Vec3f>& out) {
        const std::string n(name);
        const PlyProperty *a = v->find(n + "x"), *b = v->find(n + "y"), *c = v->find(n + "z");
        if (!a || !b || !c) return;
        out.resize(v->count);
        for (std::size_t i = 0; i < v->count; ++i)
            out[i] = Vec3f(float(a->values[i]), float(b->values[i]), float(c->values[i]));
    };
    triple("n", mesh.normals);
    triple("v", mesh.velocities);
    if (const PlyElement* f = ply.find("face")) {
        const PlyProperty* idx = f->find("vertex_indices");
        if (!idx) idx = f->find("vertex_index");
        if (!idx || !idx->is_list())
            throw IoError(path.string() + ": PLY faces lack a vertex_indices list");
        // Checked before the cast: an index beyond int32 would be undefined behaviour.
        auto vertex = [&](auto x) {
            if (!(x >= 0 && double(x) < double(v->count)))
                throw IoError(path.string() + ": face index " + std::to_string(x) +
                              " out of range");
            return std::int32_t(x);
        };
        for (const auto& poly : idx->lists) {
            for (std::size_t k = 2; k < poly.size(); ++k) {
                const Tri t(vertex(poly[0]), vertex(poly[k - 1]), vertex(poly[k]));
                mesh.triangles.push_back(t);
            }
        }
    }
    return mesh;
}

}  // namespace tide
