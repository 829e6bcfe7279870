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

/// One pixel's camera samples: its own random stream (so the image does not depend on how
/// tiles are scheduled), stratified positions on the film, lens points, and shutter times.
class PixelSamples {
  public:
    PixelSamples() = default;
    PixelSamples(std::uint64_t seed, const LinearImage& film, int x, int y, int samples)
        : x_(x),
          y_(y),
          sx_(int(std::ceil(std::sqrt(double(samples))))),
          sy_((samples + sx_ - 1) / sx_),
          rng_(seed, std::size_t(y) * std::size_t(film.width) + std::size_t(x)),
          // The shutter's times: a golden-ratio sequence from a per-pixel offset, drawn
          // apart from the pixel's stream (a scene at rest renders as with the shutter
          // shut) and not tied to the strata of the film (no pattern of time over the
          // pixel).
          time_offset_(
              float(mix(seed ^ (0xD1B54A32D192ED03ULL *
                                (std::size_t(y) * std::size_t(film.width) + std::size_t(x) + 1))) >>
                    40) *
              0x1p-24f) {}

    /// The camera ray of sample s: one jittered point in each cell of an sx * sy grid.
    embree::Ray ray(const embree::PathTracer& tracer, int s) {
        const float fx = (float(s % sx_) + rng_.uniform()) / float(sx_);
        const float fy = (float(s / sx_) + rng_.uniform()) / float(sy_);
        const float lu = rng_.uniform(), lv = rng_.uniform();
        float time = time_offset_ + 0.61803398875f * float(s);
        time -= std::floor(time);
        return tracer.camera_ray(float(x_) + fx, float(y_) + fy, lu, lv, time);
    }
    /// The sample whose stratum holds the pixel's centre (it gives the depth and object).
    int centre(int samples) const { return std::min(samples - 1, (sy_ / 2) * sx_ + sx_ / 2); }
    embree::Rng& rng() { return rng_; }

  private:
    int x_ = 0, y_ = 0, sx_ = 1, sy_ = 1;
    embree::Rng rng_;
    float time_offset_ = 0;
};

/// What a pixel's samples add up to: radiance, and for the feature layers the guides and
/// the spreads of luminance, albedo and normal.
struct PixelSums {
    Vec3f radiance = Vec3f::Zero(), albedo = Vec3f::Zero(), normal = Vec3f::Zero();
    double luminance = 0, squares = 0;
    float albedo_squares = 0, normal_squares = 0;
    embree::PathFeatures at_centre;
};

/// The variance of a mean of n samples from their sum and sum of squares: the samples'
/// spread over n - 1, over n.
double variance_of_mean(double squares, double sum_squared, int n) {
    return n > 1 ? std::max(0.0, squares / n - sum_squared / (double(n) * n)) / (n - 1) : 0.0;
}

/// A pixel's n samples into its feature layers: means, the centre sample's, and spreads.
void write_layers(const PixelSums& p, int n, std::size_t pixel, FeatureLayers& layers) {
    const float norm = p.normal.norm();
    for (std::size_t c = 0; c < 3; ++c) {
        layers.albedo[pixel * 3 + c] = p.albedo[int(c)] / float(n);
        layers.normal[pixel * 3 + c] = norm > 0 ? p.normal[int(c)] / norm : 0.0f;
    }
    layers.depth[pixel] = p.at_centre.depth;
    layers.object_id[pixel] = float(p.at_centre.object);
    layers.motion[pixel * 2] = p.at_centre.motion.x();
    layers.motion[pixel * 2 + 1] = p.at_centre.motion.y();
    layers.variance[pixel] = float(variance_of_mean(p.squares, p.luminance * p.luminance, n));
    layers.albedo_variance[pixel] =
        float(variance_of_mean(p.albedo_squares, p.albedo.squaredNorm(), n));
    layers.normal_variance[pixel] =
        float(variance_of_mean(p.normal_squares, p.normal.squaredNorm(), n));
}

/// Path traces one tile into the linear film, pixel by pixel.
void render_path_tile(const embree::PathTracer& tracer, const RenderSettings& settings,
                      std::uint64_t seed, const tbb::blocked_range2d<int>& tile, LinearImage& film,
                      FeatureLayers* layers, embree::TraceStats& stats) {
    const int n = settings.samples;
    for (int y = tile.rows().begin(); y != tile.rows().end(); ++y)
        for (int x = tile.cols().begin(); x != tile.cols().end(); ++x) {
            PixelSamples samples(seed, film, x, y, n);
            const int centre = samples.centre(n);
            PixelSums sums;
            for (int s = 0; s < n; ++s) {
                embree::PathFeatures seen;
                Vec3f L = tracer.radiance(samples.ray(tracer, s), samples.rng(), stats,
                                          layers ? &seen : nullptr);
                if (!L.allFinite()) ++stats.bad_samples, L = Vec3f::Zero();
                sums.radiance += L;
                if (!layers) continue;
                const double l = 0.2126 * L.x() + 0.7152 * L.y() + 0.0722 * L.z();
                sums.luminance += l, sums.squares += l * l;
                sums.albedo += seen.albedo, sums.normal += seen.normal;
                sums.albedo_squares += seen.albedo.squaredNorm();
                sums.normal_squares += seen.normal.squaredNorm();
                if (s == centre) sums.at_centre = seen;
            }
            const std::size_t pixel = std::size_t(y) * std::size_t(film.width) + std::size_t(x);
            for (std::size_t c = 0; c < 3; ++c)
                film.rgb[pixel * 3 + c] = sums.radiance[int(c)] / float(n);
            if (layers) write_layers(sums, n, pixel, *layers);
        }
}

/// The clay view of one tile: 4 x 4 blocks of pixels, each sample of a block's pixels traced
/// as one coherent packet of 16 camera rays.
void render_clay_tile(const embree::PathTracer& tracer, const RenderSettings& settings,
                      std::uint64_t seed, const tbb::blocked_range2d<int>& tile, LinearImage& film,
                      embree::TraceStats& stats) {
    const int n = settings.samples;
    for (int y0 = tile.rows().begin(); y0 < tile.rows().end(); y0 += 4)
        for (int x0 = tile.cols().begin(); x0 < tile.cols().end(); x0 += 4) {
            PixelSamples pixels[16];
            bool active[16];
            for (int i = 0; i < 16; ++i) {
                const int x = x0 + i % 4, y = y0 + i / 4;
                active[i] = x < tile.cols().end() && y < tile.rows().end();
                if (active[i]) pixels[i] = PixelSamples(seed, film, x, y, n);
            }
            Vec3f sum[16];
            for (Vec3f& v : sum) v = Vec3f::Zero();
            for (int s = 0; s < n; ++s) {
                embree::Ray rays[16];
                for (int i = 0; i < 16; ++i)
                    if (active[i]) rays[i] = pixels[i].ray(tracer, s);
                Vec3f L[16];
                tracer.preview16(rays, active, L, stats);
                for (int i = 0; i < 16; ++i)
                    if (active[i]) sum[i] += L[i];
            }
            for (int i = 0; i < 16; ++i) {
                if (!active[i]) continue;
                const std::size_t pixel =
                    std::size_t(y0 + i / 4) * std::size_t(film.width) + std::size_t(x0 + i % 4);
                for (std::size_t c = 0; c < 3; ++c)
                    film.rgb[pixel * 3 + c] = sum[i][int(c)] / float(n);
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
                          if (settings.path_trace)
                              render_path_tile(tracer, settings, seed, tile, linear_,
                                               features ? &features_ : nullptr, stats);
                          else
                              render_clay_tile(tracer, settings, seed, tile, linear_, stats);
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
