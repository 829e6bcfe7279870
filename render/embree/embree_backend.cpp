#include "render/embree/embree_backend.h"

#include <pmmintrin.h>
#include <tbb/blocked_range2d.h>
#include <tbb/parallel_for.h>
#include <xmmintrin.h>

#include <algorithm>
#include <array>
#include <atomic>
#include <cmath>

#include "core/timer.h"
#include "render/denoise.h"
#include "render/embree/path_tracer.h"

namespace tide::render {
namespace {

constexpr int kTile = 16;

/// SplitMix64: decorrelates the seed and the pixel index into a PCG stream.
std::uint64_t mix(std::uint64_t x) {
    x += 0x9E3779B97F4A7C15ULL;
    x = (x ^ (x >> 30)) * 0xBF58476D1CE4E5B9ULL;
    x = (x ^ (x >> 27)) * 0x94D049BB133111EBULL;
    return x ^ (x >> 31);
}

float srgb_encode(float c) {
    return c <= 0.0031308f ? 12.92f * c : 1.055f * std::pow(c, 1 / 2.4f) - 0.055f;
}

}  // namespace

namespace {

/// The sRGB encoding of [0, 1] in 65536 steps: a step moves the output by at most 0.05/255,
/// and the table replaces a pow per channel (a tenth of a clay frame).
const std::array<std::uint8_t, 65536>& srgb_table() {
    static const auto table = [] {
        std::array<std::uint8_t, 65536> t{};
        for (std::size_t i = 0; i < t.size(); ++i)
            t[i] = std::uint8_t(std::lround(255 * srgb_encode(float(i) / 65535.0f)));
        return t;
    }();
    return table;
}

}  // namespace

ToneCurve::ToneCurve(const RenderSettings& settings)
    : filmic_(settings.tone_map == ToneMap::filmic), scale_(std::exp2(float(settings.exposure))) {}

std::uint8_t ToneCurve::operator()(float linear) const {
    float x = std::max(0.0f, linear) * scale_;
    if (filmic_) x = (x * (2.51f * x + 0.03f)) / (x * (2.43f * x + 0.59f) + 0.14f);
    x = std::clamp(x, 0.0f, 1.0f);
    return srgb_table()[std::size_t(x * 65535.0f + 0.5f)];
}

namespace {

/// Renders one tile into the linear film: eight pixels of a row at a time, a coherent packet
/// for the clay view; the path tracer follows each path on its own. Every pixel has its own
/// random stream, so the image does not depend on how tiles are scheduled.
void render_tile(const embree::PathTracer& tracer, const RenderSettings& settings,
                 std::uint64_t seed, const tbb::blocked_range2d<int>& tile, LinearImage& film,
                 FeatureLayers* layers, embree::TraceStats& stats) {
    const int n = settings.samples;
    const int sx = int(std::ceil(std::sqrt(double(n))));
    const int sy = (n + sx - 1) / sx;
    // The sample whose stratum holds the pixel's centre gives its depth and object.
    const int centre = std::min(n - 1, (sy / 2) * sx + sx / 2);
    const bool path = settings.path_trace;
    const bool features = layers && path;
    for (int y = tile.rows().begin(); y != tile.rows().end(); ++y)
        for (int x0 = tile.cols().begin(); x0 < tile.cols().end(); x0 += 8) {
            std::array<embree::Rng, 8> rng;
            bool active[8];
            Vec3f sum[8], albedo[8], normal[8];
            double luminance[8], squares[8];
            float albedo_squares[8], normal_squares[8];
            embree::PathFeatures at_centre[8], seen[8];

            for (int i = 0; i < 8; ++i) {
                active[i] = x0 + i < tile.cols().end();
                rng[std::size_t(i)] = embree::Rng(
                    seed, std::size_t(y) * std::size_t(film.width) + std::size_t(x0 + i));
                sum[i] = albedo[i] = normal[i] = Vec3f::Zero();
                luminance[i] = squares[i] = 0;
                albedo_squares[i] = normal_squares[i] = 0;
            }
            // The shutter's times: a golden-ratio sequence from a per-pixel offset, drawn
            // apart from the pixel's stream (a scene at rest renders as with the shutter
            // shut) and not tied to the strata of the film (no pattern of time over the
            // pixel).
            float time_offset[8];
            for (int i = 0; i < 8; ++i)
                time_offset[i] = float(mix(seed ^ (0xD1B54A32D192ED03ULL *
                                                   (std::size_t(y) * std::size_t(film.width) +
                                                    std::size_t(x0 + i) + 1))) >>
                                       40) *
                                 0x1p-24f;
            for (int s = 0; s < n; ++s) {
                embree::Ray rays[8];
                for (int i = 0; i < 8; ++i) {
                    if (!active[i]) continue;
                    // Stratified: one jittered sample in each cell of an sx * sy grid.
                    embree::Rng& r = rng[std::size_t(i)];
                    const float fx = (float(s % sx) + r.uniform()) / float(sx);
                    const float fy = (float(s / sx) + r.uniform()) / float(sy);
                    const float lu = r.uniform(), lv = r.uniform();
                    float time = time_offset[i] + 0.61803398875f * float(s);
                    time -= std::floor(time);
                    rays[i] = tracer.camera_ray(float(x0 + i) + fx, float(y) + fy, lu, lv, time);
                }
                Vec3f L[8];
                if (path) {
                    for (int i = 0; i < 8; ++i) {
                        if (!active[i]) continue;
                        seen[i] = {};
                        L[i] = tracer.radiance(rays[i], rng[std::size_t(i)], stats,
                                               features ? &seen[i] : nullptr);
                    }
                } else {
                    tracer.preview8(rays, active, L, stats);
                }
                for (int i = 0; i < 8; ++i) {
                    if (!active[i]) continue;
                    if (L[i].allFinite())
                        sum[i] += L[i];
                    else
                        ++stats.bad_samples, L[i] = Vec3f::Zero();
                    if (!features) continue;
                    const double l = 0.2126 * L[i].x() + 0.7152 * L[i].y() + 0.0722 * L[i].z();
                    luminance[i] += l, squares[i] += l * l;
                    albedo[i] += seen[i].albedo, normal[i] += seen[i].normal;
                    albedo_squares[i] += seen[i].albedo.squaredNorm();
                    normal_squares[i] += seen[i].normal.squaredNorm();
                    if (s == centre) at_centre[i] = seen[i];
                }
            }
            for (int i = 0; i < 8; ++i) {
                if (!active[i]) continue;
                const std::size_t pixel =
                    std::size_t(y) * std::size_t(film.width) + std::size_t(x0 + i);
                for (int c = 0; c < 3; ++c)
                    film.rgb[pixel * 3 + std::size_t(c)] = sum[i][c] / float(n);
                if (!features) continue;
                const float norm = normal[i].norm();

                for (int c = 0; c < 3; ++c) {
                    layers->albedo[pixel * 3 + std::size_t(c)] = albedo[i][c] / float(n);
                    layers->normal[pixel * 3 + std::size_t(c)] =
                        norm > 0 ? normal[i][c] / norm : 0.0f;
                }
                layers->depth[pixel] = at_centre[i].depth;
                layers->object_id[pixel] = float(at_centre[i].object);
                layers->motion[pixel * 2] = at_centre[i].motion.x();
                layers->motion[pixel * 2 + 1] = at_centre[i].motion.y();
                // The variance of the pixel's mean: the samples' spread over n - 1, over n.
                const double mean = luminance[i] / n;
                layers->variance[pixel] =
                    n > 1 ? float(std::max(0.0, squares[i] / n - mean * mean) / (n - 1)) : 0.0f;
                // The guides' own: E|f|^2 - |E f|^2 over n - 1, over n.
                auto spread = [n](float squares, const Vec3f& sum) {
                    const float mean_squared = sum.squaredNorm() / float(n * n);
                    return n > 1 ? std::max(0.0f, squares / float(n) - mean_squared) / float(n - 1)
                                 : 0.0f;
                };
                layers->albedo_variance[pixel] = spread(albedo_squares[i], albedo[i]);
                layers->normal_variance[pixel] = spread(normal_squares[i], normal[i]);
            }
        }
}

/// The film's tile through the tone curve into the 8-bit image.
void tone_map_tile(const ToneCurve& curve, const tbb::blocked_range2d<int>& tile,
                   const LinearImage& film, Image& image) {
    for (int y = tile.rows().begin(); y != tile.rows().end(); ++y)
        for (int x = tile.cols().begin(); x != tile.cols().end(); ++x) {
            const std::size_t p = std::size_t(y) * std::size_t(film.width) + std::size_t(x);
            for (std::size_t c = 0; c < 3; ++c) image.rgba[p * 4 + c] = curve(film.rgb[p * 3 + c]);
            image.rgba[p * 4 + 3] = 255;
        }
}

}  // namespace

Image EmbreeBackend::render(const RenderScene& scene, const RenderSettings& settings) {
    Timer timer;
    const embree::PathTracer tracer(scene, settings);
    const int W = settings.width, H = settings.height;
    linear_.width = W;
    linear_.height = H;
    linear_.rgb.resize(std::size_t(W) * H * 3);  // every pixel is written below
    const bool features = (settings.features || settings.denoise) && settings.path_trace;
    const std::size_t pixels = std::size_t(W) * std::size_t(H);
    features_ = {};
    if (features) {
        features_.albedo.resize(3 * pixels), features_.normal.resize(3 * pixels);
        features_.depth.resize(pixels), features_.object_id.resize(pixels);
        features_.motion.resize(2 * pixels);
        features_.variance.resize(pixels);
        features_.albedo_variance.resize(pixels), features_.normal_variance.resize(pixels);
    }
    const bool denoised = settings.denoise && features;
    Image image(W, H);
    std::atomic<std::uint64_t> rays{0}, bad{0};
    const std::uint64_t seed = mix(settings.seed);
    const ToneCurve curve(settings);
    tbb::parallel_for(tbb::blocked_range2d<int>(0, H, kTile, 0, W, kTile),
                      [&](const tbb::blocked_range2d<int>& tile) {
                          // Denormals flushed on every worker, as Embree recommends.
                          _MM_SET_FLUSH_ZERO_MODE(_MM_FLUSH_ZERO_ON);
                          _MM_SET_DENORMALS_ZERO_MODE(_MM_DENORMALS_ZERO_ON);
                          embree::TraceStats stats;
                          render_tile(tracer, settings, seed, tile, linear_,
                                      features ? &features_ : nullptr, stats);
                          if (!denoised) tone_map_tile(curve, tile, linear_, image);
                          rays += stats.rays;
                          bad += stats.bad_samples;
                      });
    double denoise_seconds = 0;
    if (denoised) {
        Timer filter;
        denoise(linear_, features_, settings.samples);
        tbb::parallel_for(tbb::blocked_range2d<int>(0, H, kTile, 0, W, kTile),
                          [&](const tbb::blocked_range2d<int>& tile) {
                              tone_map_tile(curve, tile, linear_, image);
                          });
        denoise_seconds = filter.seconds();
    }
    const double seconds = timer.seconds();
    stats_ = {seconds, tracer.build_seconds(), rays.load(), denoise_seconds};
    char buf[160];
    std::snprintf(
        buf, sizeof buf, "%.1f s, %.2f M rays/s, BVH %.2f s%s%s", seconds,
        double(rays.load()) / seconds * 1e-6, tracer.build_seconds(),
        denoised ? (", denoised in " + std::to_string(int(denoise_seconds * 1000)) + " ms").c_str()
                 : "",
        bad.load() ? (", " + std::to_string(bad.load()) + " non-finite samples dropped").c_str()
                   : "");
    summary_ = buf;
    return image;
}

}  // namespace tide::render
