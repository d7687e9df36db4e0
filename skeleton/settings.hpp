#pragma once
#include <array>
#include <optional>
#include <string>

#include "core/config_fwd.hpp"
#include "core/frame.hpp"

namespace lungplan::skeleton {

enum class ThinningMode {
  preserve,  // the default: the sequential re-check keeps a voxel whose object neighbours are at
             // most three and all touch one another (a line's end, staircase ends included), so
             // no component vanishes and no branch loses its tip
  lee,       // exactly Lee et al. as the reference implementations (erases even-width objects)
};
NLOHMANN_JSON_SERIALIZE_ENUM(ThinningMode, {{ThinningMode::preserve, "default"}, {ThinningMode::lee, "lee"}})

struct Settings {
  ThinningMode thinning = ThinningMode::preserve;  // default: Lee with its even-width flaw fixed; lee: as published
  double spur_length_factor = 1.5;                 // spurs shorter than this times the local radius are pruned
  double min_spur_length_mm = 2.0;                 // and always those shorter than this
  bool split_junctions = true;                     // split junctions where thinning joined two bifurcations
  std::optional<std::array<double, 3>> root;       // a point near the trachea end; found when absent
  Frame root_frame = Frame::LPS;
};

struct ReachSettings {
  double axis_step_mm = 0.25;    // spacing of the radius probes along each cylinder's axis
  std::int64_t rays = 72;        // directions probed in each perpendicular plane
  double sphere_spacing_mm = 0;  // 0 = r_voxel (Eq. 1), as the paper spaces them
};

// The keys of skeleton.* and of reach.*, relative to their sections (settings.cpp).
const config::Schema<Settings>& settings_schema();
const config::Schema<ReachSettings>& reach_schema();

}  // namespace lungplan::skeleton
