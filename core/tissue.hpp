#pragma once
// What soft tissue reads in this CT, against the lung's own parenchyma and noise: the threshold
// above which a voxel, or a point sampled along an instrument's path, is soft tissue (a vessel, an
// airway's wall, a nodule), whatever the masks say. Measured on the scan itself, never a constant
// tuned on one render (docs/segmentation.md, "Soft tissue the masks missed").
#include "core/json.hpp"
#include "core/volume.hpp"

namespace lungplan {

struct TissueStats {
  double parenchyma_hu = 0;  // the median of the lung's parenchyma
  double noise_hu = 0;       // its spread (1.4826 MAD): noise and texture together
  double soft_hu = 0;        // the median of the vessels' cores (40 HU, blood, when there are too few)
  double threshold_hu = 0;   // halfway from the parenchyma to soft tissue, and at least 6 spreads above it
  std::size_t parenchyma_samples = 0, soft_samples = 0;
  json to_json() const;
};

// From the CT over `lungs` (nonzero) where `exclude` is zero (an obstacle map: airways, vessels,
// fissures; or nothing), soft tissue from the voxels of `soft` whose six neighbours are all in it
// (or nothing). Every fifth voxel is sampled. An input error when the lungs hold no parenchyma.
TissueStats tissue_stats(const CtVolume& ct, const Mask& lungs, const Mask* exclude, const Mask* soft);

}  // namespace lungplan
