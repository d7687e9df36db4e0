#pragma once
// What the planner plans in: the workspace's masks, risk map, airway tree and reach sets, with
// constant-time clearance lookups from exact distance transforms (instead of the paper's
// nearest-neighbour search over obstacle voxels).
//
// Collision (Eq. 1): a point is in collision when it lies within r_voxel (half the voxel
// diagonal plus the needle's radius) of an obstacle voxel's centre. The distance transform
// gives the distance D(c) from each voxel centre c to the nearest obstacle centre; for a point
// p whose nearest voxel centre is c, the nearest obstacle is at least D(c) - |p - c| away, so
// the test `D(c) - |p - c| > r_voxel` never accepts a point that is in collision.
#include <array>
#include <atomic>
#include <filesystem>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <string>

#include "core/artifacts.hpp"
#include "core/filters.hpp"
#include "core/provenance.hpp"
#include "core/robot.hpp"
#include "core/tree.hpp"
#include "core/volume.hpp"
#include "planner/ct_check.hpp"
#include "planner/kinematics.hpp"
#include "planner/settings.hpp"
#include "planner/targets.hpp"
#include "skeleton/reach.hpp"
#include "skeleton/scope.hpp"

namespace lungplan::planner {

// A distance field over a box of the grid (0 on obstacles; beyond the box, 0).
// A distance field over a box of the lungs' grid: computed, or mapped from the workspace's
// reach/fields/ (written by the reach stage), the same values either way.
struct DistanceField {
  Grid grid;                          // the box
  const float* dist = nullptr;        // mm, one per voxel of the box
  std::shared_ptr<const void> owner;  // what holds dist: a FloatVolume or a mapped file
  float at(std::int64_t i, std::int64_t j, std::int64_t k) const { return dist[grid.linear(i, j, k)]; }
  // Takes a computed field over.
  static DistanceField own(FloatVolume v);
  // Lower bound on the distance from p to the nearest obstacle voxel centre.
  double lower_bound(const Vec3& p) const;
  // Upper bound on it (infinite beyond the box).
  double upper_bound(const Vec3& p) const;
};

// The small-vessel risk map on the lungs' grid: every nonzero voxel lies in `box`, whose voxels
// are at `data` (the reach stage's crop, reach/fields/risk.nii, mapped; or the segmentation's
// whole volume, read). Lookups index the lungs' grid, so either gives the same value everywhere.
struct RiskMap {
  Grid grid;  // the lungs'
  Box box;
  const float* data = nullptr;
  std::shared_ptr<const void> owner;  // a FloatVolume or a mapped file
  float at_world(const Vec3& p) const;
};

// What stops a piercing tube at a point outside the lumen.
enum class TubeBlock { none, obstacle, region };

// What an environment is made of: the masks on the lungs' grid (regions labelled), the risk map,
// the airway tree and the reach sets, and where stored distance fields may be mapped from. Read
// from a workspace (Environment::read), or made in memory by a stage body or a test.
struct EnvironmentInputs {
  Mask lungs, airways, vessels, obstacles;
  RiskMap risk;              // on the lungs' grid; all zero when its data is null
  bool risk_mapped = false;  // mapped from reach/fields/risk.nii
  Tree tree;
  skeleton::Reach reach;
  json region_names = json::object();  // label -> name
  Workspace stored_fields;             // whose reach/fields/ are mapped when they fit; root "" = none
  // The CT the masks were made from, on any grid (null: masks without a CT), shared with whoever
  // else holds it (lungplan serve's slices): every plan is then also checked in the CT itself
  // (planner/ct_check.hpp) before it is kept.
  std::shared_ptr<const CtVolume> ct;
  // Clearance the planner keeps beyond the checker's contact distance (planner.clearance_margin_mm):
  // the masks' edges are a voxel's guess, and a plan that grazes them at the contact distance
  // grazes the anatomy.
  double clearance_margin_mm = 0;
};

// The needle's given start (the needle-only problem): every needle obstacle voxel whose centre
// lies within waived_mm of its point is left out of the needle fields.
struct NeedleStart {
  Pose pose;
  double waived_mm = 0;
};

class Environment {
 public:
  // Reads segmentation/, skeleton/airway_tree.json and reach/reach.json of a workspace. The
  // tube's obstacles are the large vessels, and the fissures too when the rule blocks them.
  // The lung and obstacle masks, which the plan stage reads first (quick_target_problems) and
  // then hands to load() so that they are read once.
  struct PlacementMasks {
    Mask lungs, obstacles;
  };
  static PlacementMasks read_placement(const Workspace& workspace);
  static EnvironmentInputs read(const Workspace& workspace, PlacementMasks* preloaded = nullptr);
  // The environment of the inputs, for a robot, a tube rule and, for the needle-only problem, a
  // given needle start: its tube and airway fields made (or mapped) here, each region's needle
  // field on first use. Nothing changes after that but the needle fields made once.
  Environment(EnvironmentInputs inputs, const RobotSettings& robot, const TubeRule& tube_rule = {},
              std::optional<NeedleStart> start = std::nullopt);
  static Environment load(const Workspace& workspace, const RobotSettings& robot, const TubeRule& tube_rule = {},
                          PlacementMasks* preloaded = nullptr, std::optional<NeedleStart> start = std::nullopt) {
    return Environment(read(workspace, preloaded), robot, tube_rule, start);
  }
  // Builds every distance field the planner uses (both tube rules' obstacles, the airways, each
  // planning region's needle obstacles) from a workspace's segmentation and writes them to
  // `fields_root`/fields/ (the reach stage's folder), with the risk map cropped to its nonzero
  // voxels and uncompressed: load() then maps them instead of building or decompressing them. `airways` is the
  // workspace's airway mask, which the reach stage has read already. Returns the files written, relative to
  // fields_root.
  static std::vector<std::string> write_fields(const Workspace& workspace, const Mask& airways,
                                               const std::filesystem::path& fields_root, const Provenance& provenance);

  const Grid& grid() const { return lungs_.grid; }
  const RobotSettings& robot() const { return robot_; }
  double r_voxel() const { return grid().half_diagonal() + 0.5 * robot_.needle_diameter_mm + margin_mm_; }
  double r_tube_voxel() const { return grid().half_diagonal() + 0.5 * robot_.tube_diameter_mm + margin_mm_; }
  double clearance_margin_mm() const { return margin_mm_; }

  // The planning region (lung or lobe label) at a point, 0 outside.
  int region_at(const Vec3& p) const { return lungs_.at_world(p, 0); }
  std::string region_name(int label) const;
  bool in_airway(const Vec3& p) const { return airways_.at_world(p, 0) != 0; }
  bool in_lung(const Vec3& p) const { return region_at(p) != 0; }
  float risk_at(const Vec3& p) const { return risk_.at_world(p); }

  // Needle obstacles for a planning region: airways, large vessels, fissures and everything
  // outside the region. Mapped or built on first use per region, once (a planner's setup() asks
  // for its target's region before its threads start); from then on a lock-free read of a field
  // that never changes, safe from any number of threads.
  const DistanceField& needle_field(int region) const;
  // Needle-only planning (planner/needle.hpp): the needle's given start pose, round which needle
  // obstacles are waived (the needle fields are then built, not mapped from the workspace).
  const std::optional<Pose>& needle_start() const { return needle_start_; }
  double start_clearance_waived_mm() const { return start_waived_mm_; }
  // The piercing tube's rule: its obstacles are the large vessels, and the fissures when the rule
  // blocks them; under TubeRegion::lobe it stays in the target's region beyond the airway wall.
  const TubeRule& tube_rule() const { return tube_rule_; }
  bool tube_avoids_fissures() const { return tube_rule_.fissures_blocked(); }

  // Clear for the needle: no needle obstacle voxel centre within r_voxel of p, the verifier's
  // test. The field's bounds decide almost everywhere; in the band where they cannot (the
  // nearest centre of p's voxel lies within half a voxel diagonal of the threshold), the voxels
  // round p are scanned.
  bool needle_free(int region, const Vec3& p) const {
    const DistanceField& f = needle_field(region);
    const double r = r_voxel();
    if (f.lower_bound(p) > r) return true;
    if (f.upper_bound(p) <= r) return false;
    return nearest_needle_obstacle(region, p, r) > r;
  }
  // The distance from p to the nearest needle obstacle voxel centre of `region` (obstacles
  // waived round the needle's start left out), when it is at most `radius`; radius + 1 otherwise.
  double nearest_needle_obstacle(int region, const Vec3& p, double radius) const;
  double needle_clearance(int region, const Vec3& p) const { return needle_field(region).lower_bound(p) - r_voxel(); }
  bool tube_free(const Vec3& p) const { return tube_field_.lower_bound(p) > r_tube_voxel(); }
  // A point of the tube outside the lumen: clear of the tube's obstacles, and under the lobe rule
  // inside `region` or within the airway wall (for sure: the verifier's exact test then agrees).
  TubeBlock tube_block(int region, const Vec3& p) const;
  // The first point of the segment a -> b (a excluded) where the lobe rule fails, sampled every
  // 0.05 mm except where the region's distance field shows the whole stretch inside; nullopt when
  // none does (always under TubeRegion::vessels).
  std::optional<Vec3> tube_leaves_region(int region, const Vec3& a, const Vec3& b) const;
  // Within the rule's airway wall of the lumen, for sure (the nearest lumen voxel centre at most
  // airway_wall_mm away).
  bool within_tube_wall(const Vec3& p) const { return airways_field_.upper_bound(p) <= tube_rule_.airway_wall_mm; }
  // Where a tube is piercing out of the airway: within kPiercingZoneMm of the lumen, even where the
  // lung mask (the pleura) leaves the tissue around a central bronchus out. Not the tube rule's
  // airway_wall_mm (1.5 mm by default, a user's setting: where the tube may lie outside the lung
  // under tube_region lobe); this is the search's own, fixed, test of where the wall is crossed.
  bool in_piercing_zone(const Vec3& p) const { return airways_field_.lower_bound(p) <= kPiercingZoneMm; }
  // A lower bound on the distance from p to the nearest airway voxel centre (mm).
  double airway_distance(const Vec3& p) const { return airways_field_.lower_bound(p); }
  static constexpr double kPiercingZoneMm = 2.0;  // the wall (about 1-1.5 mm) and half a voxel
  // Cost density at a point for the chosen cost (per mm of path).
  double cost_density(CostKind kind, int region, const Vec3& p) const;

  // Why a target cannot be planned for ("" when it can).
  std::string target_problem(const Vec3& target, double margin_mm) const;
  // The part of target_problem that the lung and obstacle masks alone answer (outside the volume
  // or the lungs, inside an obstacle), for each target, read from a workspace before anything
  // heavy is loaded; each message as the planner gives it ("target ID (x, y, z) LPS: ...") or
  // empty.
  static std::vector<std::string> quick_target_problems(const PlacementMasks& masks,
                                                        const std::vector<Target>& targets);

  const Tree& airway_tree() const { return tree_; }
  const skeleton::Reach& reach() const { return reach_; }
  // The room to the airway wall inside the lumen, for the bronchoscope's path.
  const skeleton::LumenField& lumen() const { return lumen_; }
  const Mask& lungs() const { return lungs_; }
  const Mask& airways() const { return airways_; }
  const Mask& vessels() const { return vessels_; }
  const Mask& obstacles() const { return obstacles_; }
  // The CT check's inputs (planner/ct_check.hpp) when the environment has its CT: the scan's
  // soft-tissue threshold measured once, over these masks' parenchyma.
  std::optional<CtCheckInputs> ct_check() const;
  const TissueStats* tissue() const { return ct_ ? &tissue_ : nullptr; }
  json region_names() const { return region_names_; }
  // How many distance fields were mapped from the workspace's reach/fields/ (not built) so far.
  int fields_mapped() const { return fields_mapped_->load(); }
  // Whether the risk map was mapped from reach/fields/risk.nii (not read from the segmentation).
  bool risk_mapped() const { return risk_mapped_; }

 private:
  RobotSettings robot_;
  Mask lungs_, airways_, vessels_, obstacles_;
  std::shared_ptr<const CtVolume> ct_;
  TissueStats tissue_;
  std::shared_ptr<const CtBlocks> ct_blocks_;  // the CT check's block bounds (planner/ct_check.hpp)
  double margin_mm_ = 0;
  RiskMap risk_;
  bool risk_mapped_ = false;
  Tree tree_;
  skeleton::Reach reach_;
  skeleton::LumenField lumen_;
  DistanceField tube_field_;
  DistanceField airways_field_;
  Workspace ws_;  // where stored fields are looked for
  TubeRule tube_rule_;
  // The lobe rule's test at one point: outside the region, the lumen and the airway wall.
  bool outside_tube_region(int region, const Vec3& p) const;
  json region_names_ = json::object();
  // One slot per region label (labels are bytes): each field is made once (std::call_once, whose
  // fast path after that is one atomic load) and then only read.
  struct FieldSlot {
    std::once_flag once;
    std::unique_ptr<const DistanceField> field;
  };
  std::unique_ptr<std::array<FieldSlot, 256>> needle_fields_ = std::make_unique<std::array<FieldSlot, 256>>();
  std::optional<Pose> needle_start_;
  double start_waived_mm_ = 0;
  std::unique_ptr<std::atomic<int>> fields_mapped_ = std::make_unique<std::atomic<int>>(0);
  // The field of `box` mapped from `file` (empty: none) when it holds it, else built from the
  // obstacle mask that `obstacle` makes (only then).
  DistanceField stored_or_built(const std::filesystem::path& file, const Box& box,
                                const std::function<Mask()>& obstacle) const;
};

DistanceField make_field(const Mask& obstacle, const Box& box);

// Why a target cannot be planned for by the lung and obstacle masks alone (outside the volume or
// the lungs, inside a large vessel, an airway or on a fissure), or empty.
std::string placement_problem(const Mask& lungs, const Mask& obstacles, const Vec3& target);
// A target's problem as the planner reports it: "target ID (x, y, z) LPS: problem".
std::string target_message(const std::string& id, const Vec3& target, const std::string& problem);

}  // namespace lungplan::planner
