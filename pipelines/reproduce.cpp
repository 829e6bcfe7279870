#include "pipelines/reproduce.h"

#include <cmath>
#include <cstdio>
#include <map>
#include <regex>

#include "core/contact_sheet.h"
#include "core/error.h"
#include "core/files.h"
#include "core/log.h"
#include "core/timer.h"

namespace tide::pipelines {
namespace {

constexpr const char* kFinalSuffix = "_final";

/// "Fig. 6(a)" and "6" give "fig6"; a figure named in words gives its words: "viscous-drip".
std::string figure_slug(const std::string& figure) {
    static const std::regex numbered(R"(^\s*(?:figs?\.?\s*)?(\d+).*)", std::regex::icase);
    std::smatch m;
    if (std::regex_match(figure, m, numbered)) return "fig" + m[1].str();
    std::string slug;
    for (char c : figure) {
        if (std::isalnum(static_cast<unsigned char>(c)))
            slug += char(std::tolower(static_cast<unsigned char>(c)));
        else if (!slug.empty() && slug.back() != '-')
            slug += '-';
    }
    while (!slug.empty() && slug.back() == '-') slug.pop_back();
    return slug;
}

/// Sorts "fig2" before "fig10": digit runs compare as numbers.
std::string natural_key(const std::string& id) {
    static const std::regex digits(R"(\d+)");
    std::string key;
    std::sregex_token_iterator it(id.begin(), id.end(), digits, {-1, 0}), end;
    for (bool number = false; it != end; ++it, number = !number)
        key += number ? std::string(8 - std::min<std::size_t>(8, it->length()), '0') + it->str()
                      : it->str();
    return key;
}

bool ends_with(const std::string& s, const std::string& suffix) {
    return s.size() >= suffix.size() &&
           s.compare(s.size() - suffix.size(), suffix.size(), suffix) == 0;
}

/// Mean seconds per frame of a stage's recorded frames, or -1 when it has none.
double seconds_per_frame(const Manifest& m, const char* stage, int frames) {
    double total = 0;
    int n = 0;
    for (int f = 1; f <= frames; ++f)
        if (auto r = m.frame(stage, f)) {
            total += r->wall_s;
            ++n;
        }
    return n ? total / n : -1;
}

/// The largest per-frame value of a simulate statistic, or -1.
double max_sim_stat(const Manifest& m, const char* key, int frames) {
    double best = -1;
    for (int f = 1; f <= frames; ++f)
        if (auto r = m.frame("simulate", f);
            r && r->stats.contains(key) && r->stats[key].is_number())
            best = std::max(best, r->stats[key].get<double>());
    return best;
}

/// Grid cells of a MAC simulation (its domain over cell_size), or 0 for particle solvers.
long grid_cells(const Shot& shot) {
    const Json& sim = shot.resolved()["simulate"];
    if (!sim.contains("cell_size")) return 0;
    const double h = sim["cell_size"].get<double>();
    const Vec3 size = shot.scene().domain.max - shot.scene().domain.min;
    long cells = 1;
    for (int a = 0; a < 3; ++a) cells *= long(std::ceil(double(size[a]) / h - 1e-9));
    return cells;
}

std::string format(double value, const char* spec) {
    if (value < 0) return "-";
    char text[64];
    std::snprintf(text, sizeof text, spec, value);
    return text;
}

/// One line of the summary table for a shot, as far as it has got; links relative to `dir`.
std::string summary_row(const Shot& shot, const std::filesystem::path& dir) {
    const Manifest& m = shot.manifest();
    const Scene& s = shot.scene();
    const int frames = s.time.frames;
    const long cells = grid_cells(shot);
    const double sim = seconds_per_frame(m, "simulate", frames),
                 surf = seconds_per_frame(m, "surface", frames),
                 rend = seconds_per_frame(m, "render", frames);
    const auto movie = shot.dir() / (s.name + ".mp4");
    return "| `" + s.name + "` | " + s.figure + " | " +
           format(max_sim_stat(m, "particles", frames), "%.0f") + " | " +
           (cells ? std::to_string(cells) : std::string("-")) + " | " +
           std::to_string(m.frames_done("render")) + "/" + std::to_string(frames) + " | " +
           format(sim, "%.2f") + " | " + format(surf, "%.2f") + " | " + format(rend, "%.2f") +
           " | " + (s.paper_particles ? std::to_string(s.paper_particles) : std::string("-")) +
           " | " + format(s.paper_seconds_per_frame > 0 ? s.paper_seconds_per_frame : -1, "%.1f") +
           " | " +
           (std::filesystem::exists(movie)
                ? "[" + s.name + ".mp4](" + std::filesystem::relative(movie, dir).string() + ")"
                : std::string("-")) +
           " |\n";
}

const char* kTableHead =
    "| shot | figure | particles | cells | frames rendered | simulate s/frame | surface "
    "s/frame | render s/frame | paper: particles | paper: simulate s/frame | movie |\n"
    "|---|---|---|---|---|---|---|---|---|---|---|\n";

SheetRow shot_row(const Shot& shot, int columns) {
    SheetRow row = rendered_frames_row(shot.dir() / "render", columns);
    row.label = shot.scene().name + "  (" + shot.scene().figure + ")" +
                (row.frames.empty() ? "  (not rendered)" : "");
    return row;
}

}  // namespace

std::vector<Figure> list_figures() {
    std::map<std::string, Figure> by_id;  // by natural_key(id)
    std::map<std::string, bool> names;
    const auto presets = list_presets();
    for (const auto& p : presets) names[p.name] = true;
    for (const auto& p : presets) {
        if (ends_with(p.name, kFinalSuffix)) continue;
        const Scene scene = load_scene(p.file.string());
        if (scene.figure.empty()) continue;
        const std::string id =
            p.file.parent_path().filename().string() + "-" + figure_slug(scene.figure);
        Figure& fig = by_id[natural_key(id)];
        if (fig.id.empty())
            fig = {id, scene.paper, scene.figure, {}, {}};
        else if (fig.figure.find(scene.figure) == std::string::npos)
            fig.figure += ", " + scene.figure;  // "Fig. 6(a), Fig. 6(b)"
        fig.presets.push_back(p.name);
        fig.final_presets.push_back(names.count(p.name + kFinalSuffix) ? p.name + kFinalSuffix
                                                                       : p.name);
    }
    std::vector<Figure> out;
    for (auto& [id, fig] : by_id) out.push_back(fig);
    return out;
}

std::vector<Figure> select_figures(const std::string& target) {
    std::vector<Figure> chosen, all = list_figures();
    std::string ids;
    for (const auto& f : all) {
        if (target == "all" || f.id == target || f.id.rfind(target + "-", 0) == 0)
            chosen.push_back(f);
        ids += (ids.empty() ? "" : ", ") + f.id;
    }
    if (chosen.empty())
        throw ConfigError("reproduce: no figure \"" + target + "\"; figures: " + ids +
                          " (or a paper: genevaux2003, maoyang2006, kim2000; or all)");
    return chosen;
}

std::filesystem::path reproduce(const ReproduceOptions& o) {
    if (o.quality != "preview" && o.quality != "final")
        throw ConfigError("reproduce: --quality " + o.quality + ": expected preview or final");
    const auto figures = select_figures(o.target);
    const bool final_quality = o.quality == "final";
    auto shot_options = [&](const std::string& preset) {
        CommonOptions c = o.common;
        c.scene = preset;
        // A preview runs at the preset's preview quality; a --set quality=... still wins.
        if (!final_quality) {
            const Real q = load_scene(preset).preview_quality;
            if (q != 1) c.sets.push_back("quality=" + std::to_string(double(q)));
        }
        c.sets.insert(c.sets.end(), o.sets.begin(), o.sets.end());
        c.out = (o.out / o.quality / preset).string();
        return c;
    };
    // Every shot must be a valid scene before the first one runs for minutes.
    for (const auto& fig : figures)
        for (const auto& preset : final_quality ? fig.final_presets : fig.presets) {
            const CommonOptions c = shot_options(preset);
            Shot(load_scene(c.scene, c.sets), c.out);
        }

    const auto dir = o.out / o.quality;
    ensure_directory(dir);
    std::string summary = "# Reproduced figures (" + o.quality + ")\n\n" + kTableHead;
    for (const auto& fig : figures) {
        std::vector<SheetRow> rows;
        std::string table = "# " + fig.paper + ", " + fig.figure + "\n\n" + kTableHead;
        for (const auto& preset : final_quality ? fig.final_presets : fig.presets) {
            log::info("reproduce {}: {}", fig.id, preset);
            Session session(shot_options(preset));
            session.shot.run_all(session.stage);
            rows.push_back(shot_row(session.shot, 6));
            table += summary_row(session.shot, dir);
        }
        write_png(dir / (fig.id + ".png"), contact_sheet(rows, 240));
        write_text_atomic(dir / (fig.id + ".md"),
                          table + "\n![" + fig.id + "](" + fig.id + ".png)\n");
        summary += table.substr(table.find(kTableHead) + std::string(kTableHead).size());
    }
    const auto file = dir / "summary.md";
    write_text_atomic(file, summary +
                                "\nSeconds are wall time on this machine; the paper's are on its "
                                "own hardware (Mao & Yang 2006: a 3 GHz Pentium).\n");
    return file;
}

}  // namespace tide::pipelines
