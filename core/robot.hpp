#pragma once
// The robot's hardware numbers (the paper's Section V), shared by reach, planner, verify and
// export. Defaults are the paper's.
#include <string>

#include "core/config_fwd.hpp"

namespace lungplan {

struct RobotSettings {
  double bronchoscope_diameter_mm = 6.0;  // d_bronch
  // The tightest bend of the bronchoscope's path (not the paper's: it follows the airway tree's
  // centreline; docs/planner.md gives the reasoning for 10 mm).
  double bronchoscope_min_radius_mm = 10.0;
  double tube_diameter_mm = 2.0;        // d_tube
  double tube_max_length_mm = 50.0;     // l_tube
  double tube_max_angle_deg = 45.0;     // theta_tube
  double needle_diameter_mm = 1.0;      // d_needle
  double needle_max_length_mm = 120.0;  // l_needle
  double needle_min_radius_mm = 100.0;  // r_curve
};

// The keys of robot.*, relative to the section (robot.cpp), and what the numbers must meet
// together (each key's range is the schema's): the bronchoscope bends no tighter than its own
// radius. Exit 2 naming `where`, the config; registered with the schema (its validate() runs it).
const config::Schema<RobotSettings>& robot_schema();
void validate(const RobotSettings& robot, const std::string& where);

}  // namespace lungplan
