#include "planner/settings.hpp"

#include <string>
#include <vector>

#include "core/config.hpp"
#include "core/error.hpp"

namespace lungplan::planner {

namespace {

// Long because it is the table of the section's parameters, one declaration each.
config::Schema<Settings> declare_settings_schema() {
  config::Schema<Settings> s;
  const std::vector<std::string> pl = {"plan"};
  s.add({.key = "planner",
         .help = "backward = Algorithms 1-2; forward = the baseline after Kuntz et al.; needle_only = the needle alone "
                 "from planner.start_pose (lungplan-plan --needle-only)",
         .flag = "planner",
         .stages = pl},
        LUNGPLAN_SETTING(planner));
  s.add({.key = "start_pose",
         .help = "The needle's start pose for planner needle_only: a 4x4 rigid transform, four rows of four numbers "
                 "(Med-MPD's start*.txt), in targets.frame; the third rotation column is the insertion direction",
         .kind = config::Kind::path,
         .flag = "start-pose",
         .stages = pl},
        LUNGPLAN_SETTING(start_pose));
  s.add({.key = "goal_tolerance_mm",
         .help = "planner needle_only: the needle may end anywhere within this of the target (the UNC planner's goal "
                 "tolerance is 1 mm); 0 = at the target",
         .unit = "mm",
         .min = 0,
         .max = 5,
         .flag = "goal-tolerance",
         .stages = pl},
        LUNGPLAN_SETTING(goal_tolerance_mm));
  s.add({.key = "time_limit",
         .help = "Planning time per target",
         .unit = "s",
         .min = 0.001,
         .max = 86400,
         .flag = "time-limit",
         .stages = pl},
        LUNGPLAN_SETTING(time_limit));
  s.add({.key = "iteration_limit",
         .help = "Iterations of each search thread before it stops, 0 = none (only the time limit); with one thread a "
                 "run that stops on iterations replays exactly, however fast the machine",
         .min = 0,
         .max = 1e12,
         .flag = "iteration-limit",
         .stages = pl},
        LUNGPLAN_SETTING(iteration_limit));
  s.add({.key = "first_only",
         .help = "Stop at the first plan instead of improving its cost",
         .flag = "first-only",
         .stages = pl},
        LUNGPLAN_SETTING(first_only));
  s.add({.key = "seed", .help = "Random seed", .min = 0, .max = 4294967295.0, .flag = "seed", .stages = pl},
        LUNGPLAN_SETTING(seed));
  s.add({.key = "cost",
         .help = "Plan cost: integral of the risk map, of inverse clearance, length, the risk's weighted by the "
                 "robustness margin, or robust: the least risk among plans whose margin reaches planner.min_margin_mm "
                 "and min_margin_deg (the largest margin when none does)",
         .flag = "cost",
         .stages = pl},
        LUNGPLAN_SETTING(cost));
  s.add(
      {.key = "step_mm", .help = "RRT step s along the needle arc", .unit = "mm", .min = 0.1, .max = 50, .stages = pl},
      LUNGPLAN_SETTING(step_mm));
  s.add({.key = "tube_step_mm",
         .help = "Step z along the piercing tube",
         .unit = "mm",
         .min = 0.05,
         .max = 5,
         .stages = pl},
        LUNGPLAN_SETTING(tube_step_mm));
  s.add({.key = "pr_start",
         .help = "Pr_start: probability of a new target orientation",
         .min = 0,
         .max = 1,
         .stages = pl},
        LUNGPLAN_SETTING(pr_start));
  s.add({.key = "pr_bias",
         .help = "Pr_bias: probability of sampling from B's cylinders (forward: the target)",
         .min = 0,
         .max = 1,
         .stages = pl},
        LUNGPLAN_SETTING(pr_bias));
  s.add({.key = "geometric_constraints", .help = "Reject samples that cannot reach B (Fig. 6)", .stages = pl},
        LUNGPLAN_SETTING(geometric_constraints));
  s.add(
      {.key = "aim_tubes",
       .help =
           "Backward planner: aim piercing tubes at B's axes from new nodes and target orientations (not in the paper)",
       .stages = pl},
      LUNGPLAN_SETTING(aim_tubes));
  s.add({.key = "pr_shot",
         .help = "Backward planner with aim_tubes: probability of a one-arc shot from the target to an aim point of B, "
                 "taken from the region samples (not in the paper)",
         .min = 0,
         .max = 1,
         .stages = pl},
        LUNGPLAN_SETTING(pr_shot));
  s.add(
      {.key = "tube_sweep",
       .help = "Backward planner with aim_tubes: when the trees have found nothing, sweep every tube from B on a "
               "lattice and try needles of one arc, of two and of many pieces from its ends; its counts explain a miss "
               "(not in the paper)",
       .stages = pl},
      LUNGPLAN_SETTING(tube_sweep));
  s.add({.key = "sweep_after_iterations",
         .help = "Iterations of the first search with no plan before the tube sweep (iterations, not seconds, so that "
                 "one thread stays deterministic)",
         .min = 0,
         .max = 1e12,
         .stages = pl},
        LUNGPLAN_SETTING(sweep_after_iterations));
  s.add({.key = "sweep_angle_deg",
         .help = "The tube sweep's spacing of tube directions",
         .unit = "deg",
         .min = 0.25,
         .max = 15,
         .stages = pl},
        LUNGPLAN_SETTING(sweep_angle_deg));
  s.add({.key = "tube_region",
         .help = "Where the piercing tube may run outside the airway lumen: lobe = inside the target's planning region "
                 "(lobe, or lung) beyond the airway wall and clear of the fissures, so it never tunnels through the "
                 "hilum or mediastinum; vessels = anywhere clear of the large vessels (the paper's letter)",
         .flag = "tube-region",
         .stages = pl},
        LUNGPLAN_SETTING(tube_region));
  s.add({.key = "clearance_margin_mm",
         .help = "Clearance the planner keeps from every obstacle beyond the checker's contact distance (half a "
                 "voxel's diagonal and the instrument's radius): the masks' edges are a voxel's guess, and a plan "
                 "that grazes them grazes the anatomy",
         .unit = "mm",
         .min = 0,
         .max = 3,
         .stages = pl},
        LUNGPLAN_SETTING(clearance_margin_mm));
  s.add({.key = "airway_wall_mm",
         .help = "Under tube_region lobe: the bronchial wall round the lumen, where the tube may lie outside the "
                 "lung mask (segmental and lobar bronchi have walls of about 1-1.5 mm on CT)",
         .unit = "mm",
         .min = 0,
         .max = 5,
         .flag = "airway-wall",
         .stages = pl},
        LUNGPLAN_SETTING(airway_wall_mm));
  s.add({.key = "tube_avoids_fissures",
         .help = "Under tube_region vessels: piercing tubes keep clear of the fissures as well as the large vessels "
                 "(always so under lobe)",
         .flag = "tube-avoids-fissures",
         .stages = pl},
        LUNGPLAN_SETTING(tube_avoids_fissures));
  s.add({.key = "forward_start_timeout",
         .help = "Forward planner: give up on a start pose after this",
         .unit = "s",
         .min = 0.01,
         .max = 3600,
         .stages = pl},
        LUNGPLAN_SETTING(forward_start_timeout));
  s.add({.key = "local_optimisation",
         .help = "Polish each plan the search keeps by a local search over its tube and needle (lower cost, no less "
                 "clearance, every constraint kept); not with first_only",
         .flag = "local-optimisation",
         .stages = pl},
        LUNGPLAN_SETTING(local_optimisation));
  s.add({.key = "margin_time_limit",
         .help = "Time cap for a found plan's robustness margin (moved tube bases and turned tubes; a margin it cuts "
                 "says complete: false); 0 = none",
         .unit = "s",
         .min = 0,
         .max = 600,
         .stages = pl},
        LUNGPLAN_SETTING(margin_time_limit));
  s.add({.key = "min_margin_mm",
         .help = "cost robust: the margin every millimetre error (the tube's base, the bronchoscope tip along and "
                 "across its axis, the tube's depth) must reach for a plan to count as robust",
         .unit = "mm",
         .min = 0,
         .max = 10,
         .stages = pl},
        LUNGPLAN_SETTING(min_margin_mm));
  s.add({.key = "min_margin_deg",
         .help = "cost robust: the margin the tube's direction must reach for a plan to count as robust",
         .unit = "deg",
         .min = 0,
         .max = 15,
         .stages = pl},
        LUNGPLAN_SETTING(min_margin_deg));
  s.add({.key = "target_margin_mm",
         .help = "Extra clearance a target needs beyond the collision distance",
         .unit = "mm",
         .min = 0,
         .max = 20,
         .stages = pl},
        LUNGPLAN_SETTING(target_margin_mm));
  return s;
}

}  // namespace

const config::Schema<Settings>& settings_schema() {
  static const config::Schema<Settings> s = [] {
    auto out = declare_settings_schema();
    out.rule([](const Settings& settings, const std::string& where) { validate(settings, where); });
    return out;
  }();
  return s;
}

void validate(const Settings& s, const std::string& where) {
  const bool needle_only = s.planner == PlannerKind::needle_only;
  if (needle_only && !s.start_pose)
    throw_usage(where + ": planner.planner needle_only needs planner.start_pose (--start-pose FILE)");
  if (!needle_only && s.start_pose)
    throw_usage(where + ": planner.start_pose is for planner.planner needle_only (--needle-only) alone");
  if (weighs_margin(s.cost) && s.margin_time_limit <= 0)
    throw_usage(where + ": planner.cost " + json(s.cost).get<std::string>() +
                " weighs each plan by its robustness margin, which " +
                "planner.margin_time_limit 0 turns off; give it time (the default is 5 s)");
  if (!needle_only && s.goal_tolerance_mm > 0)
    throw_usage(where + ": planner.goal_tolerance_mm is for planner.planner needle_only (--needle-only) alone");
}

}  // namespace lungplan::planner
