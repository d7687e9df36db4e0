#pragma once
// Targets: a CSV with columns x, y, z and an optional id (any order, header required), in LPS
// or RAS (3D Slicer's frame, as the Med-MPD files are).
#include <filesystem>
#include <string>
#include <vector>

#include "core/frame.hpp"
#include "core/grid.hpp"

namespace lungplan::planner {

struct Target {
  std::string id;
  Vec3 lps = Vec3::Zero();
  std::string where;  // "targets file 'f.csv', line 3", for messages
};

// A target id names its plan file (plans/<id>.json): letters, digits, '-', '_' and '.', not
// starting with a dot, at most 100 characters, and not a name the stage writes itself.
inline constexpr const char* kTargetIdRule =
    "letters, digits, '-', '_' and '.', not starting with '.', at most 100 characters, and not 'manifest' or 'summary'";
// "" when the id is acceptable, else why not.
std::string target_id_problem(const std::string& id);
// Usage errors naming the row: an id that breaks the rule, or one given twice.
void check_target_ids(const std::vector<Target>& targets);

// Reads the CSV; ids are checked as above (a usage error naming the line).
std::vector<Target> read_targets_csv(const std::filesystem::path& path, Frame frame);

}  // namespace lungplan::planner
