#pragma once
// A directed airway (or vessel) tree: nodes with LPS positions, edges directed away from the
// root, each with its centreline and radius profile. Written as airway_tree.json
// (format "lungplan.airway_tree/1", documented in docs/airway_tree.md) by the skeleton stage,
// and by the phantom for its ground truth.
#include <filesystem>
#include <string>
#include <vector>

#include "core/grid.hpp"
#include "core/json.hpp"
#include "core/provenance.hpp"

namespace lungplan {

inline constexpr const char* kTreeFormat = "lungplan.airway_tree/1";

struct TreeNode {
  int id = 0;
  Vec3 position = Vec3::Zero();
};

struct TreeEdge {
  int id = 0;
  int parent = -1;                     // parent edge, -1 for the root edge(s)
  int start = 0, end = 0;              // node ids; start is nearer the root
  int generation = 0;                  // 0 = trachea
  double radius_mm = 0;                // mean lumen radius
  double wall_mm = 0;                  // wall thickness (truth only; 0 when unknown)
  std::string lobe;                    // "RUL".."LLL", "" for central airways or when unknown
  std::string kind;                    // free label ("airway", "artery", "vein", ...)
  std::vector<Vec3> centreline;        // from start to end, LPS mm
  std::vector<double> radius_profile;  // per centreline point, mm (may be empty)
  double length_mm() const;
};

struct Tree {
  std::string coordinate_system = "LPS";
  int root = 0;  // root node id
  std::vector<TreeNode> nodes;
  std::vector<TreeEdge> edges;
  json extra = json::object();  // stage-specific fields (stats, cycles broken, ...)

  json to_json() const;
  static Tree from_json(const json& j, const std::string& source);
  static Tree read(const std::filesystem::path& path);
  void write(const std::filesystem::path& path, const Provenance& provenance = {}) const;
  // Children of each edge, by edge index.
  std::vector<std::vector<int>> children() const;
  const TreeNode& node(int id) const;
  int max_generation() const;
  double total_length_mm() const;
};

}  // namespace lungplan
