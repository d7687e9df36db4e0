#pragma once
// lungplan-phantom: a synthetic chest CT in HU with its ground truth.
#include <filesystem>

#include "core/tree.hpp"
#include "core/volume.hpp"
#include "phantom/anatomy.hpp"

namespace lungplan::phantom {

struct Rendered {
  CtVolume ct;  // HU, int16
  Mask labels;  // Label values (anatomy.hpp)
  Mask lobes;   // 0 outside the lungs, 1..5 = RUL, RML, RLL, LUL, LLL (everything inside the lung shape)
};

// Draws the anatomy on its grid: tissue HU with partial volume at tube edges, the scanner's
// blur and noise. Deterministic for a seed, whatever the thread count.
Rendered render(const Anatomy& anatomy);

// Truth trees in the airway_tree.json format (centrelines sampled every 0.5 mm for airways).
Tree airway_truth_tree(const Anatomy& anatomy);
Tree vessel_truth_tree(const Anatomy& anatomy);

// Writes DIR/ct.nii.gz, DIR/targets.csv and DIR/truth/{labels,lobes}.nii.gz,
// DIR/truth/{airway_tree,vessels,nodules,labels}.json. Returns the files written (relative).
std::vector<std::string> write_phantom(const std::filesystem::path& dir, const Anatomy& anatomy, const Rendered& r,
                                       const Provenance& provenance = {});

}  // namespace lungplan::phantom
