#include "skeleton/settings.hpp"

#include <string>
#include <vector>

#include "core/config.hpp"
#include "core/error.hpp"

namespace lungplan::skeleton {

namespace {

// Long because it is the table of the section's parameters, one declaration each.
config::Schema<Settings> declare_settings_schema() {
  config::Schema<Settings> s;
  const std::vector<std::string> skel = {"skeleton"};
  s.add({.key = "thinning",
         .help = "lee = Lee et al. 1994 exactly as ITK/Fiji/scikit-image; default = the same without its erasure "
                 "of even-width parts",
         .flag = "thinning",
         .stages = skel},
        LUNGPLAN_SETTING(thinning));
  s.add({.key = "spur_length_factor",
         .help = "Spurs shorter than this times the local radius are pruned",
         .min = 0,
         .max = 10,
         .stages = skel},
        LUNGPLAN_SETTING(spur_length_factor));
  s.add({.key = "min_spur_length_mm",
         .help = "Spurs shorter than this are always pruned",
         .unit = "mm",
         .min = 0,
         .max = 20,
         .stages = skel},
        LUNGPLAN_SETTING(min_spur_length_mm));
  s.add(
      {.key = "split_junctions",
       .help = "Split a junction where thinning joined two close bifurcations (a pair of its children leaves together)",
       .stages = skel},
      LUNGPLAN_SETTING(split_junctions));
  s.add({.key = "root",
         .help = "A point near the trachea's upper end; the top-most endpoint when absent",
         .unit = "mm",
         .flag = "root",
         .stages = skel},
        LUNGPLAN_SETTING(root));
  s.add({.key = "root_frame", .help = "Frame of skeleton.root", .stages = skel}, LUNGPLAN_SETTING(root_frame));
  return s;
}

// Long because it is the table of the section's parameters, one declaration each.
config::Schema<ReachSettings> declare_reach_schema() {
  config::Schema<ReachSettings> s;
  const std::vector<std::string> reach = {"reach"};
  s.add({.key = "axis_step_mm",
         .help = "Spacing of the radius probes along each cylinder axis",
         .unit = "mm",
         .min = 0.05,
         .max = 5,
         .stages = reach},
        LUNGPLAN_SETTING(axis_step_mm));
  s.add({.key = "rays",
         .help = "Directions probed in each plane perpendicular to the axis",
         .min = 8,
         .max = 720,
         .stages = reach},
        LUNGPLAN_SETTING(rays));
  s.add({.key = "sphere_spacing_mm",
         .help = "Spacing of B's spheres; 0 = r_voxel of Eq. 1",
         .unit = "mm",
         .min = 0,
         .max = 10,
         .stages = reach},
        LUNGPLAN_SETTING(sphere_spacing_mm));
  return s;
}

}  // namespace

const config::Schema<Settings>& settings_schema() {
  static const config::Schema<Settings> s = declare_settings_schema();
  return s;
}

const config::Schema<ReachSettings>& reach_schema() {
  static const config::Schema<ReachSettings> s = declare_reach_schema();
  return s;
}

}  // namespace lungplan::skeleton
