#pragma once
// The backward planner (Algorithms 1 and 2 of the paper): an RRT of needle configurations grown
// from the target; with probability Pr_start a new target orientation (several intertwined
// trees), with Pr_bias a sample from the volume of B's cylinders, otherwise a sample in the
// target's planning region; each sample steered to from the nearest node that can reach it under
// the curvature limit, by a step s along the arc; samples that no sphere of B can satisfy the
// three geometric constraints of Fig. 6 for are rejected; a node inside P tries a piercing tube.
// Anytime: after a plan it keeps growing the same trees and keeps the cheapest plan (better than
// the paper's restart: it does not throw the explored trees away), never extending a node whose
// cost alone already exceeds the best plan's.
#include <string>

#include "planner/environment.hpp"
#include "planner/plan.hpp"
#include "planner/settings.hpp"

namespace lungplan::planner {

struct PlanRequest {
  std::string id;
  Vec3 target = Vec3::Zero();  // LPS
  Settings settings;
  int threads = 1;
};

// Plans for one target within settings.time_limit_s. A target that cannot be planned for
// (outside the volume or the lungs, in an obstacle) is an input error; no plan in the time is a
// Plan with found = false and the reason in details["reason"].
Plan plan_backward(const Environment& env, const PlanRequest& request);

}  // namespace lungplan::planner
