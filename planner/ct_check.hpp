#pragma once
// The CT as the last word on a plan (docs/planner.md, "The CT check"): the needle's and the tube's
// paths sampled in the CT itself, so that soft tissue no mask holds (a vessel the segmentation
// missed, the wall of an airway it did not keep) refuses the plan. The threshold is the scan's own
// (core/tissue.hpp). Used by the independent checker (verify.cpp) when the plan came from a CT.
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "core/json.hpp"
#include "core/tissue.hpp"
#include "core/volume.hpp"
#include "planner/plan.hpp"

namespace lungplan::planner {

// The highest HU in each 4 x 4 x 4 block of a CT's voxels: a bound on any trilinear sample near a
// point, so that the check samples the ring round a point only where a sample could reach the
// threshold (most of a path runs through parenchyma some 450 HU below it). Exact: a sample never
// exceeds its eight voxels, and the bound covers every voxel a sample within the radius reads.
//
// With a threshold and the lungs, also each voxel's distance to the nearest voxel above the
// threshold (the exact distance transform, floored to 0.1 mm and capped at 12 mm), over the lungs'
// box and 12 mm round it: a path's points farther than a ring and a voxel diagonal from any such
// voxel need no sample at all, and the check steps over them (ct_clear).
struct CtBlocks {
  static constexpr std::int64_t kSide = 4;
  static constexpr double kHotStepMm = 0.1, kHotCapMm = 12.0;
  Index3 size{0, 0, 0};
  std::vector<std::int16_t> max;
  double hot_hu = 0;                          // the threshold the distances are to (with `hot` not empty)
  Index3 hot_lo{0, 0, 0}, hot_size{0, 0, 0};  // the distances' box on the CT's grid
  std::vector<std::uint8_t> hot;              // tenths of a mm; 0 (nothing known) beyond the trusted box
  static std::shared_ptr<const CtBlocks> build(const CtVolume& ct);
  // `slab`: the slices whose distances are computed at once (its floats are what is held).
  static std::shared_ptr<const CtBlocks> build(const CtVolume& ct, double threshold_hu, const Mask& lungs,
                                               std::int64_t slab = 48);
  // The highest voxel any trilinear sample within `radius` mm of a point reads, the point given
  // as its continuous index `x` on the CT's grid `g`.
  double bound(const Grid& g, const Vec3& x, double radius) const;
  // A lower bound (mm) on the distance from voxel (i, j, k) of the CT to a voxel above hot_hu (0
  // where nothing is known).
  double hot_distance(std::int64_t i, std::int64_t j, std::int64_t k) const {
    i -= hot_lo[0], j -= hot_lo[1], k -= hot_lo[2];
    if (i < 0 || j < 0 || k < 0 || i >= hot_size[0] || j >= hot_size[1] || k >= hot_size[2]) return 0;
    return kHotStepMm * hot[std::size_t((k * hot_size[1] + j) * hot_size[0] + i)];
  }
};

struct CtCheckInputs {
  const CtVolume* ct = nullptr;  // on any grid (sampled in world coordinates)
  TissueStats tissue;
  const Mask* airways = nullptr;  // the lumen the tube leaves: its wall is crossed on purpose
  const Mask* lungs = nullptr;    // outside them the masks say what is there: not sampled
  double airway_wall_mm = 1.5;    // the wall crossed, beyond the lumen
  double needle_radius_mm = 0.5, tube_radius_mm = 1.0;
  double margin_mm = 0;  // kept beyond the contact distance (the planner's clearance margin; 0 in lungplan-verify)
  const CtBlocks* blocks = nullptr;  // the CT's block bounds (none: every ring is sampled)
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
// Whether check_ct finds no violation, stopped at the first (no measures): for the planner's
// candidates, most of which fail.
bool ct_clear(const Plan& plan, const CtCheckInputs& in);

// The scan's soft-tissue threshold for the check, over the masks' parenchyma (obstacles free) and
// the large vessels' cores; the CT taken at each mask voxel's centre when it lies on another grid.
// The planner's environment and lungplan-verify measure it alike, so that they agree.
TissueStats tissue_stats_on(const CtVolume& ct, const Mask& lungs, const Mask& obstacles, const Mask& vessels);

}  // namespace lungplan::planner
