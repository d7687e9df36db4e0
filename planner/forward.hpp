#pragma once
// The forward baseline, after Kuntz et al. as the paper describes it: sample a bronchoscope pose
// in B and a piercing tube from it, then grow a needle RRT from the tube's tip toward the target
// with goal bias Pr_bias, samples constrained to the needle's reachable workspace; give up on a
// start after planner.forward_start_timeout seconds and sample another. It shares collision,
// kinematics, cost, tube checks and verification with the backward planner.
#include <memory>

#include "planner/planner.hpp"

namespace lungplan::planner {

std::unique_ptr<Planner> make_forward_planner(const Environment& env);

}  // namespace lungplan::planner
