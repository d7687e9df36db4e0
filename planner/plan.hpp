#pragma once
// A three-stage plan and its file (format "lungplan.plan/1", docs/interfaces.md): poses as
// 4x4 matrices row by row, the rotation's third column the direction of insertion; the
// bronchoscope from the trachea to its tip, the tube from the bronchoscope's tip to its own,
// the needle from there to the target.
#include <filesystem>
#include <string>
#include <vector>

#include "core/json.hpp"
#include "core/robot.hpp"
#include "planner/kinematics.hpp"
#include "planner/settings.hpp"

namespace lungplan::planner {

inline constexpr const char* kPlanFormat = "lungplan.plan/1";

struct HistoryPoint {
  double time_s = 0, cost = 0;
};

struct Plan {
  std::string id;
  Vec3 target = Vec3::Zero();
  bool found = false;
  double cost = 0;
  double time_to_first_plan_s = 0;
  double planning_time_s = 0;
  std::vector<Pose> bronchoscope, tube, needle;
  std::vector<HistoryPoint> history;
  // The tube rule it was planned (and is verified) under; a file without one was planned under
  // `vessels` (before the rule existed).
  TubeRule tube_rule;
  json details = json::object();  // planner, seed, counters, reasons when not found

  double needle_length() const;
  double tube_length() const;
  json to_json(const RobotSettings& robot) const;
  static Plan from_json(const json& j, const std::string& source);  // input errors name the source
  static Plan read(const std::filesystem::path& path);
};

// Poses of a polyline with directions, at most max_step apart (interpolating as it goes).
std::vector<Pose> resample(const std::vector<Pose>& poses, double max_step);

}  // namespace lungplan::planner
