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
#include <memory>

#include "planner/planner.hpp"

namespace lungplan::planner {

std::unique_ptr<Planner> make_backward_planner(const Environment& env);

}  // namespace lungplan::planner
