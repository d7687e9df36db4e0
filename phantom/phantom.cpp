#include "phantom/phantom.hpp"

#include <fstream>
#include <iomanip>
#include <sstream>

#include "core/artifacts.hpp"
#include "core/fs.hpp"
#include "core/io.hpp"
#include "core/version.hpp"

namespace lungplan::phantom {

namespace stdfs = std::filesystem;

namespace {

// Builds a Tree from segments whose parent links chain a->b; roots get their own start node.
Tree tree_from_segments(const std::vector<Segment>& segs, const std::string& kind, double sample_mm,
                        const std::vector<std::string>& kinds = {}) {
  Tree t;
  std::vector<int> end_node(segs.size(), -1);
  auto add_node = [&](const Vec3& p) {
    t.nodes.push_back({int(t.nodes.size()), p});
    return int(t.nodes.size()) - 1;
  };
  for (std::size_t i = 0; i < segs.size(); ++i) {
    const Segment& s = segs[i];
    TreeEdge e;
    e.id = int(i);
    e.parent = s.parent;
    e.start = s.parent >= 0 ? end_node[std::size_t(s.parent)] : add_node(s.a);
    e.end = add_node(s.b);
    end_node[i] = e.end;
    e.generation = s.generation;
    e.radius_mm = s.radius;
    e.wall_mm = s.wall;
    e.lobe = lobe_name(s.lobe);
    e.kind = kinds.empty() ? kind : kinds[i];
    const double len = (s.b - s.a).norm();
    const int n = sample_mm > 0 ? std::max(1, int(std::ceil(len / sample_mm))) : 1;
    for (int q = 0; q <= n; ++q) e.centreline.push_back(s.a + (s.b - s.a) * (double(q) / n));
    t.edges.push_back(std::move(e));
  }
  return t;
}

}  // namespace

// An airway whose flow went on in one airway only (its sibling was a vessel-only branch) has no
// bifurcation in its lumen: join it with that child, as a skeleton sees it, and count
// generations by bifurcations.
Tree merge_unary(const Tree& in) {
  const auto children = in.children();
  Tree t;
  t.coordinate_system = in.coordinate_system;
  std::vector<int> new_node(in.nodes.size(), -1);
  auto node = [&](int old) {
    if (new_node[std::size_t(old)] < 0) {
      new_node[std::size_t(old)] = int(t.nodes.size());
      t.nodes.push_back({int(t.nodes.size()), in.node(old).position});
    }
    return new_node[std::size_t(old)];
  };
  std::vector<std::pair<int, int>> stack;  // (old edge, new parent edge)
  for (const auto& e : in.edges)
    if (e.parent < 0) stack.push_back({e.id, -1});
  while (!stack.empty()) {
    const auto [first, parent] = stack.back();
    stack.pop_back();
    TreeEdge e = in.edges[std::size_t(first)];
    e.start = node(e.start);
    int last = first;
    double weighted_r = e.radius_mm * e.length_mm(), total = e.length_mm();
    while (children[std::size_t(last)].size() == 1) {
      const TreeEdge& c = in.edges[std::size_t(children[std::size_t(last)][0])];
      e.centreline.insert(e.centreline.end(), c.centreline.begin() + 1, c.centreline.end());
      weighted_r += c.radius_mm * c.length_mm();
      total += c.length_mm();
      last = c.id;
    }
    e.radius_mm = total > 0 ? weighted_r / total : e.radius_mm;
    e.end = node(in.edges[std::size_t(last)].end);
    e.id = int(t.edges.size());
    e.parent = parent;
    e.generation = parent < 0 ? 0 : t.edges[std::size_t(parent)].generation + 1;
    t.edges.push_back(e);
    const auto& ch = children[std::size_t(last)];
    for (auto it = ch.rbegin(); it != ch.rend(); ++it) stack.push_back({*it, e.id});
  }
  // Breadth-first numbering is not needed by readers; ids are 0..n-1 in creation order.
  return t;
}

Tree airway_truth_tree(const Anatomy& an) {
  Tree t = merge_unary(tree_from_segments(an.airways, "airway", 0.5));
  t.root = 0;
  // The trachea starts above the scan: the truth is what the scan holds, so the root edge begins
  // at its first point inside the grid (and the root node moves there).
  for (auto& e : t.edges) {
    if (e.parent >= 0) continue;
    std::size_t first = 0;
    while (first + 1 < e.centreline.size() && !an.grid.contains_world(e.centreline[first])) ++first;
    if (first == 0) continue;
    e.centreline.erase(e.centreline.begin(), e.centreline.begin() + std::ptrdiff_t(first));
    if (!e.radius_profile.empty())
      e.radius_profile.erase(e.radius_profile.begin(), e.radius_profile.begin() + std::ptrdiff_t(first));
    t.nodes[std::size_t(e.start)].position = e.centreline.front();
  }
  t.extra["source"] = "lungplan-phantom ground truth";
  t.extra["generations"] = t.max_generation() + 1;
  return t;
}

Tree vessel_truth_tree(const Anatomy& an) {
  std::vector<Segment> all;
  std::vector<std::string> kinds;
  for (const auto* group : {&an.arteries, &an.veins}) {
    const int offset = int(all.size());
    for (Segment s : *group) {
      s.id += offset;
      if (s.parent >= 0) s.parent += offset;
      all.push_back(s);
      kinds.push_back(std::string(group == &an.arteries ? "artery" : "vein") +
                      (s.radius >= kLargeVesselRadiusMm ? " large" : " small"));
    }
  }
  for (Segment s : an.central_vessels) {
    s.id = int(all.size());
    s.parent = -1;
    s.generation = 0;
    all.push_back(s);
    kinds.push_back("great vessel");
  }
  Tree t = tree_from_segments(all, "", 0, kinds);
  t.root = 0;
  t.extra["source"] = "lungplan-phantom ground truth";
  t.extra["large_vessel_radius_mm"] = kLargeVesselRadiusMm;
  return t;
}

json label_table() {
  return {{"0", "air outside the body"},
          {"1", "soft tissue (skin, muscle, organs, discs, CSF)"},
          {"2", "bone"},
          {"3", "heart and great vessels (mediastinal blood)"},
          {"4", "fat"},
          {"11", "parenchyma RUL"},
          {"12", "parenchyma RML"},
          {"13", "parenchyma RLL"},
          {"14", "parenchyma LUL"},
          {"15", "parenchyma LLL"},
          {"16", "fissure"},
          {"20", "airway lumen"},
          {"21", "airway wall"},
          {"30", "large pulmonary vessel (radius >= 1.5 mm)"},
          {"31", "small pulmonary vessel"},
          {"40", "nodule"}};
}

std::vector<std::string> write_truth(const stdfs::path& dir, const TruthFiles& t, const Provenance& origin) {
  namespace a = artifacts;
  std::vector<std::string> files;
  const auto put = [&](const Artifact& art) {
    files.emplace_back(art.name);
    const stdfs::path p = dir / art.name;
    fs::ensure_dir(p.parent_path());
    return p;
  };
  io::write(put(a::ct), t.rendered.ct, origin);
  io::write(put(a::truth_labels), t.rendered.labels, origin);
  io::write(put(a::truth_lobes), t.rendered.lobes, origin);
  t.airways.write(put(a::truth_airway_tree), origin);
  if (t.vessels) t.vessels->write(put(a::truth_vessels), origin);
  json nodules = json::array();
  std::ostringstream csv;
  csv << "id,x,y,z\n" << std::setprecision(10);
  for (const auto& n : t.nodules) {
    nodules.push_back(
        {{"id", n.id}, {"centre", lungplan::to_json(n.centre)}, {"radius_mm", n.radius_mm}, {"lobe", n.lobe}});
    csv << n.id << "," << n.centre.x() << "," << n.centre.y() << "," << n.centre.z() << "\n";
  }
  write_json_atomic(
      put(a::truth_nodules),
      stamped({{"format", "lungplan.nodules/1"}, {"coordinate_system", "LPS"}, {"nodules", nodules}}, origin));
  fs::write_text_atomic(put(a::phantom_targets), csv.str());
  write_json_atomic(put(a::truth_label_names), stamped(t.label_names, origin));
  return files;
}

std::vector<std::string> write_phantom(const stdfs::path& dir, const Anatomy& an, const Rendered& r,
                                       const Provenance& origin) {
  const json names = {{"format", "lungplan.labels/1"},
                      {"labels", label_table()},
                      {"lobes", {{"1", "RUL"}, {"2", "RML"}, {"3", "RLL"}, {"4", "LUL"}, {"5", "LLL"}}},
                      {"stats",
                       {{"airway_branches", an.stats.airway_branches},
                        {"airway_generations", an.stats.airway_generations},
                        {"artery_segments", an.stats.artery_segments},
                        {"vein_segments", an.stats.vein_segments},
                        {"pruned_vessel_segments", an.stats.pruned_vessel_segments},
                        {"min_airway_diameter_mm", an.min_airway_diameter}}},
                      {"tool_version", kVersion},
                      {"seed", an.settings.seed},
                      {"preset", an.settings.preset}};
  const Tree airways = airway_truth_tree(an), vessels = vessel_truth_tree(an);
  std::vector<TruthNodule> nodules;
  for (const auto& n : an.nodules) nodules.push_back({n.id, n.centre, n.radius, lobe_name(n.lobe)});
  return write_truth(dir, {r, airways, &vessels, nodules, names}, origin);
}

}  // namespace lungplan::phantom
