#pragma once
/// `tide reproduce`: every figure of the three papers from its presets, with a movie per
/// shot, a contact sheet per figure and a summary table of what it cost.
///
/// A figure is the group of presets whose `reference` names the same figure of the same paper
/// (their folder under scenes/): Mao & Yang's Fig. 6(a) and 6(b) are one figure, two rows of
/// its sheet. A preset `X_final` is X at final quality and replaces X in `--quality final`.
#include <filesystem>
#include <string>
#include <vector>

#include "pipelines/cli.h"

namespace tide::pipelines {

struct Figure {
    std::string id;                    ///< "maoyang2006-fig6": the paper's folder and the figure
    std::string paper;                 ///< as the presets' reference.paper gives it
    std::string figure;                ///< as the first preset's reference.figure gives it
    std::vector<std::string> presets;  ///< preview quality, in name order
    std::vector<std::string> final_presets;  ///< X_final where it exists, else X
};

/// Every figure the presets reproduce, by id.
std::vector<Figure> list_figures();

struct ReproduceOptions {
    std::string target = "all";                     ///< a figure id, a paper ("kim2000"), or "all"
    std::string quality = "preview";                ///< preview | final
    std::vector<std::string> sets;                  ///< --set overrides applied to every preset
    std::filesystem::path out = "shots/reproduce";  ///< shots and sheets go in out/<quality>/
    CommonOptions common;                           ///< threads, quiet, progress, force
};

/// The figures `target` names; ConfigError listing the ids when it names none.
std::vector<Figure> select_figures(const std::string& target);

/// Runs every selected figure's shots into out/<quality>/<preset> (each resumes, so a second
/// call only finishes what is missing), then writes out/<quality>/<id>.png (a row per preset),
/// the summary <id>.md per figure and summary.md with every figure; returns the summary's
/// path. `preview` runs each preset at its reference.preview_quality; `final` runs X_final
/// where it exists and X as authored otherwise.
std::filesystem::path reproduce(const ReproduceOptions& options);

}  // namespace tide::pipelines
