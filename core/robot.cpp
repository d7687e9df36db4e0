#include "core/robot.hpp"

#include <string>
#include <vector>

#include "core/config.hpp"
#include "core/error.hpp"

namespace lungplan {

namespace {

// Long because it is the table of the section's parameters, one declaration each.
config::Schema<RobotSettings> declare_robot_schema() {
  config::Schema<RobotSettings> s;
  const std::vector<std::string> robot = {"reach", "plan", "export"};
  s.add({.key = "bronchoscope_diameter_mm",
         .help = "Bronchoscope diameter d_bronch",
         .unit = "mm",
         .min = 0.5,
         .max = 20,
         .stages = robot},
        LUNGPLAN_SETTING(bronchoscope_diameter_mm));
  s.add({.key = "bronchoscope_min_radius_mm",
         .help = "Tightest bend of the bronchoscope's path, at least its radius",
         .unit = "mm",
         .min = 0.25,
         .max = 1000,
         .stages = robot},
        LUNGPLAN_SETTING(bronchoscope_min_radius_mm));
  s.add({.key = "tube_diameter_mm",
         .help = "Piercing tube diameter d_tube",
         .unit = "mm",
         .min = 0.1,
         .max = 10,
         .stages = robot},
        LUNGPLAN_SETTING(tube_diameter_mm));
  s.add({.key = "tube_max_length_mm",
         .help = "Piercing tube maximum length l_tube",
         .unit = "mm",
         .min = 1,
         .max = 200,
         .stages = robot},
        LUNGPLAN_SETTING(tube_max_length_mm));
  s.add({.key = "tube_max_angle_deg",
         .help = "Maximum piercing angle theta_tube",
         .unit = "deg",
         .min = 0,
         .max = 90,
         .stages = robot},
        LUNGPLAN_SETTING(tube_max_angle_deg));
  s.add({.key = "needle_diameter_mm",
         .help = "Needle diameter d_needle",
         .unit = "mm",
         .min = 0.1,
         .max = 5,
         .stages = robot},
        LUNGPLAN_SETTING(needle_diameter_mm));
  s.add({.key = "needle_max_length_mm",
         .help = "Needle maximum insertion length l_needle",
         .unit = "mm",
         .min = 1,
         .max = 500,
         .stages = robot},
        LUNGPLAN_SETTING(needle_max_length_mm));
  s.add({.key = "needle_min_radius_mm",
         .help = "Needle minimum radius of curvature r_curve",
         .unit = "mm",
         .min = 1,
         .max = 10000,
         .stages = robot},
        LUNGPLAN_SETTING(needle_min_radius_mm));
  return s;
}

}  // namespace

const config::Schema<RobotSettings>& robot_schema() {
  static const config::Schema<RobotSettings> s = [] {
    auto out = declare_robot_schema();
    out.rule([](const RobotSettings& settings, const std::string& where) { validate(settings, where); });
    return out;
  }();
  return s;
}

void validate(const RobotSettings& rb, const std::string& where) {
  if (rb.bronchoscope_min_radius_mm < 0.5 * rb.bronchoscope_diameter_mm)
    throw_usage(where + ": robot.bronchoscope_min_radius_mm " + message_number(rb.bronchoscope_min_radius_mm) +
                " is below the bronchoscope's radius (" + message_number(0.5 * rb.bronchoscope_diameter_mm) +
                " mm, half robot.bronchoscope_diameter_mm); no scope bends tighter than its own radius");
}

}  // namespace lungplan
