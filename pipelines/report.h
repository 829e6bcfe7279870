#pragma once
/// `tide report SHOT`: one self-contained HTML page per shot, with its movie, its contact sheet
/// and plots over time of what a technical director checks, made from the manifest and the
/// per-frame statistics the stages record.
#include <filesystem>
#include <string>
#include <vector>

namespace tide::pipelines {

/// One curve of a plot: (frame, value) points.
struct Series {
    std::string name;
    std::vector<std::pair<double, double>> points;
};

struct Plot {
    std::string id, title, y_label;
    std::vector<Series> series;
};

/// An SVG line plot (frames along x), with axes, ticks and a legend; empty series are left
/// out, and a plot without points says so instead of drawing nothing.
std::string plot_svg(const Plot& plot);

/// The plots of a shot's manifest: liquid mass or volume drift, kinetic energy, CFL number,
/// substeps, solver iterations and seconds per frame per stage (those it has data for).
std::vector<Plot> shot_plots(const std::filesystem::path& shot_dir);

/// Writes SHOT/report.html (the movie and the sheet embedded, so the page can be mailed or
/// moved on its own) and returns its path. IoError when SHOT has no manifest.
std::filesystem::path write_report(const std::filesystem::path& shot_dir);

}  // namespace tide::pipelines
