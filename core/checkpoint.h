#pragma once
/// Binary checkpoint streams: a solver's state serialised exactly (every array, every clock),
/// so a resumed run continues bit for bit where the interrupted one stopped.
#include <cstring>
#include <istream>
#include <ostream>
#include <string>
#include <vector>

#include "core/error.h"
#include "core/particles.h"

namespace tide {

class CheckpointWriter {
  public:
    explicit CheckpointWriter(std::ostream& out) : out_(out) {}
    template <class T>
    void pod(const T& v) {
        static_assert(std::is_trivially_copyable_v<T>);
        out_.write(reinterpret_cast<const char*>(&v), sizeof(T));
    }
    void string(const std::string& s) {
        pod(std::uint64_t(s.size()));
        out_.write(s.data(), std::streamsize(s.size()));
    }
    template <class T>
    void array(const std::vector<T>& v) {
        pod(std::uint64_t(v.size()));
        out_.write(reinterpret_cast<const char*>(v.data()), std::streamsize(v.size() * sizeof(T)));
    }
    void particles(const ParticleSet& p);

  private:
    std::ostream& out_;
};

class CheckpointReader {
  public:
    explicit CheckpointReader(std::istream& in) : in_(in) {}
    template <class T>
    T pod() {
        T v;
        in_.read(reinterpret_cast<char*>(&v), sizeof(T));
        if (!in_) throw IoError("checkpoint is truncated");
        return v;
    }
    std::string string();
    template <class T>
    std::vector<T> array() {
        auto n = pod<std::uint64_t>();
        if (n > (std::uint64_t(1) << 34) / sizeof(T)) throw IoError("checkpoint array too large");
        std::vector<T> v(n);
        in_.read(reinterpret_cast<char*>(v.data()), std::streamsize(n * sizeof(T)));
        if (!in_) throw IoError("checkpoint is truncated");
        return v;
    }
    ParticleSet particles();

  private:
    std::istream& in_;
};

}  // namespace tide
