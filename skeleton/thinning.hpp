#pragma once
// 3D thinning of Lee, Kashyap and Chu (1994), "Building skeleton models via 3-D medial
// surface/axis thinning algorithms", as Homann's ITK filter, Fiji's Skeletonize3D and
// scikit-image's skeletonize compute it: six border directions in their order, the Euler
// invariance table, the octree simple-point test and the sequential re-check, with x the fastest
// index. Only surface voxels are visited, not the whole grid.
#include "core/volume.hpp"
#include "skeleton/settings.hpp"

namespace lungplan::skeleton {

struct ThinningStats {
  int sweeps = 0;
  std::uint64_t removed = 0;
  std::uint64_t tests = 0;  // candidate tests made (the cost, for benchmarks)
};

// Thins `mask` (nonzero = object) to a 0/1 skeleton on the same grid.
Mask thin(const Mask& mask, ThinningMode mode, ThinningStats* stats = nullptr);

}  // namespace lungplan::skeleton
