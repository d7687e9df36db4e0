#pragma once
#include <array>
#include <cstdint>
#include <optional>
#include <string>

#include "core/config_fwd.hpp"
#include "core/frame.hpp"

namespace lungplan::segmentation {

// The segmentation stage's settings; their keys (segmentation.*) are declared in settings.cpp,
// each under its member's name.
struct Settings {
  // Body and lungs.
  double body_threshold_hu = -500;  // tissue above, air below
  double lung_threshold_hu = -400;  // lung parenchyma (with its air) lies below
  double min_lung_volume_ml = 200;  // smaller low-density regions are not lungs
  double lung_closing_mm = 8;       // smooths the lung boundary and takes hilar vessels in
  // Airways.
  std::optional<std::array<double, 3>> airway_seed;  // a point in the trachea lumen; found when absent
  Frame airway_seed_frame = Frame::LPS;
  double airway_start_threshold_hu = -950;  // region growing starts here and rises
  double airway_max_threshold_hu = -700;    // and never goes above this
  double airway_threshold_step_hu = 10;
  double airway_leak_growth = 1.6;         // a step growing the volume by more is a leak
  double airway_max_volume_ml = 400;       // a lumen larger than this is a leak
  bool airway_refine = true;               // local growth toward smaller bronchi
  double airway_hole_mm2 = 20.0;           // pockets inside the lumen up to this area (per slice) are filled
  double airway_refine_contrast_hu = 120;  // lumen must be this much darker than its wall
  bool airway_track = true;                // follow the tree's ends on (after refinement)
  double airway_track_contrast_hu = 40;    // a tracked disc this much darker than its ring
  // Vessels and risk.
  double vessels_threshold_hu = -400;    // vessel blood and walls lie above (inside the lung)
  double vessels_large_radius_mm = 1.5;  // vessels at least this thick are obstacles
  double vessels_min_scale_mm = 0.5;     // vesselness scales
  double vessels_max_scale_mm = 3.0;
  std::int64_t vessels_scales = 4;
  // Soft tissue the CT shows that no mask holds, as obstacles (segmentation/unmasked.cpp).
  bool unmasked_tissue = true;
  std::string fissures;  // optional fissure mask (NIfTI); empty = none
  // Lobes from the CT when no fissure mask is given (segmentation/fissures.cpp).
  bool lobes_from_ct = true;
  double lobes_min_scale_mm = 0.8;  // fissure (sheetness) scales
  double lobes_max_scale_mm = 1.6;
  std::int64_t lobes_scales = 2;
  double lobes_fissure_threshold = 0.25;  // sheetness in [0, 1] a fissure voxel reaches
  double import_risk_falloff_mm = 5;      // imported masks: risk from proximity to vessels
  bool qc_images = true;
};

// The keys of segmentation.*, relative to the section; and the rules between them (exit 2 naming
// `where`, the config), registered with the schema (its validate() runs them).
const config::Schema<Settings>& settings_schema();
void validate(const Settings& settings, const std::string& where);

}  // namespace lungplan::segmentation
