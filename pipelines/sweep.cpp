#include "pipelines/sweep.h"

#include <cstdio>

#include "core/contact_sheet.h"
#include "core/error.h"
#include "core/files.h"
#include "core/log.h"

namespace tide::pipelines {
namespace {

/// Splits on commas outside brackets and braces.
std::vector<std::string> split_values(const std::string& text) {
    std::vector<std::string> out(1);
    int depth = 0;
    for (char c : text) {
        depth += (c == '[' || c == '{') - (c == ']' || c == '}');
        if (c == ',' && depth == 0)
            out.emplace_back();
        else
            out.back() += c;
    }
    return out;
}

/// A folder-name-safe spelling of "leaf-value".
std::string slug(const std::string& path, const std::string& value) {
    std::string leaf = path.substr(path.find_last_of('.') + 1) + "-" + value;
    for (char& c : leaf)
        if (!std::isalnum(static_cast<unsigned char>(c)) && c != '.' && c != '-') c = '_';
    return leaf;
}

}  // namespace

std::vector<Variant> Sweep::variants() const {
    std::vector<Variant> out = {{"", {}}};
    for (const auto& axis : axes) {
        std::vector<Variant> next;
        for (const auto& v : out)
            for (const auto& value : axis.values) {
                Variant w = v;
                w.name += (w.name.empty() ? "" : "_") + slug(axis.path, value);
                w.sets.push_back(axis.path + "=" + value);
                next.push_back(w);
            }
        out = next;
    }
    char index[32];
    for (std::size_t i = 0; i < out.size(); ++i) {
        std::snprintf(index, sizeof index, "%02zu_", i + 1);
        out[i].name = index + out[i].name;
    }
    return out;
}

Sweep make_sweep(const CommonOptions& common, const std::vector<std::string>& vary) {
    Sweep sweep{common, {}, common.out};
    for (const auto& v : vary) {
        const auto eq = v.find('=');
        if (eq == std::string::npos || eq == 0 || eq + 1 == v.size())
            throw ConfigError("--vary " + v + ": expected path=value1,value2,...");
        SweepAxis axis{v.substr(0, eq), split_values(v.substr(eq + 1))};
        for (const auto& value : axis.values)
            if (value.empty()) throw ConfigError("--vary " + v + ": an empty value");
        sweep.axes.push_back(axis);
    }
    if (sweep.axes.empty()) throw ConfigError("sweep: give at least one --vary path=v1,v2");
    const Scene base = load_scene(common.scene, common.sets);
    if (sweep.dir.empty()) sweep.dir = std::filesystem::path("shots") / (base.name + "-sweep");
    // Every variant must be a valid scene before anything runs.
    for (const auto& variant : sweep.variants()) {
        std::vector<std::string> sets = common.sets;
        sets.insert(sets.end(), variant.sets.begin(), variant.sets.end());
        Shot(load_scene(common.scene, sets), sweep.dir / variant.name);  // reads every block
    }
    return sweep;
}

void run_sweep(const Sweep& sweep) {
    const auto variants = sweep.variants();
    for (std::size_t i = 0; i < variants.size(); ++i) {
        CommonOptions o = sweep.common;
        o.sets.insert(o.sets.end(), variants[i].sets.begin(), variants[i].sets.end());
        o.out = (sweep.dir / variants[i].name).string();
        log::info("sweep: variant {}/{}: {}", i + 1, variants.size(), variants[i].name);
        Session session(o);
        session.shot.run_all(session.stage);
    }
    log::info("sweep: sheet {}", write_sweep_sheet(sweep).string());
}

std::filesystem::path write_sweep_sheet(const Sweep& sweep) {
    constexpr int kColumns = 5, kCellWidth = 240;
    std::vector<SheetRow> rows;
    Json list = Json::array();
    for (const auto& variant : sweep.variants()) {
        const auto shot = sweep.dir / variant.name;
        int n = 0;
        SheetRow row = rendered_frames_row(shot / "render", kColumns, &n);
        for (const auto& s : variant.sets) row.label += (row.label.empty() ? "" : "  ") + s;
        if (n == 0) row.label += "  (not rendered)";
        rows.push_back(row);
        list.push_back({{"name", variant.name},
                        {"set", variant.sets},
                        {"shot", shot.string()},
                        {"frames_rendered", n}});
    }
    ensure_directory(sweep.dir);
    const auto sheet = sweep.dir / "sweep.png";
    write_png(sheet, contact_sheet(rows, kCellWidth));
    Json axes = Json::array();
    for (const auto& a : sweep.axes) axes.push_back({{"path", a.path}, {"values", a.values}});
    write_text_atomic(sweep.dir / "sweep.json", Json{{"scene", sweep.common.scene},
                                                     {"set", sweep.common.sets},
                                                     {"axes", axes},
                                                     {"variants", list}}
                                                        .dump(2) +
                                                    "\n");
    return sheet;
}

}  // namespace tide::pipelines
