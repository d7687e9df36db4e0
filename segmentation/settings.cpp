#include "segmentation/settings.hpp"

#include <string>
#include <vector>

#include "core/config.hpp"
#include "core/error.hpp"

namespace lungplan::segmentation {

namespace {

// Long because it is the table of the section's parameters, one declaration each.
config::Schema<Settings> declare_settings_schema() {
  config::Schema<Settings> s;
  const std::vector<std::string> seg = {"segmentation"};
  s.add({.key = "body_threshold_hu",
         .help = "Tissue lies above, air below",
         .unit = "HU",
         .min = -1000,
         .max = 200,
         .stages = seg},
        LUNGPLAN_SETTING(body_threshold_hu));
  s.add({.key = "lung_threshold_hu",
         .help = "Lung parenchyma lies below",
         .unit = "HU",
         .min = -1000,
         .max = 0,
         .stages = seg},
        LUNGPLAN_SETTING(lung_threshold_hu));
  s.add({.key = "min_lung_volume_ml",
         .help = "Smaller low-density regions are not lungs",
         .unit = "ml",
         .min = 1,
         .max = 5000,
         .stages = seg},
        LUNGPLAN_SETTING(min_lung_volume_ml));
  s.add({.key = "lung_closing_mm",
         .help = "Closing radius that smooths the lung boundary",
         .unit = "mm",
         .min = 0,
         .max = 20,
         .stages = seg},
        LUNGPLAN_SETTING(lung_closing_mm));
  s.add({.key = "airway.seed",
         .help = "A point in the trachea lumen; found automatically when absent",
         .unit = "mm",
         .flag = "seed-point",
         .stages = seg},
        LUNGPLAN_SETTING(airway_seed));
  s.add({.key = "airway.seed_frame", .help = "Frame of the seed point", .stages = seg},
        LUNGPLAN_SETTING(airway_seed_frame));
  s.add({.key = "airway.start_threshold_hu",
         .help = "Region growing starts at this threshold",
         .unit = "HU",
         .min = -1100,
         .max = -500,
         .stages = seg},
        LUNGPLAN_SETTING(airway_start_threshold_hu));
  s.add({.key = "airway.max_threshold_hu",
         .help = "Region growing never goes above this threshold",
         .unit = "HU",
         .min = -1000,
         .max = -300,
         .stages = seg},
        LUNGPLAN_SETTING(airway_max_threshold_hu));
  s.add({.key = "airway.threshold_step_hu",
         .help = "Threshold increment per growing step",
         .unit = "HU",
         .min = 1,
         .max = 100,
         .stages = seg},
        LUNGPLAN_SETTING(airway_threshold_step_hu));
  s.add({.key = "airway.leak_growth",
         .help = "A step that multiplies the lumen volume by more than this is a leak and is rolled back",
         .min = 1.05,
         .max = 10,
         .stages = seg},
        LUNGPLAN_SETTING(airway_leak_growth));
  s.add({.key = "airway.max_volume_ml",
         .help = "A lumen larger than this is a leak",
         .unit = "ml",
         .min = 10,
         .max = 2000,
         .stages = seg},
        LUNGPLAN_SETTING(airway_max_volume_ml));
  s.add({.key = "airway.refine", .help = "Grow locally toward smaller bronchi after the global pass", .stages = seg},
        LUNGPLAN_SETTING(airway_refine));
  s.add({.key = "airway.hole_mm2",
         .help =
             "Pockets the lumen encloses in a slice (axial, coronal or sagittal) up to this area are filled; 0 = none",
         .unit = "mm2",
         .min = 0,
         .max = 1000,
         .stages = seg},
        LUNGPLAN_SETTING(airway_hole_mm2));
  s.add({.key = "airway.refine_contrast_hu",
         .help = "In refinement, lumen must be this much darker than its surroundings",
         .unit = "HU",
         .min = 10,
         .max = 1000,
         .stages = seg},
        LUNGPLAN_SETTING(airway_refine_contrast_hu));
  s.add({.key = "airway.track",
         .help = "After refinement, follow each end of the airway tree on while a lumen shows (needs refine)",
         .stages = seg},
        LUNGPLAN_SETTING(airway_track));
  s.add({.key = "airway.track_contrast_hu",
         .help = "In tip tracking, a disc across the branch must be this much darker than the ring around it, "
                 "over 3 mm (at least 1.2 sigma of the noise and what null tracks in the parenchyma reach)",
         .unit = "HU",
         .min = 5,
         .max = 500,
         .stages = seg},
        LUNGPLAN_SETTING(airway_track_contrast_hu));
  s.add({.key = "vessels.threshold_hu",
         .help = "Vessels lie above this inside the lung",
         .unit = "HU",
         .min = -900,
         .max = 300,
         .stages = seg},
        LUNGPLAN_SETTING(vessels_threshold_hu));
  s.add({.key = "vessels.large_radius_mm",
         .help = "Vessels at least this thick are obstacles",
         .unit = "mm",
         .min = 0.3,
         .max = 10,
         .stages = seg},
        LUNGPLAN_SETTING(vessels_large_radius_mm));
  s.add({.key = "vessels.min_scale_mm",
         .help = "Smallest vesselness scale (Frangi)",
         .unit = "mm",
         .min = 0.1,
         .max = 10,
         .stages = seg},
        LUNGPLAN_SETTING(vessels_min_scale_mm));
  s.add({.key = "vessels.max_scale_mm",
         .help = "Largest vesselness scale (Frangi)",
         .unit = "mm",
         .min = 0.1,
         .max = 20,
         .stages = seg},
        LUNGPLAN_SETTING(vessels_max_scale_mm));
  s.add({.key = "vessels.scales",
         .help = "Number of vesselness scales, spaced geometrically",
         .min = 1,
         .max = 12,
         .stages = seg},
        LUNGPLAN_SETTING(vessels_scales));
  s.add({.key = "unmasked_tissue",
         .help = "Soft tissue the CT shows that no mask holds (above a threshold measured on the scan: halfway "
                 "from its parenchyma to its vessels, and at least 6 spreads of its parenchyma above it), outside "
                 "the airways' wall zones and the nodules, is an obstacle to the needle and the tube",
         .stages = seg},
        LUNGPLAN_SETTING(unmasked_tissue));
  s.add({.key = "fissures",
         .help = "A fissure mask on the CT's grid; lobes are the parts between",
         .kind = config::Kind::path,
         .stages = seg},
        LUNGPLAN_SETTING(fissures));
  s.add({.key = "lobes.from_ct",
         .help = "With no fissure mask: find the fissures in the CT and the lobes between them (else whole lungs, "
                 "with the reason in the manifest)",
         .stages = seg},
        LUNGPLAN_SETTING(lobes_from_ct));
  s.add({.key = "lobes.min_scale_mm",
         .help = "Smallest fissure (sheetness) scale",
         .unit = "mm",
         .min = 0.3,
         .max = 5,
         .stages = seg},
        LUNGPLAN_SETTING(lobes_min_scale_mm));
  s.add({.key = "lobes.max_scale_mm",
         .help = "Largest fissure (sheetness) scale",
         .unit = "mm",
         .min = 0.3,
         .max = 5,
         .stages = seg},
        LUNGPLAN_SETTING(lobes_max_scale_mm));
  s.add({.key = "lobes.scales",
         .help = "Number of fissure scales, spaced geometrically",
         .min = 1,
         .max = 6,
         .stages = seg},
        LUNGPLAN_SETTING(lobes_scales));
  s.add({.key = "lobes.fissure_threshold",
         .help = "Sheetness (0 to 1) a fissure voxel reaches",
         .min = 0.01,
         .max = 1,
         .stages = seg},
        LUNGPLAN_SETTING(lobes_fissure_threshold));
  s.add({.key = "import_risk_falloff_mm",
         .help = "Imported masks without a CT: risk falls from 1 at a vessel to 0 at this distance",
         .unit = "mm",
         .min = 0.1,
         .max = 50,
         .stages = seg},
        LUNGPLAN_SETTING(import_risk_falloff_mm));
  s.add({.key = "qc_images", .help = "Write QC images to qc/", .stages = seg}, LUNGPLAN_SETTING(qc_images));
  return s;
}

}  // namespace

const config::Schema<Settings>& settings_schema() {
  static const config::Schema<Settings> s = [] {
    auto out = declare_settings_schema();
    out.rule([](const Settings& settings, const std::string& where) { validate(settings, where); });
    return out;
  }();
  return s;
}

void validate(const Settings& s, const std::string& where) {
  if (s.airway_start_threshold_hu > s.airway_max_threshold_hu)
    throw_usage(where + ": segmentation.airway.start_threshold_hu must not exceed max_threshold_hu");
  if (s.vessels_min_scale_mm > s.vessels_max_scale_mm)
    throw_usage(where + ": segmentation.vessels.min_scale_mm must not exceed max_scale_mm");
  if (s.lobes_min_scale_mm > s.lobes_max_scale_mm)
    throw_usage(where + ": segmentation.lobes.min_scale_mm must not exceed max_scale_mm");
}

}  // namespace lungplan::segmentation
