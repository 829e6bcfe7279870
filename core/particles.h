#pragma once
/// Structure-of-arrays particle set: positions plus any number of named scalar and vector
/// attributes, kept in insertion order so files list them the same way every frame.
#include <cstdint>
#include <deque>
#include <string>
#include <utility>
#include <vector>

#include "core/error.h"
#include "core/types.h"

namespace tide {

class ParticleSet {
  public:
    std::vector<Vec3> position;

    std::size_t size() const { return position.size(); }

    /// Resizes positions and every attribute; new entries are zero.
    void resize(std::size_t n) {
        position.resize(n, Vec3::Zero());
        for (auto& [name, values] : scalars_) values.resize(n, Real(0));
        for (auto& [name, values] : vectors_) values.resize(n, Vec3::Zero());
    }

    /// Keeps the particles whose keep[i] is non-zero, in their order, with every attribute.
    void keep_if(const std::vector<std::uint8_t>& keep) {
        auto compact = [&](auto& values) {
            std::size_t out = 0;
            for (std::size_t i = 0; i < values.size(); ++i)
                if (keep[i]) values[out++] = values[i];
            values.resize(out);
        };
        compact(position);
        for (auto& [name, values] : scalars_) compact(values);
        for (auto& [name, values] : vectors_) compact(values);
    }

    /// Reorders the particles: the new i-th is the old order[i] (order is a permutation).
    void reorder(const std::vector<std::uint32_t>& order) {
        auto permute = [&](auto& values) {
            std::remove_reference_t<decltype(values)> out(values.size());
            for (std::size_t i = 0; i < order.size(); ++i) out[i] = values[order[i]];
            values.swap(out);
        };
        permute(position);
        for (auto& [name, values] : scalars_) permute(values);
        for (auto& [name, values] : vectors_) permute(values);
    }

    /// Returns the named attribute, adding it (zero-filled) if it does not exist yet. The
    /// reference stays valid when more attributes are added (they are kept in a deque).
    std::vector<Real>& add_scalar(const std::string& name) {
        if (auto* v = find(scalars_, name)) return *v;
        check_new_name(name);
        scalars_.emplace_back(name, std::vector<Real>(size(), Real(0)));
        return scalars_.back().second;
    }
    std::vector<Vec3>& add_vector(const std::string& name) {
        if (auto* v = find(vectors_, name)) return *v;
        check_new_name(name);
        vectors_.emplace_back(name, std::vector<Vec3>(size(), Vec3::Zero()));
        return vectors_.back().second;
    }

    std::vector<Real>& scalar(const std::string& name) { return get(scalars_, name); }
    const std::vector<Real>& scalar(const std::string& name) const {
        return const_cast<ParticleSet*>(this)->scalar(name);
    }
    std::vector<Vec3>& vector(const std::string& name) { return get(vectors_, name); }
    const std::vector<Vec3>& vector(const std::string& name) const {
        return const_cast<ParticleSet*>(this)->vector(name);
    }
    bool has_scalar(const std::string& name) const { return find(scalars_, name) != nullptr; }
    bool has_vector(const std::string& name) const { return find(vectors_, name) != nullptr; }

    const std::deque<std::pair<std::string, std::vector<Real>>>& scalars() const {
        return scalars_;
    }
    const std::deque<std::pair<std::string, std::vector<Vec3>>>& vectors() const {
        return vectors_;
    }

    Aabb bounds() const {
        Aabb b;
        for (const auto& p : position) b.extend(p);
        return b;
    }

  private:
    template <class V>
    static V* find(const std::deque<std::pair<std::string, V>>& list, const std::string& name) {
        for (auto& entry : list)
            if (entry.first == name) return const_cast<V*>(&entry.second);
        return nullptr;
    }
    template <class V>
    static V& get(std::deque<std::pair<std::string, V>>& list, const std::string& name) {
        if (auto* v = find(list, name)) return *v;
        throw Error("ParticleSet: no attribute '" + name + "'");
    }
    void check_new_name(const std::string& name) const {
        if (name == "position" || find(scalars_, name) || find(vectors_, name))
            throw Error("ParticleSet: attribute '" + name + "' already exists");
    }

    std::deque<std::pair<std::string, std::vector<Real>>> scalars_;
    std::deque<std::pair<std::string, std::vector<Vec3>>> vectors_;
};

}  // namespace tide
