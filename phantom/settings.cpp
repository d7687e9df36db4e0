#include "phantom/settings.hpp"

#include <string>
#include <vector>

#include "core/config.hpp"
#include "core/error.hpp"

namespace lungplan::phantom {

namespace {

// Long because it is the table of the section's parameters, one declaration each.
config::Schema<Settings> declare_settings_schema() {
  config::Schema<Settings> s;
  const std::vector<std::string> ph = {"phantom"};
  s.add({.key = "seed",
         .help = "Seed of the synthetic chest CT",
         .min = 0,
         .max = 2147483647.0,
         .flag = "phantom-seed",
         .stages = ph},
        LUNGPLAN_SETTING(seed));
  s.add({.key = "preset",
         .help = "Grid: full = 0.6 x 0.6 x 1.0 mm, 512 x 512 x 350 (the paper's scanner); small = 1.5 mm, 200^3",
         .flag = "preset",
         .stages = ph},
        LUNGPLAN_SETTING(preset));
  s.add({.key = "noise_hu",
         .help = "Standard deviation of the scanner noise",
         .unit = "HU",
         .min = 0,
         .max = 200,
         .flag = "phantom-noise-hu",
         .stages = ph},
        LUNGPLAN_SETTING(noise_hu));
  s.add({.key = "blur_mm",
         .help = "Gaussian sigma of the scanner point spread",
         .unit = "mm",
         .min = 0,
         .max = 3,
         .flag = "phantom-blur-mm",
         .stages = ph},
        LUNGPLAN_SETTING(blur_mm));
  s.add({.key = "nodules", .help = "Number of nodules (targets) placed", .min = 0, .max = 20, .stages = ph},
        LUNGPLAN_SETTING(nodules));
  s.add({.key = "min_airway_diameter_mm",
         .help = "Airways end below this lumen diameter; 0 = three voxels of the preset",
         .unit = "mm",
         .min = 0,
         .max = 10,
         .stages = ph},
        LUNGPLAN_SETTING(min_airway_diameter_mm));
  return s;
}

}  // namespace

const config::Schema<Settings>& settings_schema() {
  static const config::Schema<Settings> s = declare_settings_schema();
  return s;
}

}  // namespace lungplan::phantom
