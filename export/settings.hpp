#pragma once
#include <cstdint>
#include <string>

namespace lungplan::exporter {

struct Settings {
  bool obj = true;
  bool stl = true;
  bool ply = true;
  bool gltf = true;
  std::int64_t smoothing_iterations = 3;
  double decimation_ratio = 0.25;   // keep this fraction of the marching-cubes triangles
  bool cylinders = false;           // also export B and P as meshes
  bool images = true;               // review images per plan
  std::string decimator = "fast";   // "fast" (quadric collapse in passes) or "cgal" (CGAL's edge collapse)
};

}  // namespace lungplan::exporter
