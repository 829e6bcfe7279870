#include "core/contact_sheet.h"

#include <algorithm>
#include <cctype>
#include <map>

#include "core/files.h"

namespace tide {
namespace {

constexpr int kGlyphW = 5, kGlyphH = 7, kAdvance = 6;

/// 5x7 glyphs, one string of 7 rows of 5 columns each ('#' = ink).
const std::map<char, const char*>& glyphs() {
    static const std::map<char, const char*> g = {
        {'A', " ### #   ##   #######   ##   ##   #"}, {'B', "#### #   ##   ##### #   ##   ##### "},
        {'C', " ### #   ##    #    #    #   # ### "}, {'D', "#### #   ##   ##   ##   ##   ##### "},
        {'E', "######    #    #### #    #    #####"}, {'F', "######    #    #### #    #    #    "},
        {'G', " ### #   ##    # ####   ##   # ####"}, {'H', "#   ##   ##   #######   ##   ##   #"},
        {'I', " ###   #    #    #    #    #   ### "}, {'J', "  ###   #    #    # #  # #  #  ##  "},
        {'K', "#   ##  # # #  ##   # #  #  # #   #"}, {'L', "#    #    #    #    #    #    #####"},
        {'M', "#   ### ### # ##   ##   ##   ##   #"}, {'N', "#   ###  ## # ##  ###   ##   ##   #"},
        {'O', " ### #   ##   ##   ##   ##   # ### "}, {'P', "#### #   ##   ##### #    #    #    "},
        {'Q', " ### #   ##   ##   ## # ##  #  ## #"}, {'R', "#### #   ##   ##### # #  #  # #   #"},
        {'S', " #####    #     ###     #    ##### "}, {'T', "#####  #    #    #    #    #    #  "},
        {'U', "#   ##   ##   ##   ##   ##   # ### "}, {'V', "#   ##   ##   ##   ##   # # #   #  "},
        {'W', "#   ##   ##   ##   ## # ## # # # # "}, {'X', "#   ##   # # #   #   # # #   ##   #"},
        {'Y', "#   ##   # # #   #    #    #    #  "}, {'Z', "#####    #   #   #   #   #    #####"},
        {'0', " ### #   ##  ### # ###  ##   # ### "}, {'1', "  #   ##    #    #    #    #   ### "},
        {'2', " ### #   #    #  ##  #   #    #####"}, {'3', " ### #   #    #  ##     ##   # ### "},
        {'4', "   #   ##  # # #  #######   #    # "}, {'5', "######    ####     #    ##   # ### "},
        {'6', "  ##  #   #    #### #   ##   # ### "}, {'7', "#####    #   #   #   #    #    #   "},
        {'8', " ### #   ##   # ### #   ##   # ### "}, {'9', " ### #   ##   # ####    #   #  ##  "},
        {'.', "                          ##   ##  "}, {',', "                     ##   ##   #   "},
        {':', "      ##   ##        ##   ##       "}, {';', "      ##   ##        ##   ##   #   "},
        {'-', "               #####               "}, {'+', "       #    #  #####  #    #       "},
        {'=', "          #####     #####          "}, {'_', "                              #####"},
        {'/', "    #   #    #   #   #    #   #    "}, {'(', "   #   #   #    #    #     #     # "},
        {')', " #     #     #    #    #   #   #   "}, {'[', "  ###  #    #    #    #    #    ###"},
        {']', "###    #    #    #    #    #  ###  "}, {'%', "##   ##  #   #   #   #   #  ##   ##"},
        {'#', " # #  # # ##### # # ##### # #  # # "},
    };
    return g;
}

void blend(Image& image, int x, int y, Rgba c) {
    if (x < 0 || y < 0 || x >= image.width || y >= image.height) return;
    std::uint8_t* p = image.pixel(x, y);
    for (int k = 0; k < 4; ++k)
        p[k] = k == 3 ? 255 : std::uint8_t((p[k] * (255 - c[3]) + c[k] * c[3]) / 255);
}

void fill(Image& image, int x0, int y0, int w, int h, Rgba c) {
    for (int y = y0; y < y0 + h; ++y)
        for (int x = x0; x < x0 + w; ++x) blend(image, x, y, c);
}

}  // namespace

int text_width(const std::string& text, int scale) {
    return text.empty() ? 0 : (int(text.size()) * kAdvance - 1) * scale;
}

void draw_text(Image& image, int x, int y, const std::string& text, int scale, Rgba color) {
    for (std::size_t i = 0; i < text.size(); ++i) {
        auto it = glyphs().find(char(std::toupper(static_cast<unsigned char>(text[i]))));
        if (it == glyphs().end()) continue;
        for (int row = 0; row < kGlyphH; ++row)
            for (int col = 0; col < kGlyphW; ++col)
                if (it->second[row * kGlyphW + col] == '#')
                    fill(image, x + (int(i) * kAdvance + col) * scale, y + row * scale, scale,
                         scale, color);
    }
}

Image resize_to_width(const Image& image, int width) {
    if (image.width == 0 || width <= 0) return {};
    const int height = std::max(1, int(double(image.height) * width / image.width + 0.5));
    Image out(width, height);
    const double sx = double(image.width) / width, sy = double(image.height) / height;
    for (int y = 0; y < height; ++y)
        for (int x = 0; x < width; ++x) {
            // Average the source pixels the target pixel covers (at least the nearest one).
            const int x0 = int(x * sx), y0 = int(y * sy);
            const int x1 = std::max(x0 + 1, int((x + 1) * sx)),
                      y1 = std::max(y0 + 1, int((y + 1) * sy));
            unsigned sum[4] = {0, 0, 0, 0}, n = 0;
            for (int v = y0; v < std::min(y1, image.height); ++v)
                for (int u = x0; u < std::min(x1, image.width); ++u, ++n)
                    for (int k = 0; k < 4; ++k) sum[k] += image.pixel(u, v)[k];
            for (int k = 0; k < 4; ++k) out.pixel(x, y)[k] = std::uint8_t(sum[k] / std::max(n, 1u));
        }
    return out;
}

Image contact_sheet(const std::vector<SheetRow>& rows, int cell_width) {
    constexpr int kGap = 6, kScale = 2, kLabel = kGlyphH * kScale + 2 * kGap;
    int columns = 0, cell_height = 0;
    std::vector<std::vector<Image>> cells;
    for (const auto& row : rows) {
        cells.emplace_back();
        for (const auto& f : row.frames) {
            cells.back().push_back(resize_to_width(f, cell_width));
            cell_height = std::max(cell_height, cells.back().back().height);
        }
        columns = std::max(columns, int(row.frames.size()));
    }
    int width = kGap + columns * (cell_width + kGap);
    for (const auto& row : rows) width = std::max(width, 2 * kGap + text_width(row.label, kScale));
    const int height = kGap + int(rows.size()) * (kLabel + cell_height + kGap);
    Image sheet(width, std::max(height, 1));
    fill(sheet, 0, 0, sheet.width, sheet.height, {24, 24, 28, 255});
    const Rgba ink = {235, 235, 235, 255};
    for (std::size_t r = 0; r < rows.size(); ++r) {
        const int top = kGap + int(r) * (kLabel + cell_height + kGap);
        draw_text(sheet, kGap, top + kGap, rows[r].label, kScale, ink);
        for (std::size_t c = 0; c < cells[r].size(); ++c) {
            const Image& cell = cells[r][c];
            const int x0 = kGap + int(c) * (cell_width + kGap), y0 = top + kLabel;
            for (int y = 0; y < cell.height; ++y)
                for (int x = 0; x < cell.width; ++x) {
                    const std::uint8_t* p = cell.pixel(x, y);
                    blend(sheet, x0 + x, y0 + y, {p[0], p[1], p[2], p[3]});
                }
            if (c < rows[r].captions.size() && !rows[r].captions[c].empty()) {
                const std::string& cap = rows[r].captions[c];
                fill(sheet, x0, y0, text_width(cap, 1) + 6, kGlyphH + 6, {0, 0, 0, 160});
                draw_text(sheet, x0 + 3, y0 + 3, cap, 1, ink);
            }
        }
    }
    return sheet;
}

SheetRow rendered_frames_row(const std::filesystem::path& render_dir, int columns,
                             int* rendered_count) {
    std::vector<int> rendered;
    std::error_code ec;
    for (const auto& e : std::filesystem::directory_iterator(render_dir, ec)) {
        const std::string name = e.path().filename().string();
        if (name.size() == 14 && name.rfind("frame_", 0) == 0 && e.path().extension() == ".png" &&
            name.find_first_not_of("0123456789", 6) == 10)
            rendered.push_back(std::stoi(name.substr(6, 4)));
    }
    std::sort(rendered.begin(), rendered.end());
    if (rendered_count) *rendered_count = int(rendered.size());
    SheetRow row;
    const int n = int(rendered.size()), shown = std::min(columns, n);
    for (int k = 0; k < shown; ++k) {
        const int f = rendered[std::size_t(shown > 1 ? k * (n - 1) / (shown - 1) : 0)];
        row.frames.push_back(read_png(frame_path(render_dir, "frame", f, "png")));
        row.captions.push_back("f " + std::to_string(f));
    }
    return row;
}

}  // namespace tide
