#pragma once
#include <cstdint>
#include <string>

namespace lungplan::planner {

struct Settings {
  std::string planner = "backward";  // "backward" (Algorithms 1-2) or "forward" (the baseline)
  double time_limit_s = 10;          // per target
  bool first_only = false;           // stop at the first plan instead of improving cost
  std::int64_t seed = 1;
  std::string cost = "risk";         // "risk" (integral of the risk map), "clearance" or "length"
  double step_mm = 5.0;              // RRT step s along the needle arc
  double tube_step_mm = 0.5;         // step z along the piercing tube
  double pr_start = 0.05;            // Pr_start: new target orientation
  double pr_bias = 0.1;              // Pr_bias: sample from B's cylinders
  bool geometric_constraints = true; // Fig. 6 sample rejection
  bool aim_tubes = true;             // aim piercing tubes at B (not in the paper)
  double pr_shot = 0.5;              // with aim_tubes: one-arc shots from the target to B
  bool tube_sweep = true;            // with aim_tubes: sweep B's tubes when the trees find nothing (planner/sweep.hpp)
  std::int64_t sweep_after_iterations = 20000;  // of the first search, before the sweep
  double sweep_angle_deg = 2.0;      // the sweep's spacing of tube directions
  bool tube_avoids_fissures = false; // the tube's obstacles include the fissures (the paper: vessels only)
  double forward_start_timeout_s = 3.0;  // forward planner: give up on a start after this
  double target_margin_mm = 0;       // extra clearance required at the target
};

}  // namespace lungplan::planner
