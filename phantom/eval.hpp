#pragma once
// lungplan-eval: scores a workspace against a phantom's ground truth.
//  - Dice of the lung, airway and large-vessel masks;
//  - the ATM'22 airway measures on the prediction's largest component: tree length detected
//    (TD, the share of the truth centreline inside the prediction), branches detected (BD, a
//    branch counts when at least 80 % of its centreline is inside) and precision (the share of
//    the prediction inside the truth lumen);
//  - for an extracted airway tree: truth branches matched, centreline distance (mean and 95th
//    percentile), radius error, generations right, and whether the root lies in the trachea.
#include <filesystem>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include "core/json.hpp"
#include "core/tree.hpp"
#include "core/volume.hpp"

namespace lungplan::phantom {

struct AirwayScore {
  double td = 0, bd = 0, precision = 0;
  int branches = 0, branches_detected = 0;
  double length_mm = 0, length_detected_mm = 0;
  // The same by the truth branch's radius: bins [kRadiusBinsMm[i], kRadiusBinsMm[i+1]) mm.
  struct Bin {
    double min_mm = 0, max_mm = 0, length_mm = 0, length_detected_mm = 0;
    std::vector<int> branch_ids, detected_ids;
  };
  std::vector<Bin> by_radius;
};
// Radius bin edges (mm) of AirwayScore::by_radius: sub-millimetre branches, the 0.75 mm the
// robustness goal counts from, and segmental to lobar sizes.
inline constexpr double kRadiusBinsMm[] = {0.0, 0.75, 1.5, 3.0, 1e9};
// ATM'22 measures of a predicted lumen against the truth tree and lumen.
AirwayScore score_airways(const Mask& predicted, const Tree& truth, const Mask& truth_lumen);

struct TreeScore {
  int truth_branches = 0, matched = 0;  // among truth branches of radius >= min_radius
  double centreline_mean_mm = 0, centreline_p95_mm = 0;
  double radius_error_mm = 0, radius_error_voxels = 0, radius_bias_mm = 0;
  int generations_checked = 0, generations_right = 0;
  // Matched branches of a truth lobe (its lobar bronchus and below) and those the extracted tree
  // names with that lobe (skeleton::name_bronchi).
  int lobes_checked = 0, lobes_right = 0;
  bool root_in_trachea = false;
  std::map<int, int> generation_offsets;  // extracted minus truth generation -> branches
};
TreeScore score_tree(const Tree& extracted, const Tree& truth, const Mask& truth_labels, double min_radius_mm);

double dice(const Mask& a, const Mask& b);

struct EvalInputs {
  std::filesystem::path truth_dir;            // a phantom folder (ct.nii.gz, truth/)
  std::filesystem::path segmentation_dir;     // lungs, airways, vessels .nii.gz
  std::optional<std::filesystem::path> tree;  // airway_tree.json
};
json evaluate(const EvalInputs& in);
std::string format_table(const json& score);

}  // namespace lungplan::phantom
