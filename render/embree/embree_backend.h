#pragma once
/// The production backend: the path tracer (path_tracer.h) over tiles in parallel, a
/// stratified film with a fixed seed (the same frame renders bit for bit the same), and a
/// filmic tone map.
#include "render/render.h"

namespace tide::render {

class EmbreeBackend : public Backend {
  public:
    Image render(const RenderScene& scene, const RenderSettings& settings) override;
    const LinearImage* linear() const override { return &linear_; }
    const FeatureLayers* features() const override {
        return features_.empty() ? nullptr : &features_;
    }
    std::string summary() const override { return summary_; }

    /// The last frame's figures: wall time, the BVH build within it, rays traced, the
    /// denoiser's time within it.
    struct Stats {
        double seconds = 0, build_seconds = 0;
        std::uint64_t rays = 0;
        double denoise_seconds = 0;
    };
    const Stats& stats() const { return stats_; }

  private:
    LinearImage linear_;
    FeatureLayers features_;
    std::string summary_;
    Stats stats_;
};

/// The film's tone curve: exposure, then the ACES filmic fit (Narkowicz 2015) or a clip,
/// then the sRGB transfer function; one linear channel to an 8-bit value.
class ToneCurve {
  public:
    explicit ToneCurve(const RenderSettings& settings);
    std::uint8_t operator()(float linear) const;

  private:
    bool filmic_;
    float scale_;
};

}  // namespace tide::render
