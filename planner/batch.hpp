#pragma once
// Planning for a list of targets: one plan file per target and plans/summary.csv.
#include <filesystem>
#include <memory>
#include <string>
#include <vector>

#include "core/error.hpp"
#include "core/provenance.hpp"
#include "planner/environment.hpp"
#include "planner/plan.hpp"
#include "planner/settings.hpp"
#include "planner/targets.hpp"

namespace lungplan::planner {

// The version of the plan stage's algorithm, recorded in its manifest and part of its fingerprint:
// bump it in the commit that changes what the stage writes for the same input and settings, so
// that workspaces made before it go stale (tests/golden/check.py fails when the stage's golden
// digests change while it and every stage before it kept their versions).
// 5: robust by default; first_only takes the first plan as it is. 6: a miss certified out of reach
// ends at once (details.certificate).
// 7-8: the CT check, the clearance margin. 9: the CT check's highest HU counts a lumen's wall.
inline constexpr int kAlgorithmVersion = 9;

struct BatchResult {
  int targets = 0, found = 0, invalid = 0;
  std::vector<std::string> files;  // written, relative to the output folder
  json misses = json::array();     // id and reason of every target without a plan
  // The one exit-code rule of planning, for `lungplan run` and `lungplan-plan` alike: 0 when some
  // target got a plan (or there were none), 3 when every target was unusable (outside the volume
  // or the lungs, in an obstacle), 4 when the planner ran and found no plan for any target.
  ExitCode exit_code() const {
    if (found > 0 || targets == 0) return ExitCode::ok;
    return invalid == targets ? ExitCode::input : ExitCode::no_plan;
  }
};

// Plans each target (backward or forward as settings say), writes out_dir/<id>.json (atomically)
// and out_dir/summary.csv. Targets that cannot be planned for are recorded as invalid.
BatchResult plan_targets(const Environment& env, const std::vector<Target>& targets, const Settings& settings,
                         int threads, const std::filesystem::path& out_dir, const Provenance& provenance = {});

// The plan file of a target that cannot be planned for (`message`: why), as the plan stage and
// lungplan serve record it.
Plan invalid_plan(const Target& t, const std::string& message);

// Writes plans made elsewhere (lungplan serve's, picked in the browser) as plan_targets writes
// its own: out_dir/<id>.json, each stamped with `provenance`, and out_dir/summary.csv.
BatchResult write_plans(std::vector<Plan> plans, const RobotSettings& robot, const TubeRule& rule,
                        const std::filesystem::path& out_dir, const Provenance& provenance = {});

// Records every target as invalid (problems[i]: why target i cannot be planned for) without
// planning: what the plan stage writes when the quick check (Environment::quick_target_problems)
// rejects them all, before anything heavy is loaded.
BatchResult reject_targets(const std::vector<Target>& targets, const std::vector<std::string>& problems,
                           const RobotSettings& robot, const TubeRule& rule, const std::filesystem::path& out_dir,
                           const Provenance& provenance = {});

// The plan stage's body: the targets planned in the workspace's environment for the settings'
// problem (the three stages from the trachea, or the needle from settings.start_pose, read in
// `frame` and placed before anything heavy is loaded), into out_dir. When the lung and obstacle
// masks alone rule out every target, they are recorded as invalid at once and nothing else is
// loaded. The report says what was planned and what was mapped rather than built.
struct StageResult {
  BatchResult batch;
  json report;
};
// `ct`: the CT the workspace's masks were made from, when they were (nullptr: masks alone); every
// plan is then also checked in it (planner/ct_check.hpp) before it is kept.
StageResult plan_workspace(const Workspace& workspace, const std::vector<Target>& targets, const Settings& settings,
                           const RobotSettings& robot, Frame frame, int threads, const std::filesystem::path& out_dir,
                           const Provenance& provenance, std::shared_ptr<const CtVolume> ct = nullptr);

}  // namespace lungplan::planner
