#include "phantom/settings.hpp"

#include <string>
#include <vector>

#include "core/config.hpp"
#include "core/error.hpp"

namespace lungplan::phantom {

namespace {

// The renderer of lungplan-phantom --from-masks alone (no stage reads these): the scanner and the
// lung made harder than the defaults, as low-dose and soft-kernel scans and diseased lungs are.
void declare_from_masks(config::Schema<Settings>& s) {
  s.add(
      {.key = "noise_grain_mm",
       .help = "--from-masks: Gaussian sigma of the noise's spatial correlation (0.3: a sharp kernel; about 1: a soft "
               "one); noise_hu stays the per-voxel standard deviation",
       .unit = "mm",
       .min = 0,
       .max = 3},
      LUNGPLAN_SETTING(noise_grain_mm));
  s.add(
      {.key = "texture_hu",
       .help = "--from-masks: standard deviation of a parenchymal texture at texture_mm added to the lung's own (small "
               "vessels and interstitium)",
       .unit = "HU",
       .min = 0,
       .max = 100},
      LUNGPLAN_SETTING(texture_hu));
  s.add(
      {.key = "texture_mm", .help = "--from-masks: feature size of that texture", .unit = "mm", .min = 0.5, .max = 20},
      LUNGPLAN_SETTING(texture_mm));
  s.add({.key = "emphysema",
         .help = "--from-masks: share of the parenchyma in emphysema-like patches of about 8 mm at -950 HU",
         .min = 0,
         .max = 0.6},
        LUNGPLAN_SETTING(emphysema));
  s.add({.key = "slice_thickness_mm",
         .help = "--from-masks: each slice the average over this thickness along z (a thick-slice reconstruction's "
                 "partial volume, on the masks' grid); 0 = the grid's own",
         .unit = "mm",
         .min = 0,
         .max = 10},
        LUNGPLAN_SETTING(slice_thickness_mm));
}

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
  declare_from_masks(s);
  return s;
}

}  // namespace

const config::Schema<Settings>& settings_schema() {
  static const config::Schema<Settings> s = declare_settings_schema();
  return s;
}

}  // namespace lungplan::phantom
