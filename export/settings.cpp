#include "export/settings.hpp"

#include <string>
#include <vector>

#include "core/config.hpp"
#include "core/error.hpp"

namespace lungplan::exporter {

namespace {

// Long because it is the table of the section's parameters, one declaration each.
config::Schema<Settings> declare_settings_schema() {
  config::Schema<Settings> s;
  const std::vector<std::string> ex = {"export"};
  s.add({.key = "obj", .help = "Write OBJ meshes with materials", .stages = ex}, LUNGPLAN_SETTING(obj));
  s.add({.key = "stl", .help = "Write binary STL meshes", .stages = ex}, LUNGPLAN_SETTING(stl));
  s.add({.key = "ply", .help = "Write PLY meshes with vertex colours", .stages = ex}, LUNGPLAN_SETTING(ply));
  s.add({.key = "gltf", .help = "Write one GLB scene holding everything", .stages = ex}, LUNGPLAN_SETTING(gltf));
  s.add({.key = "smoothing_iterations",
         .help = "Smoothing passes over each anatomy surface",
         .min = 0,
         .max = 100,
         .stages = ex},
        LUNGPLAN_SETTING(smoothing_iterations));
  s.add({.key = "decimation_ratio",
         .help = "Fraction of the extracted triangles kept",
         .min = 0.01,
         .max = 1,
         .stages = ex},
        LUNGPLAN_SETTING(decimation_ratio));
  s.add({.key = "cylinders", .help = "Also export B and P as meshes", .stages = ex}, LUNGPLAN_SETTING(cylinders));
  s.add({.key = "images", .help = "Write review images per plan", .stages = ex}, LUNGPLAN_SETTING(images));
  s.add({.key = "pages",
         .help = "Write a review page per plan (qc/review/<id>.html: three.js inlined, opens offline) and their index",
         .stages = ex},
        LUNGPLAN_SETTING(pages));
  s.add({.key = "page_screenshot",
         .help = "Screenshot the first plan's review page (qc/review/<id>.page.png) with headless Chromium when it is "
                 "on PATH",
         .stages = ex},
        LUNGPLAN_SETTING(page_screenshot));
  s.add(
      {.key = "dicom_seg",
       .help = "Write the masks as one DICOM SEG (meshes/segmentation.seg.dcm) referring to the CT's series, when the "
               "CT was read from a DICOM folder",
       .stages = ex},
      LUNGPLAN_SETTING(dicom_seg));
  s.add({.key = "decimator",
         .help = "fast = quadric edge collapse in passes; cgal = CGAL's edge collapse (about ten times slower)",
         .stages = ex},
        LUNGPLAN_SETTING(decimator));
  return s;
}

}  // namespace

const config::Schema<Settings>& settings_schema() {
  static const config::Schema<Settings> s = declare_settings_schema();
  return s;
}

}  // namespace lungplan::exporter
