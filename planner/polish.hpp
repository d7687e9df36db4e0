#pragma once
// Local optimisation of a found plan (the paper's future work): the plan's continuous parameters
// moved a little at a time while every constraint holds, as long as the plan gets cheaper or
// clearer and neither worse.
//
// The parameters: the needle's start pose (its point and direction; the piercing tube runs back
// from it along the direction, and extend_tube finds where it meets B, so the tube's base stays
// in B at an allowed angle), and the needle's waypoints, the joints of its arcs. The needle is
// rebuilt from the start pose through the waypoints to the target, each piece the arc that leaves
// the previous one tangentially and passes through the next waypoint (arc_through), so it always
// ends at the target and never bends sharper than the minimum radius. The first waypoints are the
// joints of the plan's own needle (fitted to its poses within kFitToleranceMm), its long arcs
// split at every kPieceMm.
//
// The search is a compass search (Kolda, Lewis and Torczon, SIAM Review 2003): each parameter
// tried a step either way (a start direction tilted four ways), a move kept when the plan's cost
// is lower and its clearance (the needle's least distance from its obstacles) no lower, or its
// clearance higher at no more cost; each waypoint also tried without (one arc fewer); when no
// move helps, the step halves, from kFirstStepMm to kLastStepMm (the same numbers in degrees for
// the direction). Deterministic: no random numbers.
#include <functional>
#include <optional>
#include <vector>

#include "core/json.hpp"
#include "planner/environment.hpp"
#include "planner/kinematics.hpp"
#include "planner/search.hpp"
#include "planner/settings.hpp"

namespace lungplan::planner {

inline constexpr double kFitToleranceMm = 1e-4;  // a joint is found to within a pose (0.25 mm apart)
inline constexpr double kFirstStepMm = 2.0;
inline constexpr double kLastStepMm = 1.0 / 32;
inline constexpr long kPolishEvaluations = 4000;  // at most, per plan
// Fitted arcs longer than this are split into equal pieces at first, so that the needle has joints
// to bend round an obstacle with; a joint that does not help is dropped again by the search.
inline constexpr double kPieceMm = 20.0;

// The joints of a needle given as poses from its start to its end: the points where one
// tangential arc of at least r_min ends and the next begins, chosen greedily (each arc as long as
// the poses stay within `tolerance` mm of it), the needle's end last. Empty when no such arcs fit.
std::vector<Vec3> fit_waypoints(const std::vector<Pose>& needle, double r_min, double tolerance = kFitToleranceMm);

// The same needle with more joints: each arc through `waypoints` from `start` longer than `piece`
// mm split into equal arcs (points on it), so the shape is unchanged.
std::vector<Vec3> split_long_arcs(const Pose& start, const std::vector<Vec3>& waypoints, double r_min, double piece);

// The needle from `start` through `waypoints` (its end last) as poses, every arc of at least
// r_min; nullopt when one would be sharper or turn by more than a half circle.
std::optional<std::vector<Arc>> arcs_through(const Pose& start, const std::vector<Vec3>& waypoints, double r_min);

struct Polished {
  std::vector<Pose> needle;
  TubeResult tube;
  double cost = 0, cost_before = 0;
  double clearance_mm = 0, clearance_before_mm = 0;  // the needle's least distance from its obstacles
  int pieces_before = 0, pieces = 0;
  long evaluations = 0;
  double time_s = 0;
  bool improved() const { return cost < cost_before || clearance_mm > clearance_before_mm; }
  json to_json() const;
};

// The local optimum near a found plan's needle (its poses from the start to the target) in the
// target's region, under the cost `kind`, within kPolishEvaluations or until `stop()`; nullopt
// when the plan's own needle does not fit the parameters (then nothing is changed).
std::optional<Polished> polish(const Environment& env, int region, CostKind kind, double tube_step_mm,
                               const std::vector<Pose>& needle, const std::function<bool()>& stop);

}  // namespace lungplan::planner
