#pragma once
// lungplan-phantom: a synthetic chest CT in HU with its ground truth.
#include <filesystem>
#include <string>
#include <vector>

#include "core/json.hpp"
#include "core/tree.hpp"
#include "core/volume.hpp"
#include "phantom/anatomy.hpp"

namespace lungplan::phantom {

// The version of this stage's algorithm, recorded in its manifest and part of its fingerprint:
// bump it in the commit that changes what the stage writes for the same input and settings, so
// that workspaces made before it go stale (tests/golden/check.py fails when the stage's golden
// digests change while it and every stage before it kept their versions).
inline constexpr int kAlgorithmVersion = 1;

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

struct TruthNodule {
  std::string id;
  Vec3 centre;
  double radius_mm = 0;
  std::string lobe;
};
// What a phantom folder holds besides its CT: the truth volumes, trees, nodules and label names.
struct TruthFiles {
  const Rendered& rendered;
  const Tree& airways;
  const Tree* vessels;  // may be null (no vessel tree known)
  const std::vector<TruthNodule>& nodules;
  const json& label_names;  // truth/labels.json
};
// The truth labels' names (values of truth/labels.nii.gz), as truth/labels.json lists them.
json label_table();
// Writes a phantom folder: ct.nii.gz, targets.csv, truth/. Returns the files written (relative).
std::vector<std::string> write_truth(const std::filesystem::path& dir, const TruthFiles& files,
                                     const Provenance& provenance = {});

// Writes DIR/ct.nii.gz, DIR/targets.csv and DIR/truth/{labels,lobes}.nii.gz,
// DIR/truth/{airway_tree,vessels,nodules,labels}.json. Returns the files written (relative).
std::vector<std::string> write_phantom(const std::filesystem::path& dir, const Anatomy& anatomy, const Rendered& r,
                                       const Provenance& provenance = {});

}  // namespace lungplan::phantom
