#pragma once
// A found plan's robustness margin, after Hoelscher et al. ("Safe start regions", T-RO 2025): how
// far the procedure's errors may move the needle's start before the needle can no longer reach the
// target within the constraints. Five errors, each a model of what happens (margin_models()):
//  - base (mm): the tube's base moved along the tube and both ways across it (six directions;
//    the needle's start moves with it, its direction kept);
//  - direction (deg): the tube turned about its base toward six azimuths (the needle's start
//    swings on the tube's length): the tube's own deflection, the tip's angle;
//  - tip_along (mm): the bronchoscope's tip off along its axis, its cylinder of B (two
//    directions), as navigation misplaces it along the airway (CT-to-body divergence, breathing);
//  - tip_across (mm): the tip off across that axis (four directions);
//  - depth (mm): the tube inserted deeper or shallower than planned (two directions; its base
//    kept, the needle's start moves along the tube).
// Each is moved by the levels kLevelsMm or kLevelsDeg. From each moved start the needle is planned
// again, boundedly: the exact reach bound, then the planner's one- and two-arc shots
// (kinematics.hpp), each piece clear of the needle's obstacles in the target's region. An error's
// margin is the largest level that every direction survives; the next level's first failure ends
// it, and so does the time budget (then `complete` is false). A start the shots cannot reach may
// still be reached by a longer search, so the margin is a lower bound.
//
// Witnesses make a margin checkable: for every moved start counted, the needle found from it (its
// arcs). settle_margin() has the independent verifier pass each as a needle-only plan and lowers
// each error's margin to what its valid witnesses support; lungplan-verify checks them again
// (planner/verify.hpp, verify_margin) and refuses a plan whose margin claims more.
#include <array>
#include <iterator>
#include <optional>
#include <span>
#include <string_view>
#include <vector>

#include "core/json.hpp"
#include "planner/environment.hpp"
#include "planner/kinematics.hpp"
#include "planner/plan.hpp"

namespace lungplan::planner {

inline constexpr double kLevelsMm[] = {0.5, 1, 1.5, 2, 3, 4, 5, 6, 8, 10};
inline constexpr double kLevelsDeg[] = {0.5, 1, 2, 3, 4, 5, 6, 8, 10, 15};

enum class MarginKind : std::uint8_t { base, direction, tip_along, tip_across, depth };

// What an error is: its name in the plan file ("<field>" in details.margin), its unit, the
// directions each level is tried in, its levels and what it models.
struct MarginModel {
  MarginKind kind;
  std::string_view name, field, unit;
  int directions;
  bool degrees;  // levels kLevelsDeg (else kLevelsMm)
  std::string_view models;
};
const std::array<MarginModel, 5>& margin_models();
const MarginModel& margin_model(MarginKind kind);
// The levels an error is tried at: kLevelsDeg for the direction, kLevelsMm for the others.
inline std::span<const double> margin_levels(const MarginModel& model) {
  if (model.degrees) return kLevelsDeg;
  return kLevelsMm;
}

// One moved start counted, and the needle found from it.
struct Witness {
  MarginKind kind = MarginKind::base;
  double level = 0;
  int k = 0;  // the direction
  Pose start;
  std::vector<Arc> arcs;
  json to_json() const;
  static Witness from_json(const json& j, const std::string& what);  // input errors name `what`
};

struct Margin {
  double base_mm = 0;        // every base moved this far still reaches the target
  double direction_deg = 0;  // every direction turned this far does
  double tip_along_mm = 0, tip_across_mm = 0, depth_mm = 0;
  bool own_start = false;   // whether a shot reaches the target from the plan's own needle start
  long starts_planned = 0;  // moved starts planned again
  bool complete = true;     // false when the budget ran out first
  double time_s = 0;
  // The tip's errors need the bronchoscope's tip (a plan with all three stages).
  bool tip_errors = false;
  std::vector<Witness> witnesses;
  long witnesses_refused = 0;  // by the independent verifier (settle_margin)
  double& value(MarginKind kind);
  double value(MarginKind kind) const;
  json to_json() const;
};

// A needle from `start` to `target` in `region` (its pieces), when the reach bound allows one and
// a shot is clear; nullopt otherwise.
std::optional<std::vector<Arc>> needle_to(const Environment& env, int region, const Pose& start, const Vec3& target);

inline constexpr int kMarginDirections = 6;
// The needle's start with the plan's tube base moved `mm` toward direction k (along the tube,
// back, and both ways across it), and with the tube turned `deg` about its base toward azimuth k.
Pose moved_start(const Plan& plan, double mm, int k);
Pose turned_start(const Plan& plan, double deg, int k);
// The needle's start under error `kind` at `level`, toward direction k (0 <= k < its directions).
Pose margin_start(const Plan& plan, MarginKind kind, double level, int k);

// The needle-only plan a witness stands for: from its start along its arcs to the target.
Plan witness_plan(const Witness& w, const Vec3& target);

// planner.cost margin: a plan's risk integral weighted by its margin, (risk + 1) / (1 + base_mm +
// direction_deg / 2); kMarginWeightFloor is the least weight (both margins at their largest level).
inline constexpr double kMarginWeightFloor =
    1.0 / (1.0 + kLevelsMm[std::size(kLevelsMm) - 1] + 0.5 * kLevelsDeg[std::size(kLevelsDeg) - 1]);
double margin_weighted(double risk, const Margin& m);

// planner.cost robust: (risk + 1) x (1 + kRobustPenalty x shortfall) - 1, the shortfall the sum
// over the least millimetre margin and the direction's of how far each falls short of its minimum,
// as a fraction of it (0 for a robust plan, whose cost is its risk; at most 2). The 1 keeps a
// fragile plan dear even where the risk map is zero. Never below the risk, so a candidate with
// more risk than the best so far cannot win: the search prunes as it does for risk.
inline constexpr double kRobustPenalty = 10.0;
double margin_shortfall(const Margin& m, double min_mm, double min_deg);
double robust_cost(double risk, const Margin& m, double min_mm, double min_deg);

// A plan file's margin (details.margin) as the reviews and summary.csv show it: the least of its
// millimetre errors (base, tip along and across, depth) and its direction, flagged "fragile" under
// kFragileMm or kFragileDeg, "unverified" without witnesses, "robust" otherwise.
inline constexpr double kFragileMm = 2.0, kFragileDeg = 3.0;
struct MarginSummary {
  bool present = false, witnessed = false, complete = true;
  double least_mm = 0, direction_deg = 0;
  std::string least_of;      // which error the least is ("base", "tip_across", ...)
  std::string flag() const;  // "robust", "fragile", "unverified" or "" (no margin)
  std::string text() const;  // each error's figure in words, the flag last
  json figures = json::object();
};
MarginSummary summarize_margin(const json& margin);

// The margin of a found full plan (its tube and needle), within `budget_s` seconds, with a witness
// for every moved start counted.
Margin robustness_margin(const Environment& env, int region, const Plan& plan, double budget_s);

// Each witness passed by the independent verifier (needle-only, on the environment's masks); each
// error's margin lowered to the largest level whose every direction has a valid witness, and the
// witnesses above it dropped.
void settle_margin(const Environment& env, const Plan& plan, Margin& m);

}  // namespace lungplan::planner
