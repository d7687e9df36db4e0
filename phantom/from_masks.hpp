#pragma once
// lungplan-phantom --from-masks: a chest CT rendered from a real lung's expert masks (the Med-MPD
// layout: bronchialTree, pleuralBoundary, fissures, vessels, nodule .nii.gz), so that the
// segmentation can be scored by lungplan-eval against human anatomy it has never seen.
//
// The model, voxel by voxel on the masks' grid widened to hold a chest wall:
//  - air outside a body that reaches a margin beyond the lungs and airways (the mediastinum and
//    the space between the lungs filled slice by slice), skin, subcutaneous fat and muscle by
//    depth under its surface;
//  - parenchyma at -850 HU with a smooth texture (18 HU at 5 mm, 8 HU at 2 mm, and texture_hu at
//    texture_mm more when asked), emphysema-like patches at -950 HU over a share of it when asked;
//    the fissures as thin sheets; vessels as blood;
//  - airway lumen as air, inside a wall whose thickness grows with the local lumen radius (from
//    the expert lumen's own centreline tree), drawn with the share of each voxel it covers;
//  - the scanner: a Gaussian point spread, thick slices when asked (each slice the average along z
//    over slice_thickness_mm), then noise of a given per-voxel standard deviation whose spatial
//    correlation is the kernel's (white noise smoothed by noise_grain_mm, then rescaled).
// The truth (labels, lobes, the airway tree) is written on the same grid, so lungplan-eval reads
// the folder as it reads a phantom's.
#include <filesystem>
#include <string>
#include <utility>
#include <vector>

#include "core/json.hpp"
#include "core/tree.hpp"
#include "phantom/phantom.hpp"
#include "phantom/settings.hpp"

namespace lungplan::phantom {

struct MasksPhantom {
  // ct, labels, lobes: the lungs' parts between the expert fissures, 1..5 = RUL, RML, RLL, LUL, LLL;
  // where a right fissure does not close, 1 = "RUL" and 2 = "RML+RLL" (or 1 = "RUL+RML" and 3 = "RLL");
  // report["lobes"] names them.
  Rendered rendered;
  Tree airway_truth;  // the expert lumen's centreline tree
  std::vector<TruthNodule> nodules;
  json report = json::object();  // what was read and how it was drawn (truth/labels.json "from_masks")
};

// Wall thickness (mm) drawn around a lumen of this radius (mm).
double airway_wall_mm(double lumen_radius_mm);

// Renders a CT from the masks in `dir`. Uses settings.seed, noise_hu, blur_mm and the --from-masks
// keys (noise_grain_mm, texture_hu, texture_mm, emphysema, slice_thickness_mm). Input errors
// (exit 3) name the file: a mask missing or unreadable, masks on different grids, fissures that
// do not divide the lungs into five lobes.
MasksPhantom render_from_masks(const std::filesystem::path& dir, const Settings& settings);

// Writes the phantom folder (as write_phantom: ct.nii.gz, targets.csv, truth/).
std::vector<std::string> write_masks_phantom(const std::filesystem::path& out, const MasksPhantom& phantom,
                                             const Provenance& provenance = {});

}  // namespace lungplan::phantom
