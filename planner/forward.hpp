#pragma once
// The forward baseline, after Kuntz et al. as the paper describes it: sample a bronchoscope pose
// in B and a piercing tube from it, then grow a needle RRT from the tube's tip toward the target
// with goal bias Pr_bias, samples constrained to the needle's reachable workspace; give up on a
// start after planner.forward_start_timeout seconds and sample another. It shares collision,
// kinematics, cost, tube checks and verification with the backward planner.
#include <chrono>
#include <memory>
#include <vector>

#include <ompl/util/RandomNumbers.h>

#include "planner/planner.hpp"
#include "planner/search.hpp"

namespace lungplan::planner {

// A needle RRT grown forward from a pose toward the target, with goal bias Pr_bias and samples
// in the needle's reachable workspace, each step an arc of at most planner.step_mm checked for
// collision; a branch that reaches the target is offered to the BestPlan. The forward planner
// grows one from each tube it samples; the needle-only planner from its given start. Until ptc,
// the first plan under first_only, the iteration limit or planner.forward_start_timeout.
class NeedleTree {
 public:
  NeedleTree(const Environment& env, const PlanRequest& req, int region, ompl::RNG& rng, BestPlan& best,
             Counters& counters, std::chrono::steady_clock::time_point start);
  // One tree from `tip` (the end of `tube`, whose exterior cost the tree starts from).
  void grow(const ompl::base::PlannerTerminationCondition& ptc, const TubeResult& tube, const Pose& tip);

 private:
  struct Node {
    Vec3 p, t;
    int parent = -1;
    double dist = 0, cost = 0;
    Arc arc;  // from the parent forward to here
  };
  // A sample in the needle's reachable workspace from the tree's root.
  Vec3 sample_workspace(const Pose& tip);
  void record(const std::vector<Node>& nodes, int last, const TubeResult& tube);

  const Environment& env_;
  const PlanRequest& req_;
  const Settings& s_;
  int region_;
  ompl::RNG& rng_;
  BestPlan& best_;
  Counters& counters_;
  CostKind kind_;
  double r_min_;
  std::chrono::steady_clock::time_point start_;
};

std::unique_ptr<Planner> make_forward_planner(const Environment& env);

}  // namespace lungplan::planner
