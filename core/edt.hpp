#pragma once
// Exact Euclidean distance transform on anisotropic grids (Felzenszwalb and Huttenlocher 2012,
// "Distance transforms of sampled functions": a lower envelope of parabolas per line, one axis
// at a time), multi-threaded. Distances are between voxel centres, in millimetres, and equal
// scipy.ndimage.distance_transform_edt(~features, sampling=spacing) to float precision.
#include "core/volume.hpp"

namespace lungplan {

enum class Feature { nonzero, zero };

// Distance from every voxel centre to the nearest feature voxel centre (0 on features).
// Without any feature voxel every distance is +infinity.
FloatVolume distance_transform(const Mask& mask, Feature feature = Feature::nonzero);

// In place: squared distances -> distances.
void take_sqrt(FloatVolume& squared);
// Squared distances (mm^2), for callers that compare against squared thresholds.
FloatVolume squared_distance_transform(const Mask& mask, Feature feature = Feature::nonzero);

}  // namespace lungplan
