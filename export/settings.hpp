#pragma once
#include <cstdint>
#include <string>

#include <nlohmann/json.hpp>

#include "core/config_fwd.hpp"

namespace lungplan::exporter {

// fast: quadric collapse in passes (export/fast_decimate.cpp); cgal: CGAL's edge collapse.
enum class Decimator { fast, cgal };
NLOHMANN_JSON_SERIALIZE_ENUM(Decimator, {{Decimator::fast, "fast"}, {Decimator::cgal, "cgal"}})

struct Settings {
  bool obj = true;
  bool stl = true;
  bool ply = true;
  bool gltf = true;
  std::int64_t smoothing_iterations = 3;
  double decimation_ratio = 0.25;  // keep this fraction of the marching-cubes triangles
  bool cylinders = false;          // also export B and P as meshes
  bool images = true;              // review images per plan
  bool pages = true;               // review pages (HTML, three.js) per plan and their index
  bool page_screenshot = true;     // a screenshot of the first page, when Chromium is on PATH
  bool dicom_seg = true;           // meshes/segmentation.seg.dcm when the CT is a DICOM series
  Decimator decimator = Decimator::fast;
};

// The keys of export.*, relative to the section (settings.cpp).
const config::Schema<Settings>& settings_schema();

}  // namespace lungplan::exporter
