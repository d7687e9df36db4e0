#pragma once
#include <array>
#include <optional>
#include <string>

namespace lungplan::skeleton {

struct Settings {
  std::string thinning = "default";           // "lee" or "default" (Lee with its even-width flaw fixed)
  double spur_length_factor = 1.5;            // spurs shorter than this times the local radius are pruned
  double min_spur_length_mm = 2.0;            // and always those shorter than this
  bool split_junctions = true;                // split junctions where thinning joined two bifurcations
  std::optional<std::array<double, 3>> root;  // a point near the trachea end; found when absent
  std::string root_frame = "LPS";
};

struct ReachSettings {
  double axis_step_mm = 0.25;   // spacing of the radius probes along each cylinder's axis
  std::int64_t rays = 72;       // directions probed in each perpendicular plane
  double sphere_spacing_mm = 0; // 0 = r_voxel (Eq. 1), as the paper spaces them
};

}  // namespace lungplan::skeleton
