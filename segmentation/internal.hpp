#pragma once
// Steps of the CT segmentation, exposed for tests.
#include <optional>
#include <string>
#include <vector>

#include "core/filters.hpp"
#include "core/json.hpp"
#include "core/tissue.hpp"
#include "core/volume.hpp"
#include "segmentation/segment.hpp"
#include "segmentation/settings.hpp"

namespace lungplan::segmentation::detail {

// Throws an input error when the volume does not look like a CT in HU (or looks like a mask).
void check_is_ct(const CtVolume& ct);
// The body: everything not connected to the border through outside air, largest part, filled.
// The self-checks of the lungs found (recorded in `checks`): a band of axial slices with no lung
// between slices with lung, and one lung spread over both sides of the body (more than a fifth of
// it beyond the body's middle) where two are expected. Empty when they pass; else what is wrong
// and where, which the segmentation refuses with (exit 3).
std::string check_lungs(const Mask& lungs, const Mask& body, json& checks);

// Where the two lungs (labels 1 and 2) touch, each one's voxels within 1.5 voxels of the other's:
// the four layers of pleura between them, which no needle may cross and which the lung masks place
// to within a voxel (on a render of Med-MPD P5 a needle kept clear of our boundary crossed the
// expert's by 1 mm). Empty with one lung.
Mask interlung_pleura(const Mask& lungs, json& log);

// `log` gets what was mended ("body": the torso's ring found open in some slices).
Mask find_body(const CtVolume& ct, json* log = nullptr);
// The trachea: a round air-filled tube near the top of the body, centred left-right. Returns a
// seed voxel (linear index) or nothing; `log` receives what was examined.
std::optional<std::size_t> find_trachea(const CtVolume& ct, const Mask& body, json& log);
// Region growing from the seed with a rising threshold; the first step that makes the lumen
// explode is a leak and is rolled back. Returns the lumen and fills `log`.
Mask grow_airways(const CtVolume& ct, const Mask& body, std::size_t seed, const Settings& s, json& log);
// What refinement measured of the lung around the airways.
struct LumenStats {
  double noise_hu = 0;  // the voxel noise (sigma) in the parenchyma
};
// Local growth toward smaller bronchi: voxels darker than their surroundings by the contrast,
// joined to the tree, leaks (blob-like or large additions) rejected.
LumenStats refine_airways(const CtVolume& ct, const Mask& low_density, Mask& airways, const Settings& s, json& log);
// Tip tracking (segmentation/tracking.cpp): each end of the airway tree followed on while a disc
// across the branch, averaged over 3 mm along it, is darker than a ring around it by the contrast
// (segmentation.airway.track_contrast_hu, at least 1.2 sigma of the noise and the 95th percentile
// of null tracks started in the parenchyma); the tracks are added to `airways` as tubes inside
// the low-density region. First, thin subtrees with no dark core along most of their length are
// erased from `airways`.
void track_airway_tips(const CtVolume& ct, const Mask& low_density, Mask& airways, const LumenStats& lumen,
                       const Settings& s, json& log);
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
// The zone round the airway lumen where its wall lies (1.1 mm, wider round wider airways: about a
// quarter of the lumen radius more), kept out of the vessels and of the unmasked tissue alike.
Mask airway_wall_zone(const Mask& airways);

// Soft tissue the masks do not hold (segmentation/unmasked.cpp): CT voxels of the lungs above the
// scan's own soft-tissue threshold (core/tissue.hpp) that lie in no large vessel (nor next to
// one), no nodule (nor within 2 mm) and no airway's wall zone (that airway's wall, which its lumen
// accounts for); single voxels left out. The planner's obstacle map holds them
// (obstacle::unmasked_tissue). `stats` gets the threshold used.
Mask find_unmasked_tissue(const CtVolume& ct, const Mask& lungs, const Mask& airways, const Mask& vessels,
                          const Mask& nodules, TissueStats& stats, json& log);

Mask find_large_vessels(const CtVolume& ct, const Mask& lung_core, const Mask& airways, const Settings& s, json& log,
                        Mask* lesions);
// Multiscale Frangi vesselness (bright tubes) inside the lungs, in [0, 1].
FloatVolume vesselness(const CtVolume& ct, const Mask& lungs, const Settings& s, json& log);
// The CT in a box as floats (padding read as air), blurred by a Gaussian of sigma_mm: what the
// Hessian filters differentiate.
std::vector<float> hessian_image(const CtVolume& ct, const Box& box, double sigma_mm);
// The eigenvalues (sorted by magnitude) of the Hessian of `img` on grid g at voxel p (clamped one
// voxel in from the border), by central differences, times `norm` (sigma squared: scale-normalised).
std::array<double, 3> hessian_eigenvalues(const std::vector<float>& img, const Grid& g, const Index3& p, double norm);
// The Hessian itself (xx, yy, zz, xy, xz, yz), likewise.
std::array<double, 6> hessian_at(const std::vector<float>& img, const Grid& g, const Index3& p, double norm);
// Fissures from the CT: bright plates (Descoteaux et al. 2005's sheetness, multiscale) in the lungs,
// away from the airways, the large vessels, the tubes of the risk map and the lung's boundary,
// in large connected sheets. `log` receives the scales, the threshold and what was kept.
Mask find_fissures(const CtVolume& ct, const Mask& lungs, const Mask& airways, const Mask& vessels,
                   const FloatVolume& risk, const Settings& s, json& log);
// Lobes from the CT (no fissure mask given): find_fissures, lobes_from_fissures, and a check that
// the parts are the five lobes at plausible sizes. On success the result's lungs are the lobes,
// its fissures those found along the lobes' boundaries, and the report says how sure each
// boundary is; otherwise the result is unchanged but for the report's reason and warning (and a
// warning on stderr). Returns whether lobes were found.
bool lobes_from_ct(Result& r, const CtVolume& ct, const Settings& s);
// Eigenvalues of a symmetric 3x3 matrix (xx, yy, zz, xy, xz, yz), sorted by magnitude.
std::array<double, 3> symmetric_eigenvalues(double xx, double yy, double zz, double xy, double xz, double yz);

}  // namespace lungplan::segmentation::detail
