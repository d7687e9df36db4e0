#include "core/tree.hpp"

#include <algorithm>

#include "core/error.hpp"

namespace lungplan {

double TreeEdge::length_mm() const {
  double l = 0;
  for (std::size_t i = 1; i < centreline.size(); ++i) l += (centreline[i] - centreline[i - 1]).norm();
  return l;
}

json Tree::to_json() const {
  json nodes_j = json::array();
  for (const auto& n : nodes) nodes_j.push_back({{"id", n.id}, {"position", lungplan::to_json(n.position)}});
  json edges_j = json::array();
  for (const auto& e : edges) {
    json line = json::array();
    for (const auto& p : e.centreline) line.push_back(lungplan::to_json(p));
    json ej{{"id", e.id},
            {"parent", e.parent},
            {"start", e.start},
            {"end", e.end},
            {"generation", e.generation},
            {"length_mm", e.length_mm()},
            {"radius_mm", e.radius_mm},
            {"centreline", line}};
    if (!e.radius_profile.empty()) ej["radius_profile"] = e.radius_profile;
    if (e.wall_mm > 0) ej["wall_mm"] = e.wall_mm;
    if (!e.lobe.empty()) ej["lobe"] = e.lobe;
    if (!e.kind.empty()) ej["kind"] = e.kind;
    edges_j.push_back(std::move(ej));
  }
  json j{{"format", kTreeFormat},
         {"coordinate_system", coordinate_system},
         {"root", root},
         {"nodes", nodes_j},
         {"edges", edges_j}};
  for (const auto& [k, v] : extra.items()) j[k] = v;
  return j;
}

Tree Tree::from_json(const json& j, const std::string& source) {
  if (j.value("format", "") != kTreeFormat)
    throw_input("'" + source + "' is not an airway tree (format " + j.value("format", std::string("none")) +
                ", expected " + kTreeFormat + ")");
  Tree t;
  try {
    t.coordinate_system = j.at("coordinate_system").get<std::string>();
    if (t.coordinate_system != "LPS") throw_input("'" + source + "' is in " + t.coordinate_system + "; LPS expected");
    t.root = j.at("root").get<int>();
    for (const auto& n : j.at("nodes"))
      t.nodes.push_back({n.at("id").get<int>(), vec3_from_json(n.at("position"), source + " node")});
    for (const auto& e : j.at("edges")) {
      TreeEdge te;
      te.id = e.at("id").get<int>();
      te.parent = e.at("parent").get<int>();
      te.start = e.at("start").get<int>();
      te.end = e.at("end").get<int>();
      te.generation = e.at("generation").get<int>();
      te.radius_mm = e.at("radius_mm").get<double>();
      te.wall_mm = e.value("wall_mm", 0.0);
      te.lobe = e.value("lobe", "");
      te.kind = e.value("kind", "");
      for (const auto& p : e.at("centreline")) te.centreline.push_back(vec3_from_json(p, source + " centreline"));
      if (e.contains("radius_profile")) te.radius_profile = e.at("radius_profile").get<std::vector<double>>();
      t.edges.push_back(std::move(te));
    }
    for (const auto& [k, v] : j.items())
      if (k != "format" && k != "coordinate_system" && k != "root" && k != "nodes" && k != "edges") t.extra[k] = v;
  } catch (const json::exception& e) {
    throw_input("'" + source + "' is not a valid airway tree: " + e.what());
  }
  for (std::size_t i = 0; i < t.edges.size(); ++i)
    if (t.edges[i].id != int(i)) throw_input("'" + source + "': edge ids must be 0..n-1 in order");
  for (std::size_t i = 0; i < t.nodes.size(); ++i)
    if (t.nodes[i].id != int(i)) throw_input("'" + source + "': node ids must be 0..n-1 in order");
  return t;
}

Tree Tree::read(const std::filesystem::path& path) { return from_json(read_json_file(path), path.string()); }

void Tree::write(const std::filesystem::path& path, const Provenance& provenance) const {
  write_json_atomic(path, stamped(to_json(), provenance));
}

std::vector<std::vector<int>> Tree::children() const {
  std::vector<std::vector<int>> c(edges.size());
  for (const auto& e : edges)
    if (e.parent >= 0) c[std::size_t(e.parent)].push_back(e.id);
  return c;
}

const TreeNode& Tree::node(int id) const { return nodes.at(std::size_t(id)); }

int Tree::max_generation() const {
  int g = -1;
  for (const auto& e : edges) g = std::max(g, e.generation);
  return g;
}

double Tree::total_length_mm() const {
  double l = 0;
  for (const auto& e : edges) l += e.length_mm();
  return l;
}

}  // namespace lungplan
