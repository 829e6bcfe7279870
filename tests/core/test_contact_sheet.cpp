// Contact sheets: the built-in font, resizing and the tiled layout.
#include <gtest/gtest.h>

#include "core/contact_sheet.h"

namespace tide {
namespace {

int inked(const Image& image) {
    int n = 0;
    for (int y = 0; y < image.height; ++y)
        for (int x = 0; x < image.width; ++x) n += image.pixel(x, y)[0] > 128;
    return n;
}

TEST(ContactSheet, TextInksItsGlyphsAtTheGivenScale) {
    Image img(40, 20);
    draw_text(img, 1, 1, "I", 2, {255, 255, 255, 255});
    EXPECT_EQ(inked(img), 11 * 4);  // the I's 11 pixels, each 2x2
    Image lower(40, 20), upper(40, 20);
    draw_text(lower, 0, 0, "sweep 1", 1, {255, 255, 255, 255});
    draw_text(upper, 0, 0, "SWEEP 1", 1, {255, 255, 255, 255});
    EXPECT_EQ(lower.rgba, upper.rgba);  // lower case is drawn as upper case
    EXPECT_EQ(text_width("AB", 3), (2 * 6 - 1) * 3);
    // Clipped at the border, never out of bounds.
    draw_text(img, 38, 15, "WWW", 4, {255, 255, 255, 255});
}

TEST(ContactSheet, ShrinkingAveragesTheCoveredPixels) {
    Image img(2, 2);
    for (int i = 0; i < 4; ++i) img.pixel(i % 2, i / 2)[0] = std::uint8_t(i * 60);
    Image one = resize_to_width(img, 1);
    ASSERT_EQ(one.width, 1);
    ASSERT_EQ(one.height, 1);
    EXPECT_EQ(one.pixel(0, 0)[0], (0 + 60 + 120 + 180) / 4);
    EXPECT_EQ(resize_to_width(Image(100, 50), 40).height, 20);
}

TEST(ContactSheet, RowsOfFramesAreTiledWithLabels) {
    Image frame(64, 32);
    for (auto& v : frame.rgba) v = 200;
    std::vector<SheetRow> rows = {{"A=1", {frame, frame, frame}, {"F 1", "F 2", "F 3"}},
                                  {"A=2", {frame}, {}}};
    Image sheet = contact_sheet(rows, 32);
    EXPECT_EQ(sheet.width, 6 + 3 * (32 + 6));
    EXPECT_EQ(sheet.height, 6 + 2 * (7 * 2 + 12 + 16 + 6));
    // The first frame's cell is bright; the gap beside it is the dark background.
    const int cell_top = 6 + 7 * 2 + 12;
    EXPECT_GT(sheet.pixel(6 + 28, cell_top + 14)[0], 150);  // below the caption
    EXPECT_LT(sheet.pixel(6 + 32 + 3, cell_top + 14)[0], 40);
}

}  // namespace
}  // namespace tide
