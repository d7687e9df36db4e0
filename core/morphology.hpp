#pragma once
// Binary-mask operations shared by the stages: connected components (run-length union-find,
// light on memory for 100-million-voxel volumes), flood fill, hole filling and ball
// dilation/erosion through the exact distance transform.
#include <cstdint>
#include <functional>
#include <vector>

#include "core/volume.hpp"

namespace lungplan {

enum class Connectivity { face6 = 6, full26 = 26 };

struct Components {
  // One entry per component, ordered by decreasing voxel count (ties: first voxel in raster order).
  std::vector<std::uint64_t> sizes;
  std::vector<std::size_t> first_voxel;  // linear index of each component's first voxel in raster order
  // Label (0-based, as ordered above) of every foreground run, for painting.
  struct Run {
    std::int64_t row;     // j + ny * k
    std::int32_t i0, i1;  // [i0, i1)
    std::uint32_t label;
  };
  std::vector<Run> runs;
  std::size_t count() const { return sizes.size(); }
};

// Components of the voxels where mask != 0.
Components connected_components(const Mask& mask, Connectivity conn = Connectivity::full26);
// A mask holding only the chosen components (value 1).
Mask paint_components(const Grid& grid, const Components& cc, const std::function<bool(std::uint32_t)>& keep);
// Keeps the largest component in place; returns its size (0 when the mask is empty).
std::uint64_t keep_largest_component(Mask& mask, Connectivity conn = Connectivity::full26);

// Flood fill from seeds through voxels where `inside(linear index)` is true; returns the region.
Mask flood_fill(const Grid& grid, const std::vector<std::size_t>& seeds, const std::function<bool(std::size_t)>& inside,
                Connectivity conn = Connectivity::face6);

// Fills cavities: background not 6-connected to the volume's border becomes foreground.
void fill_holes(Mask& mask);
// Per axial slice (k), fills background not 4-connected to the slice's border.
void fill_holes_2d(Mask& mask);
// Fills the small holes of a mask in the planes of all three axes: background pockets of at most
// max_area_mm2 that the mask encloses in a slice (4-connected, not touching the border of the
// mask's bounding box). Returns the number of voxels filled.
std::uint64_t fill_small_holes(Mask& mask, double max_area_mm2);

// Voxels within radius_mm of the mask (dilation by a ball) / at least radius_mm inside it.
Mask dilate(const Mask& mask, double radius_mm);
Mask erode(const Mask& mask, double radius_mm);

std::uint64_t count_nonzero(const Mask& mask);

}  // namespace lungplan
