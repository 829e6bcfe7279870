#include "render/denoise.h"

#include <algorithm>
#include <bit>
#include <cmath>
#include <cstdint>

#include "core/error.h"
#include "core/parallel.h"

namespace tide::render {
namespace {

float luminance(const float* c) { return 0.2126f * c[0] + 0.7152f * c[1] + 0.0722f * c[2]; }

/// e^x for x <= 0 to a relative 2e-7 (2^(x log2 e): a degree-5 polynomial for the fraction,
/// the exponent set in the bits), three times the speed of std::exp in the filter's taps;
/// below -87 it is 0.
float exp_negative(float x) {
    if (!(x > -87.0f)) return 0.0f;
    const float t = x * 1.44269504f;
    const float whole = std::floor(t), f = t - whole;
    const float p =
        1.0f +
        f * (0.693147182f +
             f * (0.240226507f + f * (0.0555041087f + f * (0.00961812911f + f * 0.00133335581f))));
    return p * std::bit_cast<float>(std::uint32_t(int(whole) + 127) << 23);
}

/// An albedo channel to divide by: a black or unknown one leaves the radiance as it is.
float divisor(float albedo) { return albedo > 1e-3f ? albedo : 1.0f; }

}  // namespace

namespace {

/// The image's pixels in parallel, a row a task: f(x, y, p) with p the pixel's index.
template <class F>
void for_each_pixel(int W, int H, F&& f) {
    parallel_for(
        0, std::size_t(H),
        [&](std::size_t row) {
            for (int x = 0; x < W; ++x)
                f(x, int(row), std::size_t(row) * std::size_t(W) + std::size_t(x));
        },
        8);
}

/// f(q, dx, dy) for the pixels q at (x + step dx, y + step dy), |dx|, |dy| <= radius, that
/// lie in the image.
template <class F>
void for_each_tap(int W, int H, int x, int y, int radius, int step, F&& f) {
    for (int dy = -radius; dy <= radius; ++dy) {
        const int qy = y + dy * step;
        if (qy < 0 || qy >= H) continue;
        for (int dx = -radius; dx <= radius; ++dx) {
            const int qx = x + dx * step;
            if (qx < 0 || qx >= W) continue;
            f(std::size_t(qy) * std::size_t(W) + std::size_t(qx), dx, dy);
        }
    }
}

}  // namespace

void denoise(LinearImage& image, const FeatureLayers& features, int samples,
             const DenoiseSettings& settings) {
    const int W = image.width, H = image.height;
    const std::size_t n = std::size_t(W) * std::size_t(H);
    if (features.albedo.size() != 3 * n || features.normal.size() != 3 * n ||
        features.variance.size() != n || features.object_id.size() != n ||
        image.rgb.size() != 3 * n)
        throw ConfigError("denoise: the feature layers do not match the film");
    const float* albedo = features.albedo.data();
    const float* normal = features.normal.data();
    const float* object_id = features.object_id.data();
    // The light alone (radiance over albedo), and its luminance's variance over the same.
    std::vector<float> light(3 * n), next(3 * n), variance(n), next_variance(n);
    for_each_pixel(W, H, [&](int, int, std::size_t p) {
        for (std::size_t c = 0; c < 3; ++c)
            light[3 * p + c] = image.rgb[3 * p + c] / divisor(albedo[3 * p + c]);
    });
    // Fireflies first: a pixel over twice as bright as the brightest of its eight neighbours
    // (a rare path that found the light through the water) is scaled down to that neighbour
    // and takes their mean variance; its own variance, large, would otherwise spread it.
    std::vector<float> scale(n, 1.0f), sample_variance(features.variance);
    for_each_pixel(W, H, [&](int x, int y, std::size_t p) {
        float brightest = 0, spread = 0;
        int count = 0;
        for_each_tap(W, H, x, y, 1, 1, [&](std::size_t q, int, int) {
            if (q == p) return;
            brightest = std::max(brightest, luminance(&light[3 * q]));
            spread += features.variance[q], ++count;
        });
        const float l = luminance(&light[3 * p]);
        if (count == 0 || !(l > 2 * brightest + 1e-4f)) return;
        scale[p] = brightest / l;
        sample_variance[p] = spread / float(count);
    });
    for_each_pixel(W, H, [&](int, int, std::size_t p) {
        for (std::size_t c = 0; c < 3; ++c) light[3 * p + c] *= scale[p];
    });
    // The noise's variance: from the samples, or with one sample from the 5 x 5 spread of
    // the luminance around the pixel; then a 3 x 3 blur (Schied et al. 2017) so that the
    // weights do not follow a single lucky or unlucky estimate.
    for_each_pixel(W, H, [&](int x, int y, std::size_t p) {
        const float a = luminance(&albedo[3 * p]);
        const float to_light = a > 1e-3f ? 1 / (a * a) : 1.0f;
        if (samples > 1) {
            next_variance[p] = sample_variance[p] * to_light;
            return;
        }
        double sum = 0, squares = 0;
        int count = 0;
        for_each_tap(W, H, x, y, 2, 1, [&](std::size_t q, int, int) {
            const double l = luminance(&light[3 * q]);
            sum += l, squares += l * l, ++count;
        });
        const double mean = sum / count;
        next_variance[p] = float(std::max(0.0, squares / count - mean * mean));
    });
    for_each_pixel(W, H, [&](int x, int y, std::size_t p) {
        static constexpr float k[3] = {0.25f, 0.5f, 0.25f};
        float sum = 0, weight = 0;
        for_each_tap(W, H, x, y, 1, 1, [&](std::size_t q, int dx, int dy) {
            const float w = k[dx + 1] * k[dy + 1];
            sum += w * next_variance[q], weight += w;
        });
        variance[p] = sum / weight;
    });
    static constexpr float kB3[5] = {1.0f / 16, 1.0f / 4, 3.0f / 8, 1.0f / 4, 1.0f / 16};
    const float* albedo_noise =
        features.albedo_variance.empty() ? nullptr : features.albedo_variance.data();
    const float* normal_noise =
        features.normal_variance.empty() ? nullptr : features.normal_variance.data();
    const float sigma_l = settings.sigma_luminance, sigma_n = settings.sigma_normal,
                k_n = settings.normal_noise, k_a = settings.albedo_noise,
                inv_sigma_a2 = 1 / (settings.sigma_albedo * settings.sigma_albedo);
    std::vector<float> lum(n);
    for (int level = 0; level < settings.levels; ++level) {
        for_each_pixel(W, H, [&](int, int, std::size_t p) { lum[p] = luminance(&light[3 * p]); });
        for_each_pixel(W, H, [&](int x, int y, std::size_t p) {
            const float l = lum[p];
            const float* np = &normal[3 * p];
            const bool sky = np[0] == 0 && np[1] == 0 && np[2] == 0;
            const float* ap = &albedo[3 * p];
            float sum[3] = {0, 0, 0}, weights = 0, variances = 0;
            for_each_tap(W, H, x, y, 2, 1 << level, [&](std::size_t q, int dx, int dy) {
                // (a first surface's silhouette: the tank's rim over the ground)
                if (object_id[q] != object_id[p]) return;
                const float* lq = &light[3 * q];
                const float* nq = &normal[3 * q];
                const float* aq = &albedo[3 * q];
                const bool sky_q = nq[0] == 0 && nq[1] == 0 && nq[2] == 0;
                // The guides' differences, less what their own noise explains.
                float dn =
                    sky && sky_q ? 0.0f : 1 - (np[0] * nq[0] + np[1] * nq[1] + np[2] * nq[2]);
                float da = 0;
                for (int c = 0; c < 3; ++c) da += (ap[c] - aq[c]) * (ap[c] - aq[c]);
                if (normal_noise)
                    dn = std::max(0.0f, dn - k_n * (normal_noise[p] + normal_noise[q]));
                if (albedo_noise)
                    da = std::max(0.0f, da - k_a * (albedo_noise[p] + albedo_noise[q]));
                const float spread = sigma_l * std::sqrt(variance[p] + variance[q]) + 1e-4f;
                const float w =
                    kB3[dx + 2] * kB3[dy + 2] *
                    exp_negative(-std::abs(l - lum[q]) / spread - sigma_n * dn - da * inv_sigma_a2);
                for (int c = 0; c < 3; ++c) sum[c] += w * lq[c];
                weights += w, variances += w * w * variance[q];
            });
            // (the centre tap always counts: weights > 0)
            for (std::size_t c = 0; c < 3; ++c) next[3 * p + c] = sum[c] / weights;
            next_variance[p] = variances / (weights * weights);
        });
        light.swap(next);
        variance.swap(next_variance);
    }
    for_each_pixel(W, H, [&](int, int, std::size_t p) {
        for (std::size_t c = 0; c < 3; ++c)
            image.rgb[3 * p + c] = light[3 * p + c] * divisor(albedo[3 * p + c]);
    });
}

double relative_mse(const LinearImage& image, const LinearImage& reference,
                    const std::vector<char>* mask) {
    if (image.rgb.size() != reference.rgb.size())
        throw ConfigError("relative_mse: images of different sizes");
    double sum = 0;
    std::size_t count = 0;
    const std::size_t n = reference.rgb.size() / 3;
    for (std::size_t p = 0; p < n; ++p) {
        if (mask && !(*mask)[p]) continue;
        for (std::size_t c = 0; c < 3; ++c) {
            const double r = reference.rgb[3 * p + c], d = image.rgb[3 * p + c] - r;
            sum += d * d / (r * r + 0.01);
        }
        count += 3;
    }
    return count ? sum / double(count) : 0.0;
}

std::vector<char> edge_pixels(const LinearImage& reference, double share) {
    const int W = reference.width, H = reference.height;
    std::vector<float> gradient(std::size_t(W) * std::size_t(H), 0);
    auto lum = [&](int x, int y) {
        x = std::clamp(x, 0, W - 1), y = std::clamp(y, 0, H - 1);
        return luminance(&reference.rgb[3 * (std::size_t(y) * std::size_t(W) + std::size_t(x))]);
    };
    for (int y = 0; y < H; ++y)
        for (int x = 0; x < W; ++x)
            gradient[std::size_t(y) * std::size_t(W) + std::size_t(x)] =
                std::hypot(lum(x + 1, y) - lum(x - 1, y), lum(x, y + 1) - lum(x, y - 1));
    std::vector<float> sorted = gradient;
    const std::size_t k =
        std::min(sorted.size() - 1, std::size_t(double(sorted.size()) * (1 - share)));
    std::nth_element(sorted.begin(), sorted.begin() + std::ptrdiff_t(k), sorted.end());
    const float threshold = sorted[k];
    std::vector<char> mask(gradient.size());
    for (std::size_t p = 0; p < gradient.size(); ++p) mask[p] = gradient[p] >= threshold;
    return mask;
}

}  // namespace tide::render
