#include "pipelines/report.h"

#include <algorithm>
#include <cmath>
#include <cstdio>

#include "core/base64.h"
#include "core/error.h"
#include "core/files.h"
#include "pipelines/manifest.h"

namespace tide::pipelines {
namespace {

namespace fs = std::filesystem;

std::string escape(const std::string& text) {
    std::string out;
    for (char c : text) {
        if (c == '<')
            out += "&lt;";
        else if (c == '>')
            out += "&gt;";
        else if (c == '&')
            out += "&amp;";
        else if (c == '"')
            out += "&quot;";
        else
            out += c;
    }
    return out;
}

std::string number(double v) {
    char text[32];
    const double a = std::abs(v);
    std::snprintf(text, sizeof text, a != 0 && (a < 1e-3 || a >= 1e5) ? "%.2e" : "%.4g", v);
    return text;
}

/// Round tick step of about range / 5: 1, 2 or 5 times a power of ten.
double tick_step(double range) {
    const double raw = range / 5, power = std::pow(10.0, std::floor(std::log10(raw)));
    for (double m : {1.0, 2.0, 5.0})
        if (raw <= m * power) return m * power;
    return 10 * power;
}

/// obj[key] when it is a string, else "" (the manifest's scene keys are free-form).
std::string text(const Json& obj, const char* key) {
    const auto it = obj.is_object() ? obj.find(key) : obj.end();
    return it != obj.end() && it->is_string() ? it->get<std::string>() : std::string();
}

const char* kColors[] = {"#1f77b4", "#d62728", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b"};

/// Frames 1..n of a stage with their records, in frame order.
std::vector<std::pair<int, const Json*>> frames_of(const Json& doc, const char* stage) {
    std::vector<std::pair<int, const Json*>> out;
    const Json* frames = nullptr;
    if (doc.contains("stages") && doc["stages"].contains(stage) &&
        doc["stages"][stage].contains("frames"))
        frames = &doc["stages"][stage]["frames"];
    if (!frames) return out;
    for (const auto& [key, record] : frames->items())
        if (record.value("status", "done") == "done") out.emplace_back(std::stoi(key), &record);
    std::sort(out.begin(), out.end(),
              [](const auto& a, const auto& b) { return a.first < b.first; });
    return out;
}

/// A per-frame simulate statistic at a JSON pointer, e.g. "/kinetic_energy_j". `stepped`
/// leaves out frames without substeps (frame 1 is the initial state).
Series stat_series(const Json& doc, const std::string& name, const std::string& pointer,
                   bool stepped = false) {
    Series s{name, {}};
    const Json::json_pointer p(pointer);
    for (const auto& [f, record] : frames_of(doc, "simulate")) {
        if (!record->contains("stats")) continue;
        const Json& stats = (*record)["stats"];
        if (stepped && !(stats.contains("substeps") && stats["substeps"].is_number() &&
                         stats["substeps"].get<double>() > 0))
            continue;
        if (stats.contains(p) && stats[p].is_number())
            s.points.emplace_back(f, stats[p].get<double>());
    }
    return s;
}

/// The series as a percentage change from its first value.
Series drift(Series s) {
    if (s.points.empty() || s.points.front().second == 0) return {s.name, {}};
    const double first = s.points.front().second;
    for (auto& p : s.points) p.second = 100 * (p.second - first) / first;
    return s;
}

}  // namespace

std::string plot_svg(const Plot& plot) {
    constexpr double W = 560, H = 230, L = 64, R = 12, T = 30, B = 40;
    double x0 = 1e300, x1 = -1e300, y0 = 1e300, y1 = -1e300;
    for (const auto& s : plot.series)
        for (const auto& [x, y] : s.points) {
            x0 = std::min(x0, x), x1 = std::max(x1, x);
            y0 = std::min(y0, y), y1 = std::max(y1, y);
        }
    std::string svg = "<svg class=\"plot\" id=\"" + plot.id + "\" viewBox=\"0 0 " + number(W) +
                      " " + number(H) + "\" width=\"" + number(W) + "\" height=\"" + number(H) +
                      "\" xmlns=\"http://www.w3.org/2000/svg\">\n<text x=\"" + number(L) +
                      "\" y=\"18\" class=\"title\">" + escape(plot.title) + "</text>\n";
    if (x0 > x1) return svg + "<text x=\"" + number(L) + "\" y=\"100\">no data</text>\n</svg>\n";
    if (!std::isfinite(y1 - y0) || !std::isfinite(x1 - x0))
        return svg + "<text x=\"" + number(L) + "\" y=\"100\">values out of range</text>\n</svg>\n";
    if (x1 == x0) x1 = x0 + 1;
    if (y1 - y0 < 1e-12 * std::max(1.0, std::abs(y1))) {  // a constant: centre it
        const double pad = std::max(std::abs(y0) * 0.05, 1e-9);
        y0 -= pad, y1 += pad;
    }
    const double ystep = tick_step(y1 - y0), xstep = std::max(1.0, std::round(tick_step(x1 - x0)));
    y0 = std::floor(y0 / ystep) * ystep, y1 = std::ceil(y1 / ystep) * ystep;
    auto sx = [&](double x) { return L + (x - x0) / (x1 - x0) * (W - L - R); };
    auto sy = [&](double y) { return H - B - (y - y0) / (y1 - y0) * (H - T - B); };
    svg += "<rect x=\"" + number(L) + "\" y=\"" + number(T) + "\" width=\"" + number(W - L - R) +
           "\" height=\"" + number(H - T - B) + "\" class=\"frame\"/>\n";
    // Ticks by count, not by adding steps (a step below the values' precision adds nothing).
    const int yticks = int(std::min(20.0, std::round((y1 - y0) / ystep)));
    for (int t = 0; t <= yticks; ++t) {
        const double y = y0 + t * ystep;
        svg += "<line x1=\"" + number(L) + "\" x2=\"" + number(W - R) + "\" y1=\"" + number(sy(y)) +
               "\" y2=\"" + number(sy(y)) + "\" class=\"grid\"/><text x=\"" + number(L - 6) +
               "\" y=\"" + number(sy(y) + 4) + "\" class=\"ytick\">" +
               number(std::abs(y) < ystep * 1e-6 ? 0 : y) + "</text>\n";
    }
    const double first_x = std::ceil(x0 / xstep) * xstep;
    const int xticks = int(std::min(20.0, std::floor((x1 - first_x) / xstep)));
    for (int t = 0; t <= xticks; ++t) {
        const double x = first_x + t * xstep;
        svg += "<text x=\"" + number(sx(x)) + "\" y=\"" + number(H - B + 16) +
               "\" class=\"xtick\">" + number(x) + "</text>\n";
    }
    svg += "<text x=\"" + number((L + W - R) / 2) + "\" y=\"" + number(H - 6) +
           "\" class=\"xlabel\">frame</text><text x=\"14\" y=\"" + number((T + H - B) / 2) +
           "\" class=\"ylabel\" transform=\"rotate(-90 14 " + number((T + H - B) / 2) + ")\">" +
           escape(plot.y_label) + "</text>\n";
    int index = 0;
    double legend_x = W - R - 6;
    for (const auto& s : plot.series) {
        if (s.points.empty()) continue;
        const char* color = kColors[index++ % 6];
        svg += "<polyline fill=\"none\" stroke=\"" + std::string(color) +
               "\" stroke-width=\"1.6\" points=\"";
        for (const auto& [x, y] : s.points) svg += number(sx(x)) + "," + number(sy(y)) + " ";
        svg += "\"><title>" + escape(s.name) + "</title></polyline>\n";
        svg += "<text x=\"" + number(legend_x) + "\" y=\"" + number(T + 14 * index) +
               "\" class=\"legend\" fill=\"" + color + "\">" + escape(s.name) + "</text>\n";
    }
    return svg + "</svg>\n";
}

std::vector<Plot> shot_plots(const fs::path& shot_dir) {
    const Json doc = Manifest(shot_dir).json();
    std::vector<Plot> plots;
    plots.push_back({"drift",
                     "Liquid mass and volume drift",
                     "change from frame 1 [%]",
                     {drift(stat_series(doc, "mass", "/mass_kg")),
                      drift(stat_series(doc, "liquid volume", "/liquid_volume_m3"))}});
    plots.push_back({"energy",
                     "Kinetic energy",
                     "[J]",
                     {stat_series(doc, "liquid", "/kinetic_energy_j"),
                      stat_series(doc, "solids", "/solids/kinetic_energy_j")}});
    plots.push_back({"cfl",
                     "CFL number of the largest substep",
                     "v_max dt / particle diameter",
                     {stat_series(doc, "CFL", "/cfl", true)}});
    plots.push_back({"substeps",
                     "Substeps per frame",
                     "[-]",
                     {stat_series(doc, "substeps", "/substeps", true)}});
    plots.push_back({"iterations",
                     "Pressure solver iterations (last substep)",
                     "[-]",
                     {stat_series(doc, "iterations", "/pressure_iterations", true)}});
    Plot seconds{"seconds", "Seconds per frame per stage", "wall time [s]", {}};
    for (const char* stage : {"simulate", "surface", "render"}) {
        Series s{stage, {}};
        for (const auto& [f, record] : frames_of(doc, stage))
            s.points.emplace_back(f, record->value("wall_s", 0.0));
        seconds.series.push_back(s);
    }
    plots.push_back(seconds);
    return plots;
}

fs::path write_report(const fs::path& shot_dir) {
    if (!fs::exists(shot_dir / "manifest.json"))
        throw IoError(shot_dir.string() +
                      ": no manifest.json; not a shot folder (run `tide run` first)");
    const Json doc = Manifest(shot_dir).json();
    const Json scene = doc.value("scene", Json::object());
    const std::string name = scene.value("name", shot_dir.filename().string());
    const Json ref = scene.contains("reference") ? scene["reference"] : Json::object();

    std::string html =
        "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>" + escape(name) +
        " - tide shot report</title>\n<style>\n"
        "body{font-family:sans-serif;margin:24px "
        "auto;max-width:1180px;color:#222;background:#fafafa}"
        "h1{margin-bottom:4px}.sub{color:#666;margin-top:0}"
        "table{border-collapse:collapse;margin:12px 0}td,th{border:1px solid #ccc;padding:4px 10px;"
        "text-align:right}th{background:#eee}td:first-child,th:first-child{text-align:left}"
        ".plots{display:flex;flex-wrap:wrap;gap:12px}svg.plot{background:#fff;border:1px solid "
        "#ddd}"
        "svg .title{font-size:14px;font-weight:bold}svg .frame{fill:none;stroke:#888}"
        "svg .grid{stroke:#eee}svg .ytick{font-size:11px;text-anchor:end}"
        "svg .xtick{font-size:11px;text-anchor:middle}svg .xlabel,svg .ylabel{font-size:12px;"
        "text-anchor:middle;fill:#555}svg .legend{font-size:12px;text-anchor:end}"
        "img,video{max-width:100%;border:1px solid #ddd}\n</style></head>\n<body>\n<h1>" +
        escape(name) + "</h1>\n<p class=\"sub\">" + escape(text(scene, "description")) + "</p>\n";
    if (!text(ref, "paper").empty())
        html += "<p>Reproduces " + escape(text(ref, "figure")) + " of " +
                escape(text(ref, "paper")) + ".</p>\n";

    html +=
        "<table><tr><th>stage</th><th>frames done</th><th>seconds in all</th>"
        "<th>mean s/frame</th><th>slowest frame</th></tr>\n";
    for (const char* stage : {"simulate", "surface", "render"}) {
        const auto frames = frames_of(doc, stage);
        if (frames.empty()) continue;
        double total = 0, slowest = 0;
        int slowest_frame = 0;
        for (const auto& [f, r] : frames) {
            const double s = r->value("wall_s", 0.0);
            total += s;
            if (s > slowest) slowest = s, slowest_frame = f;
        }
        html += "<tr><td>" + std::string(stage) + "</td><td>" + std::to_string(frames.size()) +
                "</td><td>" + number(total) + "</td><td>" + number(total / double(frames.size())) +
                "</td><td>" + number(slowest) + " s (frame " + std::to_string(slowest_frame) +
                ")</td></tr>\n";
    }
    html += "</table>\n";

    const fs::path movie = shot_dir / (name + ".mp4"), sheet = shot_dir / (name + "_sheet.png");
    if (fs::exists(movie))
        html += "<h2>Movie</h2>\n<video controls loop muted src=\"data:video/mp4;base64," +
                base64_encode(read_text_file(movie)) + "\"></video>\n";
    if (fs::exists(sheet))
        html += "<h2>Contact sheet</h2>\n<img alt=\"contact sheet\" src=\"data:image/png;base64," +
                base64_encode(read_text_file(sheet)) + "\">\n";
    html += "<h2>Over time</h2>\n<div class=\"plots\">\n";
    for (const auto& plot : shot_plots(shot_dir)) html += plot_svg(plot);
    // Marks the page with how many plots drew a curve, so a headless browser can check it.
    html +=
        "</div>\n<script>\n(function(){var drawn=0,empty=[];"
        "document.querySelectorAll('svg.plot').forEach(function(svg){"
        "var ok=false;svg.querySelectorAll('polyline').forEach(function(l){"
        "var b=l.getBBox();if(b.width>0)ok=true;});if(ok)drawn++;else empty.push(svg.id);});"
        "document.body.setAttribute('data-plots-drawn',drawn);"
        "document.body.setAttribute('data-plots-empty',empty.join(' '));})();\n"
        "</script>\n<p class=\"sub\">Written by " +
        escape(doc.value("tool", "")) + " from " + escape((shot_dir / "manifest.json").string()) +
        ".</p>\n</body></html>\n";
    const fs::path file = shot_dir / "report.html";
    write_text_atomic(file, html);
    return file;
}

}  // namespace tide::pipelines
