#pragma once
// The CT as the last word on a plan (docs/planner.md, "The CT check"): the needle's and the tube's
// paths sampled in the CT itself, so that soft tissue no mask holds (a vessel the segmentation
// missed, the wall of an airway it did not keep) refuses the plan. The threshold is the scan's own
// (core/tissue.hpp). Used by the independent checker (verify.cpp) when the plan came from a CT.
#include <string>
#include <vector>

#include "core/json.hpp"
#include "core/tissue.hpp"
#include "core/volume.hpp"
#include "planner/plan.hpp"

namespace lungplan::planner {

struct CtCheckInputs {
  const CtVolume* ct = nullptr;  // on any grid (sampled in world coordinates)
  TissueStats tissue;
  const Mask* airways = nullptr;  // the lumen the tube leaves: its wall is crossed on purpose
  const Mask* lungs = nullptr;    // outside them the masks say what is there: not sampled
  double airway_wall_mm = 1.5;    // the wall crossed, beyond the lumen
  double needle_radius_mm = 0.5, tube_radius_mm = 1.0;
  double margin_mm = 0;  // kept beyond the contact distance (the planner's clearance margin; 0 in lungplan-verify)
};

struct CtVerdict {
  std::vector<std::string> violations;
  json measures = json::object();  // "ct": threshold, the needle's HU profile, the highest HU on each path
};

// Samples every 0.1 mm along the needle (and the tube): the highest HU (trilinear) over the axis and
// sixteen points round it at the instrument's radius plus half the CT voxel's diagonal (the masks'
// contact rule). Any sample above the threshold is soft tissue on the path, a violation, except where the
// needle ends inside the target's own tissue (the stretch that reaches the target, when the target
// reads as soft tissue, and 1.5 mm before it: a nodule's rim), within the waived distance of a
// given start, and for the tube within its wall allowance of the lumen (where it pierces out).
CtVerdict check_ct(const Plan& plan, const CtCheckInputs& in);

// The scan's soft-tissue threshold for the check, over the masks' parenchyma (obstacles free) and
// the large vessels' cores; the CT taken at each mask voxel's centre when it lies on another grid.
// The planner's environment and lungplan-verify measure it alike, so that they agree.
TissueStats tissue_stats_on(const CtVolume& ct, const Mask& lungs, const Mask& obstacles, const Mask& vessels);

}  // namespace lungplan::planner
