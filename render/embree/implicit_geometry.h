#pragma once
/// Kim 2000's implicit liquid as Embree user geometry: one primitive per brick of the field
/// (core/implicit_field.h), each answering a ray by stepping and bisection inside its box.
/// Bricks do not overlap, so the first crossing found in traversal order is the nearest.
#include "core/implicit_field.h"
#include "render/embree/embree_scene.h"

namespace tide::render::embree {

class ImplicitBricks final : public UserGeometry {
  public:
    explicit ImplicitBricks(const ImplicitLiquid& field) : field_(field) {}
    std::size_t size() const override { return field_.bricks().size(); }
    void bounds(std::size_t primitive, Vec3f& lo, Vec3f& hi) const override;
    bool intersect(std::size_t primitive, const Ray& ray, float& t, Vec3f& normal) const override;

  private:
    const ImplicitLiquid& field_;
};

}  // namespace tide::render::embree
