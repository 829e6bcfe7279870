#include "render/embree/embree_backend.h"

#include <pmmintrin.h>
#include <tbb/blocked_range2d.h>
#include <tbb/parallel_for.h>
#include <xmmintrin.h>

#include <algorithm>
#include <atomic>
#include <cmath>

#include "core/timer.h"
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

std::uint8_t tone_map(float linear, const RenderSettings& settings) {
    float x = std::max(0.0f, linear) * std::exp2(float(settings.exposure));
    if (settings.tone_map == ToneMap::filmic)
        x = (x * (2.51f * x + 0.03f)) / (x * (2.43f * x + 0.59f) + 0.14f);
    x = std::clamp(x, 0.0f, 1.0f);
    return std::uint8_t(std::lround(255 * srgb_encode(x)));
}

Image EmbreeBackend::render(const RenderScene& scene, const RenderSettings& settings) {
    Timer timer;
    const embree::PathTracer tracer(scene, settings);
    const int W = settings.width, H = settings.height, n = settings.samples;
    linear_.width = W;
    linear_.height = H;
    linear_.rgb.assign(std::size_t(W) * H * 3, 0.0f);
    const int sx = int(std::ceil(std::sqrt(double(n))));
    const int sy = (n + sx - 1) / sx;
    std::atomic<std::uint64_t> rays{0}, bad{0};
    const std::uint64_t seed = mix(settings.seed);
    tbb::parallel_for(tbb::blocked_range2d<int>(0, H, kTile, 0, W, kTile),
                      [&](const tbb::blocked_range2d<int>& tile) {
                          // Denormals flushed on every worker, as Embree recommends.
                          _MM_SET_FLUSH_ZERO_MODE(_MM_FLUSH_ZERO_ON);
                          _MM_SET_DENORMALS_ZERO_MODE(_MM_DENORMALS_ZERO_ON);
                          embree::TraceStats stats;
                          for (int y = tile.rows().begin(); y != tile.rows().end(); ++y)
                              for (int x = tile.cols().begin(); x != tile.cols().end(); ++x) {
                                  const std::size_t pixel = std::size_t(y) * W + x;
                                  embree::Rng rng(seed, pixel);
                                  Vec3f sum = Vec3f::Zero();
                                  for (int s = 0; s < n; ++s) {
                                      // Stratified: one jittered sample in each cell of an sx * sy
                                      // grid.
                                      const float fx = (float(s % sx) + rng.uniform()) / float(sx);
                                      const float fy = (float(s / sx) + rng.uniform()) / float(sy);
                                      const float lu = rng.uniform(), lv = rng.uniform();
                                      const embree::Ray ray =
                                          tracer.camera_ray(float(x) + fx, float(y) + fy, lu, lv);
                                      const Vec3f L = tracer.radiance(ray, rng, stats);
                                      if (L.allFinite())
                                          sum += L;
                                      else
                                          ++stats.bad_samples;
                                  }
                                  sum /= float(n);
                                  for (int c = 0; c < 3; ++c)
                                      linear_.rgb[pixel * 3 + std::size_t(c)] = sum[c];
                              }
                          rays += stats.rays;
                          bad += stats.bad_samples;
                      });
    Image image(W, H);
    for (std::size_t p = 0; p < std::size_t(W) * H; ++p) {
        for (int c = 0; c < 3; ++c)
            image.rgba[p * 4 + std::size_t(c)] =
                tone_map(linear_.rgb[p * 3 + std::size_t(c)], settings);
        image.rgba[p * 4 + 3] = 255;
    }
    const double seconds = timer.seconds();
    char buf[160];
    std::snprintf(buf, sizeof buf, "%.1f s, %.2f M rays/s, BVH %.2f s%s", seconds,
                  double(rays.load()) / seconds * 1e-6, tracer.build_seconds(),
                  bad.load()
                      ? (", " + std::to_string(bad.load()) + " non-finite samples dropped").c_str()
                      : "");
    summary_ = buf;
    return image;
}

}  // namespace tide::render
