#pragma once
/// RGBA8 images and PNG files (libpng). Rows are stored top to bottom.
#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

namespace tide {

struct Image {
    int width = 0, height = 0;
    std::vector<std::uint8_t> rgba;  ///< width * height * 4 bytes

    Image() = default;
    Image(int w, int h) : width(w), height(h), rgba(std::size_t(w) * h * 4, 0) {}
    std::uint8_t* pixel(int x, int y) { return &rgba[(std::size_t(y) * width + x) * 4]; }
    const std::uint8_t* pixel(int x, int y) const {
        return &rgba[(std::size_t(y) * width + x) * 4];
    }
};

/// The image as the bytes of an 8-bit RGBA PNG file; IoError naming `what` on failure.
std::string encode_png(const Image& image, const std::string& what);
/// Writes an 8-bit RGBA PNG atomically; IoError on failure.
void write_png(const std::filesystem::path& path, const Image& image);
/// Reads any PNG as RGBA8; IoError on failure.
Image read_png(const std::filesystem::path& path);

/// One channel of an OpenEXR file: its name ("R", "albedo.G", "Z") and its values, pixel p
/// (rows top to bottom) at data[p * stride].
struct ExrChannel {
    std::string name;
    const float* data = nullptr;
    int stride = 1;
};
/// Writes 32-bit float channels as an uncompressed single-part scanline OpenEXR file,
/// atomically; IoError on failure (also for no channels or a name given twice).
void write_exr(const std::filesystem::path& path, int width, int height,
               std::vector<ExrChannel> channels);
/// Linear RGB floats (rows top to bottom, width * height * 3) as channels R, G, B.
void write_exr(const std::filesystem::path& path, int width, int height, const float* rgb);

/// Image comparison for regression tests: the share of pixels whose largest channel
/// difference exceeds `threshold` (0-255), and the largest difference seen.
struct ImageDifference {
    std::size_t pixels_above = 0;
    double fraction_above = 0;
    int max_difference = 0;
};
ImageDifference compare_images(const Image& a, const Image& b, int threshold);

}  // namespace tide
