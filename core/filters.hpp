#pragma once
// Separable image filters on float volumes: Gaussian blur and box minimum/maximum (grey-level
// erosion/dilation by a box, O(1) per voxel per axis with monotonic queues).
#include <vector>

#include "core/volume.hpp"

namespace lungplan {

// In place; sigma in mm (per axis), axes with sigma under 0.2 voxel are left alone.
void gaussian_blur(std::vector<float>& v, const Grid& g, const Vec3& sigma_mm);
inline void gaussian_blur(std::vector<float>& v, const Grid& g, double sigma_mm) {
  gaussian_blur(v, g, Vec3::Constant(sigma_mm));
}

// In place: each voxel becomes the max (or min) over the box of +-radius[d] voxels on each axis
// (clipped at the volume's border).
void box_max(std::vector<float>& v, const Grid& g, const Index3& radius);
void box_min(std::vector<float>& v, const Grid& g, const Index3& radius);

// Index box [lo, hi] (inclusive), and crops/pastes of volumes to and from it.
struct Box {
  Index3 lo{0, 0, 0}, hi{-1, -1, -1};
  bool empty() const { return hi[0] < lo[0] || hi[1] < lo[1] || hi[2] < lo[2]; }
  Box grown(std::int64_t by, const Grid& g) const;
};
Box bounding_box(const Mask& m);                           // of nonzero voxels; empty when none
Box bounding_box(const Mask& labels, std::uint8_t label);  // of the voxels of one label
Box bounding_box(const FloatVolume& v);                    // of nonzero voxels; empty when none
Grid crop_grid(const Grid& g, const Box& b);

template <class T>
Volume<T> crop(const Volume<T>& v, const Box& b) {
  Volume<T> out(crop_grid(v.grid, b));
  const std::int64_t nx = out.grid.size[0];
  for (std::int64_t k = 0; k < out.grid.size[2]; ++k)
    for (std::int64_t j = 0; j < out.grid.size[1]; ++j) {
      const T* src = &v(b.lo[0], b.lo[1] + j, b.lo[2] + k);
      std::copy(src, src + nx, &out(0, j, k));
    }
  return out;
}

// Writes a cropped volume back into `dst` at box b.
template <class T>
void paste(Volume<T>& dst, const Volume<T>& part, const Box& b) {
  const std::int64_t nx = part.grid.size[0];
  for (std::int64_t k = 0; k < part.grid.size[2]; ++k)
    for (std::int64_t j = 0; j < part.grid.size[1]; ++j) {
      const T* src = &part(0, j, k);
      std::copy(src, src + nx, &dst(b.lo[0], b.lo[1] + j, b.lo[2] + k));
    }
}

}  // namespace lungplan
