#include "core/image.h"

#include <png.h>

#include <algorithm>
#include <cstdlib>
#include <memory>
#include <sstream>

#include "core/error.h"
#include "core/files.h"

namespace tide {

std::string encode_png(const Image& image, const std::string& what) {
    if (image.width <= 0 || image.height <= 0 ||
        image.rgba.size() != std::size_t(image.width) * image.height * 4)
        throw IoError(what + ": cannot write an empty or malformed image");
    png_image png{};
    png.version = PNG_IMAGE_VERSION;
    png.width = png_uint_32(image.width);
    png.height = png_uint_32(image.height);
    png.format = PNG_FORMAT_RGBA;
    png_alloc_size_t size = 0;
    if (!png_image_write_to_memory(&png, nullptr, &size, 0, image.rgba.data(), 0, nullptr))
        throw IoError(what + ": PNG encoding failed: " + png.message);
    std::string buffer(size, '\0');
    if (!png_image_write_to_memory(&png, buffer.data(), &size, 0, image.rgba.data(), 0, nullptr))
        throw IoError(what + ": PNG encoding failed: " + png.message);
    buffer.resize(size);
    return buffer;
}

void write_png(const std::filesystem::path& path, const Image& image) {
    const std::string bytes = encode_png(image, path.string());
    write_file_atomic(
        path, [&](std::ostream& out) { out.write(bytes.data(), std::streamsize(bytes.size())); });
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

namespace {

/// Little-endian scalar appended to an OpenEXR byte stream.
template <class T>
void put(std::string& out, T value) {
    out.append(reinterpret_cast<const char*>(&value), sizeof value);
}

void put_attribute(std::string& out, const char* name, const char* type, const std::string& v) {
    out += name;
    out += '\0';
    out += type;
    out += '\0';
    put(out, std::int32_t(v.size()));
    out += v;
}

}  // namespace

void write_exr(const std::filesystem::path& path, int width, int height,
               std::vector<ExrChannel> channels) {
    if (width <= 0 || height <= 0) throw IoError(path.string() + ": cannot write an empty image");
    if (channels.empty()) throw IoError(path.string() + ": an EXR file needs a channel");
    // OpenEXR 2 single-part scanline file, uncompressed, 32-bit float channels, listed and
    // stored in alphabetical order as the format requires.
    std::sort(channels.begin(), channels.end(),
              [](const ExrChannel& a, const ExrChannel& b) { return a.name < b.name; });
    for (std::size_t c = 1; c < channels.size(); ++c)
        if (channels[c].name == channels[c - 1].name)
            throw IoError(path.string() + ": channel '" + channels[c].name + "' given twice");
    std::string out;
    put(out, std::int32_t(20000630));  // magic
    put(out, std::int32_t(2));         // version 2, no flags
    std::string list;
    for (const ExrChannel& c : channels) {
        list += c.name;
        list += '\0';
        put(list, std::int32_t(2));  // FLOAT
        put(list, std::uint8_t(0));  // pLinear
        list.append(3, '\0');        // reserved
        put(list, std::int32_t(1));  // x sampling
        put(list, std::int32_t(1));  // y sampling
    }
    list += '\0';
    put_attribute(out, "channels", "chlist", list);
    put_attribute(out, "compression", "compression", std::string(1, '\0'));
    std::string window;
    for (std::int32_t v : {0, 0, width - 1, height - 1}) put(window, v);
    put_attribute(out, "dataWindow", "box2i", window);
    put_attribute(out, "displayWindow", "box2i", window);
    put_attribute(out, "lineOrder", "lineOrder", std::string(1, '\0'));  // increasing y
    std::string one;
    put(one, 1.0f);
    put_attribute(out, "pixelAspectRatio", "float", one);
    std::string center;
    put(center, 0.0f);
    put(center, 0.0f);
    put_attribute(out, "screenWindowCenter", "v2f", center);
    put_attribute(out, "screenWindowWidth", "float", one);
    out += '\0';  // end of header
    const std::size_t line_bytes = std::size_t(width) * channels.size() * sizeof(float);
    const std::size_t table_end = out.size() + std::size_t(height) * sizeof(std::uint64_t);
    for (int y = 0; y < height; ++y)
        put(out, std::uint64_t(table_end + std::size_t(y) * (8 + line_bytes)));
    for (int y = 0; y < height; ++y) {
        put(out, std::int32_t(y));
        put(out, std::int32_t(line_bytes));
        for (const ExrChannel& c : channels)
            for (int x = 0; x < width; ++x)
                put(out, c.data[(std::size_t(y) * std::size_t(width) + std::size_t(x)) *
                                std::size_t(c.stride)]);
    }
    write_file_atomic(path,
                      [&](std::ostream& s) { s.write(out.data(), std::streamsize(out.size())); });
}

void write_exr(const std::filesystem::path& path, int width, int height, const float* rgb) {
    write_exr(path, width, height, {{"R", rgb, 3}, {"G", rgb + 1, 3}, {"B", rgb + 2, 3}});
}

}  // namespace tide
