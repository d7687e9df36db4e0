#pragma once
#include <cstdint>
#include <optional>
#include <string>

#include <nlohmann/json.hpp>

#include "core/config_fwd.hpp"

namespace lungplan::planner {

// The planners (planner/planner.hpp): backward = Algorithms 1-2 of the paper, forward = the
// baseline after Kuntz et al., needle_only = the needle alone from a given start pose
// (planner/needle.hpp). A new planner is one class and one value here.
enum class PlannerKind { backward, forward, needle_only };
NLOHMANN_JSON_SERIALIZE_ENUM(PlannerKind, {{PlannerKind::backward, "backward"},
                                           {PlannerKind::forward, "forward"},
                                           {PlannerKind::needle_only, "needle_only"}})

// What a plan's cost integrates along the needle (and the tube outside the airway): the risk
// map, the inverse of the clearance, or plain length.
// margin: the risk's integral, weighted by the plan's robustness margin (planner/margin.hpp).
// robust: the risk's integral of a plan whose margin reaches min_margin_mm and min_margin_deg; a
// plan short of either costs (risk + 1) x (1 + kRobustPenalty x its shortfall) - 1 (margin.hpp), so the
// least risk among robust plans wins, and the largest margin when none is robust.
// Whether a planner plans from a given start pose (the needle alone, planner.start_pose) rather
// than from the trachea (all three stages).
inline bool plans_from_given_start(PlannerKind kind) { return kind == PlannerKind::needle_only; }

enum class CostKind { risk, clearance, length, margin, robust };
NLOHMANN_JSON_SERIALIZE_ENUM(CostKind, {{CostKind::risk, "risk"},
                                        {CostKind::clearance, "clearance"},
                                        {CostKind::length, "length"},
                                        {CostKind::margin, "margin"},
                                        {CostKind::robust, "robust"}})
// Whether a cost kind weighs the plan by its robustness margin (computed for each candidate).
inline bool weighs_margin(CostKind k) { return k == CostKind::margin || k == CostKind::robust; }

// Where the piercing tube may run once it has left the airway lumen.
//  - lobe: inside the target's planning region (its lobe, or its lung where lobes are not
//    known), except within the airway wall round the lumen, and clear of the fissures; so a tube
//    never tunnels through the hilum or the mediastinum and never crosses the pleura.
//  - vessels: anywhere clear of the large vessels (the letter of the paper's Section IV).
enum class TubeRegion { lobe, vessels };
NLOHMANN_JSON_SERIALIZE_ENUM(TubeRegion, {{TubeRegion::lobe, "lobe"}, {TubeRegion::vessels, "vessels"}})

// The bronchial wall that the tube pierces lies outside the lumen mask and, round the central
// bronchi, outside the lung mask too (the mask ends at the pleura). Segmental and lobar bronchi
// have walls of about 1-1.5 mm on CT (main bronchi about 2 mm), so 1.5 mm of tube beyond the
// lumen is allowed anywhere; beyond that, the lobe rule applies.
inline constexpr double kDefaultAirwayWallMm = 1.5;

// The tube's rule as one value: what the environment checks and what a plan file records.
struct TubeRule {
  TubeRegion region = TubeRegion::lobe;
  bool avoids_fissures = false;  // under `vessels`: the fissures are tube obstacles too (always under `lobe`)
  double airway_wall_mm = kDefaultAirwayWallMm;
  bool fissures_blocked() const { return region == TubeRegion::lobe || avoids_fissures; }
};

struct Settings {
  PlannerKind planner = PlannerKind::backward;
  double time_limit = 10;            // s, per target
  std::int64_t iteration_limit = 0;  // per search thread; 0 = only the time limit
  bool first_only = false;           // stop at the first plan instead of improving cost
  bool local_optimisation = false;   // polish each plan kept by a local search (planner/polish.hpp)
  std::int64_t seed = 1;
  CostKind cost = CostKind::robust;   // robust by default: docs/planner.md, "The robustness margin"
  double step_mm = 5.0;               // RRT step s along the needle arc
  double tube_step_mm = 0.5;          // step z along the piercing tube
  double pr_start = 0.05;             // Pr_start: new target orientation
  double pr_bias = 0.1;               // Pr_bias: sample from B's cylinders
  bool geometric_constraints = true;  // Fig. 6 sample rejection
  bool aim_tubes = true;              // aim piercing tubes at B (not in the paper)
  double pr_shot = 0.5;               // with aim_tubes: one-arc shots from the target to B
  bool tube_sweep = true;             // with aim_tubes: sweep B's tubes when the trees find nothing (planner/sweep.hpp)
  std::int64_t sweep_after_iterations = 20000;   // of the first search, before the sweep
  double sweep_angle_deg = 2.0;                  // the sweep's spacing of tube directions
  TubeRegion tube_region = TubeRegion::lobe;     // where the tube may run outside the lumen (TubeRegion)
  bool tube_avoids_fissures = false;             // under tube_region vessels: the fissures are tube obstacles too
  double airway_wall_mm = kDefaultAirwayWallMm;  // tube allowed beyond the lumen anywhere (TubeRule)
  double clearance_margin_mm = 0.25;             // kept beyond the checker's contact distance
  double forward_start_timeout = 3.0;            // s; forward planner: give up on a start after this
  double margin_time_limit = 5.0;         // s for a found plan's robustness margin (planner/margin.hpp); 0 = none
  double min_margin_mm = 3.0;             // cost robust: the least margin of every millimetre error
  double min_margin_deg = 3.0;            // cost robust: the least margin of the tube's direction
  double target_margin_mm = 0;            // extra clearance required at the target
  std::optional<std::string> start_pose;  // needle_only: the needle's start pose file (4x4, targets.frame)
  double goal_tolerance_mm = 0;           // needle_only: the needle may end this near the target
  TubeRule tube_rule() const { return {tube_region, tube_avoids_fissures, airway_wall_mm}; }
};

// The keys of planner.*, relative to the section (settings.cpp), and the rules between them (exit
// 2 naming `where`, the config), registered with the schema (its validate() runs them).
const config::Schema<Settings>& settings_schema();
void validate(const Settings& settings, const std::string& where);

}  // namespace lungplan::planner
