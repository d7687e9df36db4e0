#pragma once
// Targets: a CSV with columns x, y, z and an optional id (any order, header required), in LPS
// or RAS (3D Slicer's frame, as the Med-MPD files are).
#include <filesystem>
#include <string>
#include <vector>

#include "core/grid.hpp"

namespace lungplan::planner {

struct Target {
  std::string id;
  Vec3 lps = Vec3::Zero();
};

std::vector<Target> read_targets_csv(const std::filesystem::path& path, const std::string& frame);
Vec3 to_lps(const Vec3& p, const std::string& frame);

}  // namespace lungplan::planner
