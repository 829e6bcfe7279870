/// The backend registry: one table of names and factories, each entry compiled only when its
/// third-party library is part of the build (TIDE_WITH_* are private definitions of tide_render).
#include <functional>

#include "core/error.h"
#include "render/render.h"

#ifdef TIDE_WITH_OSMESA
#include "render/osmesa/osmesa_backend.h"
#endif
#ifdef TIDE_WITH_EMBREE
#include "render/embree/embree_backend.h"
#endif

namespace tide::render {
namespace {

struct Entry {
    const char* name;
    std::function<std::unique_ptr<Backend>()> make;
};

const std::vector<Entry>& registry() {
    static const std::vector<Entry> entries = {
#ifdef TIDE_WITH_OSMESA
        {"osmesa", [] { return std::unique_ptr<Backend>(std::make_unique<OsmesaBackend>()); }},
#endif
#ifdef TIDE_WITH_EMBREE
        {"embree", [] { return std::unique_ptr<Backend>(std::make_unique<EmbreeBackend>()); }},
#endif
    };
    return entries;
}

}  // namespace

std::vector<std::string> backend_names() {
    std::vector<std::string> names;
    for (const Entry& e : registry()) names.emplace_back(e.name);
    return names;
}

std::unique_ptr<Backend> make_backend(const std::string& name) {
    for (const Entry& e : registry())
        if (name == e.name) return e.make();
    std::string valid;
    for (const Entry& e : registry())
        valid += (valid.empty() ? "'" : ", '") + std::string(e.name) + "'";
    if (valid.empty())
        valid =
            "none (this build has no render backend; configure with -DTIDE_WITH_OSMESA=ON or "
            "-DTIDE_WITH_EMBREE=ON)";
    throw ConfigError("unknown render backend '" + name + "'; valid backends: " + valid);
}

}  // namespace tide::render
