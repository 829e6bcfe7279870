#include "core/image.h"

#include <png.h>

#include <cstdlib>
#include <memory>
#include <sstream>

#include "core/error.h"
#include "core/files.h"

namespace tide {

void write_png(const std::filesystem::path& path, const Image& image) {
    if (image.width <= 0 || image.height <= 0 ||
        image.rgba.size() != std::size_t(image.width) * image.height * 4)
        throw IoError(path.string() + ": cannot write an empty or malformed image");
    png_image png{};
    png.version = PNG_IMAGE_VERSION;
    png.width = png_uint_32(image.width);
    png.height = png_uint_32(image.height);
    png.format = PNG_FORMAT_RGBA;
    png_alloc_size_t size = 0;
    if (!png_image_write_to_memory(&png, nullptr, &size, 0, image.rgba.data(), 0, nullptr))
        throw IoError(path.string() + ": PNG encoding failed: " + png.message);
    std::vector<char> buffer(size);
    if (!png_image_write_to_memory(&png, buffer.data(), &size, 0, image.rgba.data(), 0, nullptr))
        throw IoError(path.string() + ": PNG encoding failed: " + png.message);
    write_file_atomic(path,
                      [&](std::ostream& out) { out.write(buffer.data(), std::streamsize(size)); });
}

Image read_png(const std::filesystem::path& path) {
    png_image png{};
    png.version = PNG_IMAGE_VERSION;
    if (!png_image_begin_read_from_file(&png, path.c_str()))
        throw IoError(path.string() + ": cannot read PNG: " + png.message);
    png.format = PNG_FORMAT_RGBA;
    Image image(int(png.width), int(png.height));
    if (!png_image_finish_read(&png, nullptr, image.rgba.data(), 0, nullptr)) {
        png_image_free(&png);
        throw IoError(path.string() + ": cannot decode PNG: " + png.message);
    }
    return image;
}

ImageDifference compare_images(const Image& a, const Image& b, int threshold) {
    if (a.width != b.width || a.height != b.height)
        throw Error("compare_images: sizes differ (" + std::to_string(a.width) + "x" +
                    std::to_string(a.height) + " vs " + std::to_string(b.width) + "x" +
                    std::to_string(b.height) + ")");
    ImageDifference d;
    std::size_t above = 0, pixels = std::size_t(a.width) * a.height;
    for (std::size_t i = 0; i < pixels; ++i) {
        int worst = 0;
        for (int c = 0; c < 4; ++c)
            worst = std::max(worst, std::abs(int(a.rgba[i * 4 + c]) - int(b.rgba[i * 4 + c])));
        d.max_difference = std::max(d.max_difference, worst);
        if (worst > threshold) ++above;
    }
    d.pixels_above = above;
    d.fraction_above = pixels ? double(above) / double(pixels) : 0;
    return d;
}

}  // namespace tide
