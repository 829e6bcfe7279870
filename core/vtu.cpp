#include "core/vtu.h"

#include <cstdint>
#include <cstring>
#include <regex>
#include <sstream>

#include "core/base64.h"
#include "core/files.h"

namespace tide {
namespace {

/// One inline binary DataArray: a UInt32 byte count, then the Float32 values, base64-encoded
/// together (VTK's "binary" format without compression).
std::string encode_floats(const std::vector<float>& values) {
    const std::uint32_t bytes = std::uint32_t(values.size() * sizeof(float));
    std::string raw(sizeof bytes + bytes, '\0');
    std::memcpy(raw.data(), &bytes, sizeof bytes);
    if (bytes) std::memcpy(raw.data() + sizeof bytes, values.data(), bytes);
    return base64_encode(raw);
}

std::string data_array(const std::string& name, int components, const std::vector<float>& v) {
    return "        <DataArray type=\"Float32\" Name=\"" + name + "\" NumberOfComponents=\"" +
           std::to_string(components) + "\" format=\"binary\">" + encode_floats(v) +
           "</DataArray>\n";
}

std::vector<float> flatten(const std::vector<Vec3>& values) {
    std::vector<float> out;
    out.reserve(values.size() * 3);
    for (const Vec3& v : values)
        for (int a = 0; a < 3; ++a) out.push_back(float(v[a]));
    return out;
}

std::string attribute(const std::string& tag, const std::string& name) {
    std::smatch m;
    const std::regex re(name + "=\"([^\"]*)\"");
    return std::regex_search(tag, m, re) ? m[1].str() : std::string();
}

/// The values of a DataArray (its opening tag and text), as doubles.
std::vector<double> decode_array(const std::string& tag, const std::string& text,
                                 const std::filesystem::path& path) {
    const std::string type = attribute(tag, "type"), format = attribute(tag, "format");
    std::vector<double> out;
    if (format == "ascii") {
        std::istringstream in(text);
        for (double v; in >> v;) out.push_back(v);
        return out;
    }
    if (format != "binary" || (type != "Float32" && type != "Float64"))
        throw IoError(path.string() + ": DataArray " + attribute(tag, "Name") + ": " + type + " " +
                      format + " is not read (Float32 or Float64, binary or ascii)");
    const std::string raw = base64_decode(text);
    std::uint32_t bytes = 0;
    if (raw.size() < sizeof bytes) throw IoError(path.string() + ": truncated DataArray");
    std::memcpy(&bytes, raw.data(), sizeof bytes);
    if (raw.size() < sizeof bytes + bytes) throw IoError(path.string() + ": truncated DataArray");
    const std::size_t width = type == "Float32" ? 4 : 8;
    for (std::size_t at = sizeof bytes; at + width <= sizeof bytes + bytes; at += width) {
        if (width == 4) {
            float f;
            std::memcpy(&f, raw.data() + at, 4);
            out.push_back(f);
        } else {
            double d;
            std::memcpy(&d, raw.data() + at, 8);
            out.push_back(d);
        }
    }
    return out;
}

/// The file's start up to its points: one piece of n points and `cells` cells.
std::string piece_start(std::size_t n, std::size_t cells) {
    return "<VTKFile type=\"UnstructuredGrid\" version=\"1.0\" byte_order=\"LittleEndian\" "
           "header_type=\"UInt32\">\n  <UnstructuredGrid>\n    <Piece NumberOfPoints=\"" +
           std::to_string(n) + "\" NumberOfCells=\"" + std::to_string(cells) +
           "\">\n      <Points>\n";
}

/// The cells (ascii connectivity, offsets and VTK cell types) and the file's end.
std::string cells_and_end(const std::string& connectivity, const std::string& offsets,
                          const std::string& types) {
    return "      <Cells>\n"
           "        <DataArray type=\"Int64\" Name=\"connectivity\" format=\"ascii\">" +
           connectivity +
           "</DataArray>\n        <DataArray type=\"Int64\" Name=\"offsets\" format=\"ascii\">" +
           offsets +
           "</DataArray>\n        <DataArray type=\"UInt8\" Name=\"types\" "
           "format=\"ascii\">" +
           types +
           "</DataArray>\n      </Cells>\n    </Piece>\n  </UnstructuredGrid>\n</VTKFile>\n";
}

}  // namespace

void write_particles_vtu(const std::filesystem::path& path, const ParticleSet& particles,
                         const std::vector<std::pair<std::string, std::string>>& comments) {
    const std::size_t n = particles.size();
    std::string xml = "<?xml version=\"1.0\"?>\n";
    for (const auto& [key, value] : comments) xml += "<!-- " + key + " " + value + " -->\n";
    xml += piece_start(n, n) + data_array("position", 3, flatten(particles.position)) +
           "      </Points>\n      <PointData>\n";
    for (const auto& [name, values] : particles.scalars())
        xml += data_array(name, 1, std::vector<float>(values.begin(), values.end()));
    for (const auto& [name, values] : particles.vectors())
        xml += data_array(name, 3, flatten(values));
    // One vertex cell per particle: connectivity i, offsets i + 1, type 1 (VTK_VERTEX).
    std::string connectivity, offsets, types;
    for (std::size_t i = 0; i < n; ++i) {
        connectivity += std::to_string(i) + " ";
        offsets += std::to_string(i + 1) + " ";
        types += "1 ";
    }
    xml += "      </PointData>\n" + cells_and_end(connectivity, offsets, types);
    write_text_atomic(path, xml);
}

void write_mesh_vtu(const std::filesystem::path& path, const TriangleMesh& mesh) {
    const std::size_t n = mesh.positions.size(), t = mesh.triangles.size();
    std::string connectivity, offsets, types;
    for (std::size_t i = 0; i < t; ++i) {
        for (int k = 0; k < 3; ++k) connectivity += std::to_string(mesh.triangles[i][k]) + " ";
        offsets += std::to_string(3 * (i + 1)) + " ";
        types += "5 ";  // VTK_TRIANGLE
    }
    std::vector<float> points;
    points.reserve(3 * n);
    for (const Vec3f& p : mesh.positions) points.insert(points.end(), {p.x(), p.y(), p.z()});
    write_text_atomic(path, "<?xml version=\"1.0\"?>\n" + piece_start(n, t) +
                                data_array("position", 3, points) + "      </Points>\n" +
                                cells_and_end(connectivity, offsets, types));
}

ParticleSet read_particles_vtu(const std::filesystem::path& path) {
    const std::string xml = read_text_file(path);
    ParticleSet out;
    const std::regex piece(R"re(<Piece[^>]*NumberOfPoints="(\d+)")re");
    std::smatch m;
    if (!std::regex_search(xml, m, piece))
        throw IoError(path.string() + ": not a VTU file (no Piece)");
    if (m[1].length() > 12) throw IoError(path.string() + ": NumberOfPoints too large");
    const std::size_t n = std::stoull(m[1].str());
    auto section = [&](const std::string& name) {
        const auto a = xml.find("<" + name + ">"), b = xml.find("</" + name + ">");
        return a == std::string::npos || b == std::string::npos ? std::string()
                                                                : xml.substr(a, b - a);
    };
    auto arrays = [&](const std::string& block, auto&& use) {
        std::size_t at = 0;
        while ((at = block.find("<DataArray", at)) != std::string::npos) {
            const auto tag_end = block.find('>', at), close = block.find("</DataArray>", at);
            if (tag_end == std::string::npos || close == std::string::npos)
                throw IoError(path.string() + ": unterminated DataArray");
            const std::string tag = block.substr(at, tag_end - at);
            use(tag, decode_array(tag, block.substr(tag_end + 1, close - tag_end - 1), path));
            at = close;
        }
    };
    auto vectors = [&](const std::vector<double>& v, const std::string& name) {
        if (v.size() != 3 * n)
            throw IoError(path.string() + ": " + name + " has " + std::to_string(v.size()) +
                          " values for " + std::to_string(n) + " points");
        std::vector<Vec3> out(n);
        for (std::size_t i = 0; i < n; ++i)
            out[i] = Vec3(Real(v[3 * i]), Real(v[3 * i + 1]), Real(v[3 * i + 2]));
        return out;
    };
    arrays(section("Points"), [&](const std::string&, const std::vector<double>& v) {
        out.position = vectors(v, "Points");
    });
    if (out.position.size() != n) throw IoError(path.string() + ": no Points array");
    arrays(section("PointData"), [&](const std::string& tag, const std::vector<double>& v) {
        const std::string name = attribute(tag, "Name");
        const std::string components = attribute(tag, "NumberOfComponents");
        if (components == "3") {
            out.add_vector(name) = vectors(v, name);
        } else {
            if (v.size() != n) throw IoError(path.string() + ": " + name + ": wrong length");
            out.add_scalar(name).assign(v.begin(), v.end());
        }
    });
    return out;
}

void write_pvd(const std::filesystem::path& path,
               const std::vector<std::pair<double, std::string>>& datasets) {
    std::string xml =
        "<?xml version=\"1.0\"?>\n<VTKFile type=\"Collection\" version=\"0.1\">\n"
        "  <Collection>\n";
    char time[32];
    for (const auto& [t, file] : datasets) {
        std::snprintf(time, sizeof time, "%.6g", t);
        xml += "    <DataSet timestep=\"" + std::string(time) + "\" part=\"0\" file=\"" + file +
               "\"/>\n";
    }
    write_text_atomic(path, xml + "  </Collection>\n</VTKFile>\n");
}

}  // namespace tide
