#pragma once
#include <cstdint>
#include <string>

#include <nlohmann/json.hpp>

#include "core/config_fwd.hpp"

namespace lungplan::phantom {

// full: 0.6 x 0.6 x 1.0 mm, 512 x 512 x 350; small: 1.5 mm, 200^3 (for tests).
enum class Preset { full, small };
NLOHMANN_JSON_SERIALIZE_ENUM(Preset, {{Preset::full, "full"}, {Preset::small, "small"}})

struct Settings {
  std::int64_t seed = 1;
  Preset preset = Preset::full;
  double noise_hu = 30.0;             // standard deviation of the scanner noise
  double blur_mm = 0.5;               // Gaussian sigma of the scanner's point spread
  std::int64_t nodules = 4;           // lesions placed as targets
  double min_airway_diameter_mm = 0;  // airways end below this lumen diameter; 0 = 3 voxels of the preset
  // lungplan-phantom --from-masks only: harder scanners and lungs (phantom/from_masks.hpp).
  double noise_grain_mm = 0.3;    // Gaussian sigma of the noise's correlation (0.3 sharp kernel, ~1 soft)
  double texture_hu = 0;          // standard deviation of an added parenchymal texture at texture_mm
  double texture_mm = 2;          // its feature size
  double emphysema = 0;           // share of the parenchyma in low-density patches (-950 HU)
  double slice_thickness_mm = 0;  // each slice the average over this thickness along z; 0 = the grid's own
};

// The keys of input.phantom.*, relative to the section (settings.cpp).
const config::Schema<Settings>& settings_schema();

}  // namespace lungplan::phantom
