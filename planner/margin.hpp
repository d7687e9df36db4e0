#pragma once
// A found plan's robustness margin, after Hoelscher et al. ("Safe start regions", T-RO 2025): how
// far the piercing tube's base may move, and how far its direction may turn, before the needle
// can no longer reach the target within the constraints.
//
// The base is moved by each of kLevelsMm in six directions (along the tube and both ways across
// it; the needle's start moves with it, its direction kept), the direction turned by each of
// kLevelsDeg about the base toward six azimuths (the needle's start swings on the tube's length).
// From each moved start the needle is planned again, boundedly: the exact reach bound, then the
// planner's one- and two-arc shots (kinematics.hpp), each piece clear of the needle's obstacles
// in the target's region. The margin is the largest level that every direction survives; the
// next level's first failure ends the search, and so does the time budget (then `complete` is
// false). A start the shots cannot reach may still be reached by a longer search, so the margin is
// a lower bound.
#include <iterator>
#include <optional>
#include <vector>

#include "core/json.hpp"
#include "planner/environment.hpp"
#include "planner/kinematics.hpp"
#include "planner/plan.hpp"

namespace lungplan::planner {

inline constexpr double kLevelsMm[] = {0.5, 1, 1.5, 2, 3, 4, 5, 6, 8, 10};
inline constexpr double kLevelsDeg[] = {0.5, 1, 2, 3, 4, 5, 6, 8, 10, 15};

struct Margin {
  double base_mm = 0;        // every base moved this far still reaches the target
  double direction_deg = 0;  // every direction turned this far does
  bool own_start = false;    // whether a shot reaches the target from the plan's own needle start
  long starts_planned = 0;   // moved starts planned again
  bool complete = true;      // false when the budget ran out first
  double time_s = 0;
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

// planner.cost margin: a plan's risk integral weighted by its margin, (risk + 1) / (1 + base_mm +
// direction_deg / 2); kMarginWeightFloor is the least weight (both margins at their largest level).
inline constexpr double kMarginWeightFloor =
    1.0 / (1.0 + kLevelsMm[std::size(kLevelsMm) - 1] + 0.5 * kLevelsDeg[std::size(kLevelsDeg) - 1]);
double margin_weighted(double risk, const Margin& m);

// The margin of a found full plan (its tube and needle), within `budget_s` seconds.
Margin robustness_margin(const Environment& env, int region, const Plan& plan, double budget_s);

}  // namespace lungplan::planner
