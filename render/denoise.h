#pragma once
/// A path-traced film's noise filtered out, guided by its feature layers: the edge-avoiding
/// a-trous wavelet filter (Dammertz, Sewtz, Hanika & Lensch 2010, "Edge-avoiding A-Trous
/// wavelet transform for fast global illumination filtering", HPG) with the luminance weight
/// scaled by the noise's own standard deviation, carried through the levels (Schied et al.
/// 2017, "Spatiotemporal variance-guided filtering", HPG; without the temporal part).
///
/// - The radiance is divided by the albedo first and multiplied back after, so texture and
///   colour edges stay as sharp as the albedo layer, and the filter smooths light only.
/// - Each of `levels` passes blurs with the 5 x 5 B3-spline kernel, its taps 2^level pixels
///   apart; a tap q counts for pixel p by
///     w = exp(-|l_p - l_q| / (sigma_l sqrt(var_p + var_q) + eps)    (luminance, its noise)
///             - sigma_n max(0, 1 - n_p . n_q - k_n (vn_p + vn_q))       (normal)
///             - max(0, |a_p - a_q|^2 - k_a (va_p + va_q)) / sigma_a^2)  (albedo),
///   and the variance goes through the same weights squared, so later passes trust what
///   earlier ones made smooth. Both pixels' noise sets the luminance scale (as in Rousselle,
///   Knaus & Zwicker 2012's NL-means distance), so a bright outlier's energy spreads to its
///   neighbours rather than being held in place by their small variance.
/// - The guides are means over each pixel's samples too: where its paths split between the
///   sky and the floor at a water surface they are noise themselves. vn and va are their
///   variances (FeatureLayers), and differences of that size do not stop the filter.
/// - Two different first-surface objects never mix (a rim over the ground).
/// - Deterministic: the same film and layers give the same image on any number of threads.
#include "render/render.h"

namespace tide::render {

struct DenoiseSettings {
    int levels = 5;                ///< passes; the widest reaches 2 * 2^(levels-1) pixels
    float sigma_luminance = 1.2f;  ///< in standard deviations of the two pixels' noise
    float sigma_normal = 128;      ///< per unit of 1 - cos between the normals
    float sigma_albedo = 0.1f;     ///< albedo difference (Euclidean over three channels)
    /// How many times the guides' own noise (the variance of their pixel means) a
    /// difference in normal (1 - cos) or in albedo (squared) may be before it counts
    float normal_noise = 64, albedo_noise = 4;
};

/// Filters `image` in place with the guides of `features` (same size; `samples` the pixels'
/// sample count: with one sample the noise is estimated from each 5 x 5 neighbourhood).
void denoise(LinearImage& image, const FeatureLayers& features, int samples,
             const DenoiseSettings& settings = {});

/// The relative mean squared error of `image` against `reference` (Rousselle et al. 2011):
/// the mean over pixels and channels of (x - r)^2 / (r^2 + 0.01); `mask`, if given, picks
/// the pixels counted.
double relative_mse(const LinearImage& image, const LinearImage& reference,
                    const std::vector<char>* mask = nullptr);

/// The pixels on the reference's edges: where its luminance gradient (central differences)
/// is among the largest `share` of the image's.
std::vector<char> edge_pixels(const LinearImage& reference, double share = 0.05);

}  // namespace tide::render
