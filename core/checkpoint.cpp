#include "core/checkpoint.h"

namespace tide {

void CheckpointWriter::particles(const ParticleSet& p) {
    array(p.position);
    pod(std::uint64_t(p.scalars().size()));
    for (const auto& [name, v] : p.scalars()) {
        string(name);
        array(v);
    }
    pod(std::uint64_t(p.vectors().size()));
    for (const auto& [name, v] : p.vectors()) {
        string(name);
        array(v);
    }
}

std::string CheckpointReader::string() {
    auto n = pod<std::uint64_t>();
    if (n > (1u << 20)) throw IoError("checkpoint string too long");
    std::string s(n, '\0');
    in_.read(s.data(), std::streamsize(n));
    if (!in_) throw IoError("checkpoint is truncated");
    return s;
}

ParticleSet CheckpointReader::particles() {
    ParticleSet p;
    p.position = array<Vec3>();
    auto scalars = pod<std::uint64_t>();
    for (std::uint64_t i = 0; i < scalars; ++i) {
        std::string name = string();
        p.add_scalar(name) = array<Real>();
    }
    auto vectors = pod<std::uint64_t>();
    for (std::uint64_t i = 0; i < vectors; ++i) {
        std::string name = string();
        p.add_vector(name) = array<Vec3>();
    }
    for (const auto& [name, v] : p.scalars())
        if (v.size() != p.size())
            throw IoError("checkpoint attribute '" + name + "' has wrong size");
    for (const auto& [name, v] : p.vectors())
        if (v.size() != p.size())
            throw IoError("checkpoint attribute '" + name + "' has wrong size");
    return p;
}

}  // namespace tide
