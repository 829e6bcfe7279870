#pragma once
/// Contact sheets: frames tiled in rows with captions, for comparing shots and variants at a
/// glance. Text is a built-in 5x7 pixel font, so sheets need no font files.
#include <array>
#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

#include "core/image.h"

namespace tide {

using Rgba = std::array<std::uint8_t, 4>;

/// Draws `text` with its top-left corner at (x, y), each font pixel `scale` pixels wide.
/// Letters, digits and ". , : ; - + = _ / ( ) [ ] % #" are drawn (lower case as upper case);
/// anything else as a blank. Clipped to the image.
void draw_text(Image& image, int x, int y, const std::string& text, int scale, Rgba color);
/// Width in pixels of `text` as draw_text draws it.
int text_width(const std::string& text, int scale);

/// `image` scaled to `width` pixels wide (area average when shrinking), aspect kept.
Image resize_to_width(const Image& image, int width);

struct SheetRow {
    std::string label;                  ///< drawn above the row
    std::vector<Image> frames;          ///< tiled left to right
    std::vector<std::string> captions;  ///< one per frame, drawn on it (may be empty)
};

/// A row of up to `columns` frames spread evenly over the frame_NNNN.png files in
/// `render_dir` (the first and the last included), each captioned with its number; no frames
/// when none is there. `rendered` (optional) receives how many frames the folder holds.
SheetRow rendered_frames_row(const std::filesystem::path& render_dir, int columns,
                             int* rendered_count = nullptr);

/// The rows stacked top to bottom on a dark background, every frame scaled to `cell_width`.
Image contact_sheet(const std::vector<SheetRow>& rows, int cell_width);

}  // namespace tide
