#pragma once
// Steps of the CT segmentation, exposed for tests.
#include <optional>
#include <string>
#include <vector>

#include "core/json.hpp"
#include "core/volume.hpp"
#include "segmentation/settings.hpp"

namespace lungplan::segmentation::detail {

// Throws an input error when the volume does not look like a CT in HU (or looks like a mask).
void check_is_ct(const CtVolume& ct);
// The body: everything not connected to the border through outside air, largest part, filled.
Mask find_body(const CtVolume& ct);
// The trachea: a round air-filled tube near the top of the body, centred left-right. Returns a
// seed voxel (linear index) or nothing; `log` receives what was examined.
std::optional<std::size_t> find_trachea(const CtVolume& ct, const Mask& body, json& log);
// Region growing from the seed with a rising threshold; the first step that makes the lumen
// explode is a leak and is rolled back. Returns the lumen and fills `log`.
Mask grow_airways(const CtVolume& ct, const Mask& body, std::size_t seed, const Settings& s, json& log);
// Local growth toward smaller bronchi: voxels darker than their surroundings by the contrast,
// joined to the tree, leaks (blob-like or large additions) rejected.
void refine_airways(const CtVolume& ct, const Mask& low_density, Mask& airways, const Settings& s, json& log);
// Lungs from the low-density region without the airways: left and right separated, closed,
// holes filled. Labels 1 = right lung, 2 = left lung. `core` receives the lungs with holes
// filled but not closed (the boundary where the CT has it), where vessels are looked for.
Mask find_lungs(const CtVolume& ct, const Mask& body, const Mask& airways, const Settings& s, json& log, Mask* core);
// Labels a lung mask 1 = right, 2 = left: two components as they are, or one split where the
// lungs touch. `how` says which.
Mask label_left_right(const Mask& lung, std::string& how);
// Lobes from fissures: the lung's parts between (slightly thickened) fissures, the rest given
// to the nearest part; named RUL, RML, RLL, LUL, LLL when the pattern allows. Lungs labelled
// 1 = right, 2 = left. Returns false (lungs unchanged) when no lung splits.
bool lobes_from_fissures(Mask& lungs, const Mask& fissures, std::vector<std::string>& names, json& log);
// Large vessels inside the lungs (obstacles): bright, outside the airway walls, at least the
// configured radius thick, not round lesions. `lesions` receives the round blobs set aside
// (nodules are targets, not obstacles).
Mask find_large_vessels(const CtVolume& ct, const Mask& lung_core, const Mask& airways, const Settings& s, json& log,
                        Mask* lesions);
// Multiscale Frangi vesselness (bright tubes) inside the lungs, in [0, 1].
FloatVolume vesselness(const CtVolume& ct, const Mask& lungs, const Settings& s, json& log);
// Eigenvalues of a symmetric 3x3 matrix (xx, yy, zz, xy, xz, yz), sorted by magnitude.
std::array<double, 3> symmetric_eigenvalues(double xx, double yy, double zz, double xy, double xz, double yz);

}  // namespace lungplan::segmentation::detail
