#pragma once
// A three-stage plan and its file (format "lungplan.plan/1", docs/interfaces.md): poses as
// 4x4 matrices row by row, the rotation's third column the direction of insertion; the
// bronchoscope from the trachea to its tip, the tube from the bronchoscope's tip to its own,
// the needle from there to the target.
#include <cstdint>
#include <filesystem>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "core/json.hpp"
#include "core/robot.hpp"
#include "planner/kinematics.hpp"
#include "planner/settings.hpp"

namespace lungplan::planner {

inline constexpr const char* kPlanFormat = "lungplan.plan/1";

// A plan file's status: a plan was found, none was in the time, or the target cannot be planned
// for (outside the lungs, in an obstacle, ...).
enum class PlanStatus : std::uint8_t { found, not_found, invalid_target };
std::string_view to_string(PlanStatus s);

// Why there is no plan, in a word (details.miss); details.reason says it in full.
enum class MissReason : std::uint8_t {
  none,              // a plan was found
  invalid_target,    // the target cannot be planned for
  out_of_reach,      // nothing of B or P is within the tube's and needle's reach
  no_tube_end,       // no piercing tube from B ends inside the target's region clear of obstacles
  tube_leaves_lobe,  // every tube that gets there leaves the lung or the lobe first (tube_region lobe)
  walled_in,         // tube ends are within reach, but every needle from them hits an obstacle
  never_reached_p,   // the needle trees never reached the piercing region P
  tubes_failed,      // the trees reached P, and every tube from there failed
  no_start,          // forward: no valid start (bronchoscope tip in B and tube) was sampled
  trees_missed,      // forward: no needle tree reached the target
};
NLOHMANN_JSON_SERIALIZE_ENUM(MissReason, {{MissReason::none, "none"},
                                          {MissReason::invalid_target, "invalid_target"},
                                          {MissReason::out_of_reach, "out_of_reach"},
                                          {MissReason::no_tube_end, "no_tube_end"},
                                          {MissReason::tube_leaves_lobe, "tube_leaves_lobe"},
                                          {MissReason::walled_in, "walled_in"},
                                          {MissReason::never_reached_p, "never_reached_p"},
                                          {MissReason::tubes_failed, "tubes_failed"},
                                          {MissReason::no_start, "no_start"},
                                          {MissReason::trees_missed, "trees_missed"}})

// A miss: its kind and the account in words.
struct Miss {
  MissReason reason = MissReason::none;
  std::string text;
};

// A plan from a given needle pose (the needle-only problem, planner/needle.hpp) instead of from the
// trachea: its only stage is the needle. Obstacles within clearance_waived_mm of the start are
// ignored, as the UNC planner ignores them, and the needle may end within goal_tolerance_mm of the
// target (planner.goal_tolerance_mm).
struct GivenStart {
  double clearance_waived_mm = 0;
  double goal_tolerance_mm = 0;
};

// One stage of a plan: its name in the plan file ("bronchoscope", "tube", "needle") and its poses.
struct PlanStage {
  std::string_view name;
  const std::vector<Pose>* poses = nullptr;
};

struct HistoryPoint {
  double time_s = 0, cost = 0;
};

struct Plan {
  std::string id;
  Vec3 target = Vec3::Zero();
  PlanStatus status = PlanStatus::not_found;
  Miss miss;  // when not found
  double cost = 0;
  double time_to_first_plan_s = 0;
  double planning_time_s = 0;
  std::vector<Pose> bronchoscope, tube, needle;
  std::vector<HistoryPoint> history;
  // The tube rule it was planned (and is verified) under; a file without one was planned under
  // `vessels` (before the rule existed).
  TubeRule tube_rule;
  // Set for a plan from a given needle pose; a plan from the trachea has all three stages.
  std::optional<GivenStart> given_start;
  json details = json::object();  // planner, seed, counters, reasons when not found

  bool found() const { return status == PlanStatus::found; }
  // The stages the plan has, from the trachea on (none when not found): what a reader draws,
  // measures and counts, without asking which problem the plan solved.
  std::vector<PlanStage> stages() const;
  double start_clearance_waived_mm() const { return given_start ? given_start->clearance_waived_mm : 0.0; }
  double goal_tolerance_mm() const { return given_start ? given_start->goal_tolerance_mm : 0.0; }
  double needle_length() const;
  double tube_length() const;
  json to_json(const RobotSettings& robot) const;
  // The robot as a plan file states it (its "robot" object).
  static json robot_json(const RobotSettings& robot);
  static Plan from_json(const json& j, const std::string& source);  // input errors name the source
  static Plan read(const std::filesystem::path& path);
};

// Poses of a polyline with directions, at most max_step apart (interpolating as it goes).
std::vector<Pose> resample(const std::vector<Pose>& poses, double max_step);

}  // namespace lungplan::planner
