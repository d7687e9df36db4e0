#include "phantom/eval.hpp"

#include <algorithm>
#include <cmath>
#include <iomanip>
#include <numeric>
#include <sstream>
#include <unordered_map>

#include "core/artifacts.hpp"
#include "core/edt.hpp"
#include "core/error.hpp"
#include "core/io.hpp"
#include "core/morphology.hpp"
#include "phantom/anatomy.hpp"

namespace lungplan::phantom {

namespace stdfs = std::filesystem;

double dice(const Mask& a, const Mask& b) {
  std::uint64_t both = 0, na = 0, nb = 0;
  for (std::size_t n = 0; n < a.data.size(); ++n) {
    const bool x = a.data[n] != 0, y = b.data[n] != 0;
    both += x && y, na += x, nb += y;
  }
  return na + nb == 0 ? 1.0 : 2.0 * double(both) / double(na + nb);
}

namespace {

// Length each centreline point stands for: half of each adjacent piece.
std::vector<double> point_weights(const TreeEdge& e) {
  std::vector<double> w(e.centreline.size(), 0.0);
  for (std::size_t i = 1; i < e.centreline.size(); ++i) {
    const double l = (e.centreline[i] - e.centreline[i - 1]).norm();
    w[i - 1] += 0.5 * l;
    w[i] += 0.5 * l;
  }
  return w;
}

// Nearest-point queries on a cloud of points (uniform hash grid).
class PointIndex {
 public:
  PointIndex(std::vector<Vec3> pts, std::vector<int> tags, double cell)
      : pts_(std::move(pts)), tags_(std::move(tags)), cell_(cell) {
    for (std::size_t i = 0; i < pts_.size(); ++i) cells_[key(cell_of(pts_[i]))].push_back(int(i));
  }
  // Nearest point within max_dist: its index, or -1.
  int nearest(const Vec3& p, double max_dist, double* dist) const {
    const Index3 c = cell_of(p);
    const auto r = std::int64_t(std::ceil(max_dist / cell_));
    int best = -1;
    double bd = max_dist * max_dist;
    for (std::int64_t dz = -r; dz <= r; ++dz)
      for (std::int64_t dy = -r; dy <= r; ++dy)
        for (std::int64_t dx = -r; dx <= r; ++dx) {
          const auto it = cells_.find(key({c[0] + dx, c[1] + dy, c[2] + dz}));
          if (it == cells_.end()) continue;
          for (int i : it->second) {
            const double d = (pts_[std::size_t(i)] - p).squaredNorm();
            if (d <= bd) bd = d, best = i;
          }
        }
    if (dist) *dist = std::sqrt(bd);
    return best;
  }
  int tag(int i) const { return tags_[std::size_t(i)]; }

 private:
  Index3 cell_of(const Vec3& p) const {
    return {std::int64_t(std::floor(p.x() / cell_)), std::int64_t(std::floor(p.y() / cell_)),
            std::int64_t(std::floor(p.z() / cell_))};
  }
  static std::int64_t key(const Index3& c) {
    return (c[0] + 100000) + 200000 * ((c[1] + 100000) + 200000 * (c[2] + 100000));
  }
  std::vector<Vec3> pts_;
  std::vector<int> tags_;
  double cell_;
  std::unordered_map<std::int64_t, std::vector<int>> cells_;
};

double percentile(std::vector<double> v, double q) {
  if (v.empty()) return 0;
  std::sort(v.begin(), v.end());
  return v[std::min(v.size() - 1, std::size_t(q * double(v.size() - 1) + 0.5))];
}

Mask label_mask(const Mask& labels, std::initializer_list<int> values) {
  Mask m(labels.grid, 0);
  for (std::size_t n = 0; n < m.data.size(); ++n)
    m.data[n] = std::find(values.begin(), values.end(), int(labels.data[n])) != values.end();
  return m;
}

}  // namespace

AirwayScore score_airways(const Mask& predicted, const Tree& truth, const Mask& truth_lumen) {
  Mask lcc = predicted.clone();
  for (auto& v : lcc.data) v = v ? 1 : 0;
  keep_largest_component(lcc, Connectivity::full26);
  AirwayScore s;
  for (std::size_t b = 0; b + 1 < std::size(kRadiusBinsMm); ++b)
    s.by_radius.push_back({.min_mm = kRadiusBinsMm[b], .max_mm = kRadiusBinsMm[b + 1]});
  for (const auto& e : truth.edges) {
    AirwayScore::Bin& bin = *std::find_if(s.by_radius.begin(), s.by_radius.end(),
                                          [&](const AirwayScore::Bin& x) { return e.radius_mm < x.max_mm; });
    const auto w = point_weights(e);
    double inside = 0, total = 0;
    for (std::size_t i = 0; i < e.centreline.size(); ++i) {
      total += w[i];
      if (lcc.at_world(e.centreline[i], 0)) inside += w[i];
    }
    s.length_mm += total;
    s.length_detected_mm += inside;
    bin.length_mm += total;
    bin.length_detected_mm += inside;
    bin.branch_ids.push_back(e.id);
    ++s.branches;
    if (total > 0 && inside >= 0.8 * total) ++s.branches_detected, bin.detected_ids.push_back(e.id);
  }
  std::uint64_t pred = 0, hit = 0;
  for (std::size_t n = 0; n < lcc.data.size(); ++n)
    if (lcc.data[n]) ++pred, hit += truth_lumen.data[n] != 0;
  s.td = s.length_mm > 0 ? s.length_detected_mm / s.length_mm : 0;
  s.bd = s.branches > 0 ? double(s.branches_detected) / s.branches : 0;
  s.precision = pred > 0 ? double(hit) / double(pred) : 0;
  return s;
}

// Long because matching the extracted branches to the truth and scoring them share the voting
// tables; the two halves are marked below.
TreeScore score_tree(const Tree& ex, const Tree& truth, const Mask& labels, double min_radius) {
  TreeScore s;
  std::vector<Vec3> pts;
  std::vector<int> tags;
  for (const auto& e : ex.edges)
    for (const auto& p : e.centreline) pts.push_back(p), tags.push_back(e.id);
  const PointIndex index(pts, tags, 2.0);
  std::vector<double> dists;
  double radius_err = 0;
  int radius_n = 0;
  for (const auto& t : truth.edges) {
    if (t.radius_mm < min_radius) continue;
    ++s.truth_branches;
    const double tol = std::max(1.5, t.radius_mm);
    std::unordered_map<int, int> votes;
    std::vector<double> d_here;
    int near = 0;
    // Which extracted edge it is: vote with the middle part only, since near its ends a branch
    // shares junctions with its parent, sibling and children.
    const double parent_r = t.parent >= 0 ? truth.edges[std::size_t(t.parent)].radius_mm : 0.0;
    const double len = t.length_mm();
    const double lo = std::min(std::max(parent_r, 0.3 * len), 0.5 * len);
    const double hi = std::max(len - std::max(t.radius_mm, 0.2 * len), 0.5 * len);
    double along = 0;
    for (std::size_t q = 0; q < t.centreline.size(); ++q) {
      if (q > 0) along += (t.centreline[q] - t.centreline[q - 1]).norm();
      double d = 0;
      const int i = index.nearest(t.centreline[q], tol, &d);
      if (i < 0) continue;
      ++near;
      d_here.push_back(d);
      if (along >= lo - 1e-9 && along <= hi + 1e-9) votes[index.tag(i)]++;
    }
    if (votes.empty())
      if (const int i = index.nearest(t.centreline.back(), tol, nullptr); i >= 0) votes[index.tag(i)]++;
    if (votes.empty()) continue;
    if (t.centreline.empty() || double(near) < 0.8 * double(t.centreline.size())) continue;
    ++s.matched;
    dists.insert(dists.end(), d_here.begin(), d_here.end());
    int best = -1, best_votes = 0;
    for (const auto& [edge, v] : votes)
      if (v > best_votes) best = edge, best_votes = v;
    const TreeEdge& m = ex.edges[std::size_t(best)];
    radius_err += std::abs(m.radius_mm - t.radius_mm);
    s.radius_bias_mm += m.radius_mm - t.radius_mm;
    ++radius_n;
    ++s.generations_checked;
    s.generations_right += m.generation == t.generation;
    s.generation_offsets[m.generation - t.generation]++;
    if (!t.lobe.empty()) {
      ++s.lobes_checked;
      s.lobes_right += m.lobe == t.lobe;
    }
  }
  s.centreline_mean_mm = dists.empty() ? 0 : std::accumulate(dists.begin(), dists.end(), 0.0) / double(dists.size());
  s.centreline_p95_mm = percentile(dists, 0.95);
  s.radius_error_mm = radius_n ? radius_err / radius_n : 0;
  s.radius_bias_mm = radius_n ? s.radius_bias_mm / radius_n : 0;
  s.radius_error_voxels = s.radius_error_mm / labels.grid.spacing.minCoeff();
  if (!ex.nodes.empty()) {
    const Vec3 root = ex.node(ex.root).position;
    // In the trachea: inside its lumen, nearer the trachea's centreline than any other branch's.
    double best = 1e30;
    int nearest_edge = -1;
    for (const auto& t : truth.edges)
      for (const auto& p : t.centreline)
        if (const double d = (p - root).norm(); d < best) best = d, nearest_edge = t.id;
    s.root_in_trachea = nearest_edge >= 0 && truth.edges[std::size_t(nearest_edge)].generation == 0 &&
                        labels.at_world(root, 0) == kAirwayLumen;
  }
  return s;
}

namespace {

// Whether a segmentation region named `part` lies in the truth region `region`: "RUL+RML" holds
// RUL, RML and RUL+RML.
bool within(const std::string& region, const std::string& part) {
  if (part == region) return true;
  for (std::size_t at = 0; at <= region.size();) {
    const std::size_t plus = std::min(region.find('+', at), region.size());
    if (part == region.substr(at, plus - at)) return true;
    at = plus + 1;
  }
  return false;
}

// Lobe Dice by name (the segmentation's labels.json against the truth's lobes, named by the truth's
// labels.json, by default 1..5 = RUL..LLL; a truth region named "RUL+RML" is scored against the union
// of the segmentation's RUL and RML), when the segmentation has lobes; and the fissures' mean distance
// each way (mm), when it has fissures.
void score_lobes(const EvalInputs& in, const Mask& truth_labels, const Mask& truth_lobes, json& out) {
  const stdfs::path names_path = in.segmentation_dir / artifacts::label_names.name;
  if (!stdfs::exists(names_path)) return;
  const json names = read_json_file(names_path);
  if (names.value("planning_regions", "") != "lobes" || !names.contains("lungs")) return;
  json truth_names = {{"1", "RUL"}, {"2", "RML"}, {"3", "RLL"}, {"4", "LUL"}, {"5", "LLL"}};
  if (const stdfs::path p = in.truth_dir / artifacts::truth_label_names.name; stdfs::exists(p))
    truth_names = read_json_file(p).value("lobes", truth_names);
  const Mask seg = io::read_mask_on_grid(in.segmentation_dir / artifacts::lungs.name, truth_labels.grid);
  json per = json::object();
  double sum = 0;
  for (const auto& [value, name_json] : truth_names.items()) {
    const int q = std::stoi(value);
    const auto name = name_json.get<std::string>();
    std::vector<bool> in_region(256, false);
    for (const auto& [k, v] : names["lungs"].items())
      in_region[std::size_t(std::stoi(k))] = within(name, v.get<std::string>());
    std::uint64_t both = 0, na = 0, nb = 0;
    for (std::size_t n = 0; n < seg.data.size(); ++n) {
      const bool x = in_region[seg.data[n]] && seg.data[n] != 0, y = truth_lobes.data[n] == q;
      both += x && y, na += x, nb += y;
    }
    const double d = na + nb == 0 ? 1.0 : 2.0 * double(both) / double(na + nb);
    per[name] = d;
    sum += d;
  }
  out["lobes"] = {{"dice", per}, {"dice_mean", truth_names.empty() ? 0.0 : sum / double(truth_names.size())}};
  const stdfs::path fissure_path = in.segmentation_dir / artifacts::fissures.name;
  if (!stdfs::exists(fissure_path)) return;
  const Mask found = io::read_mask_on_grid(fissure_path, truth_labels.grid);
  const Mask truth = label_mask(truth_labels, {kFissure});
  const auto mean_distance = [](const Mask& from, const Mask& to) {
    const FloatVolume d = distance_transform(to, Feature::nonzero);
    double s = 0;
    std::uint64_t n = 0;
    for (std::size_t i = 0; i < from.data.size(); ++i)
      if (from.data[i] && std::isfinite(d.data[i])) s += d.data[i], ++n;
    return n ? s / double(n) : INFINITY;
  };
  out["lobes"]["fissure_found_to_truth_mm"] = mean_distance(found, truth);
  out["lobes"]["fissure_truth_to_found_mm"] = mean_distance(truth, found);
}

// The airway measures per radius bin, then for radius at least each bin's lower edge, and the
// detected branches' ids (to compare two segmentations branch by branch).
json radius_bins(const AirwayScore& a) {
  json bins = json::array(), from = json::array(), detected = json::array();
  for (std::size_t b = 0; b < a.by_radius.size(); ++b) {
    const AirwayScore::Bin& x = a.by_radius[b];
    bins.push_back({{"min_mm", x.min_mm},
                    {"max_mm", x.max_mm},
                    {"length_mm", x.length_mm},
                    {"tree_length_detected", x.length_mm > 0 ? x.length_detected_mm / x.length_mm : 0.0},
                    {"branches", x.branch_ids.size()},
                    {"branches_found", x.detected_ids.size()},
                    {"branch_ids", x.branch_ids}});
    double length = 0, found = 0;
    for (std::size_t c = b; c < a.by_radius.size(); ++c)
      length += a.by_radius[c].length_mm, found += a.by_radius[c].length_detected_mm;
    from.push_back({{"min_mm", x.min_mm}, {"tree_length_detected", length > 0 ? found / length : 0.0}});
    for (int id : x.detected_ids) detected.push_back(id);
  }
  return {{"bins", bins}, {"from", from}, {"detected_branch_ids", detected}};
}

}  // namespace

json evaluate(const EvalInputs& in) {
  namespace art = artifacts;
  const Mask labels = io::read_mask(in.truth_dir / art::truth_labels.name);
  const Mask lobes = io::read_mask_on_grid(in.truth_dir / art::truth_lobes.name, labels.grid);
  const Tree truth = Tree::read(in.truth_dir / art::truth_airway_tree.name);
  json out;
  out["format"] = "lungplan.eval/1";
  auto seg = [&](const Artifact& art) { return io::read_mask_on_grid(in.segmentation_dir / art.name, labels.grid); };
  const Mask lungs = seg(art::lungs);
  const Mask airways = seg(art::airways);
  const Mask vessels = seg(art::vessels);
  out["dice"] = {{"lungs", dice(lungs, lobes)},
                 {"airways", dice(airways, label_mask(labels, {kAirwayLumen}))},
                 {"large_vessels", dice(vessels, label_mask(labels, {kLargeVessel}))}};
  score_lobes(in, labels, lobes, out);
  const AirwayScore a = score_airways(airways, truth, label_mask(labels, {kAirwayLumen}));
  out["airways"] = {{"tree_length_detected", a.td},
                    {"branches_detected", a.bd},
                    {"precision", a.precision},
                    {"branches", a.branches},
                    {"branches_found", a.branches_detected},
                    {"length_mm", a.length_mm},
                    {"length_detected_mm", a.length_detected_mm}};
  out["airways"]["by_radius"] = radius_bins(a);
  if (in.tree && stdfs::exists(*in.tree)) {
    const Tree ex = Tree::read(*in.tree);
    const TreeScore t = score_tree(ex, truth, labels, 1.0);
    out["tree"] = {
        {"truth_branches_radius_ge_1mm", t.truth_branches},
        {"matched", t.matched},
        {"matched_fraction", t.truth_branches ? double(t.matched) / t.truth_branches : 0.0},
        {"centreline_mean_mm", t.centreline_mean_mm},
        {"centreline_p95_mm", t.centreline_p95_mm},
        {"radius_error_mm", t.radius_error_mm},
        {"radius_error_voxels", t.radius_error_voxels},
        {"radius_bias_mm", t.radius_bias_mm},
        {"generations_right", t.generations_checked ? double(t.generations_right) / t.generations_checked : 0.0},
        {"lobes_named_right", t.lobes_checked ? double(t.lobes_right) / t.lobes_checked : 0.0},
        {"lobes_checked", t.lobes_checked},
        {"root_in_trachea", t.root_in_trachea}};
    json offsets = json::object();
    for (const auto& [d, n] : t.generation_offsets) offsets[std::to_string(d)] = n;
    out["tree"]["generation_offsets"] = offsets;
  }
  return out;
}

std::string format_table(const json& s) {
  std::ostringstream os;
  os << std::fixed << std::setprecision(3);
  os << "measure                          value\n";
  for (const auto& [k, v] : s["dice"].items())
    os << "dice " << std::left << std::setw(28) << k << v.get<double>() << "\n";
  if (s.contains("lobes")) {
    for (const auto& [k, v] : s["lobes"]["dice"].items())
      os << "dice lobe " << std::left << std::setw(23) << k << v.get<double>() << "\n";
    os << "dice lobes, mean                 " << s["lobes"]["dice_mean"].get<double>() << "\n";
    if (s["lobes"].contains("fissure_found_to_truth_mm"))
      os << "fissure distance found / truth   " << s["lobes"]["fissure_found_to_truth_mm"].get<double>() << " / "
         << s["lobes"]["fissure_truth_to_found_mm"].get<double>() << " mm\n";
  }
  const auto& a = s["airways"];
  os << "airway tree length detected (TD) " << a["tree_length_detected"].get<double>() << "\n";
  os << "airway branches detected (BD)    " << a["branches_detected"].get<double>() << "  (" << a["branches_found"]
     << " of " << a["branches"] << ")\n";
  os << "airway precision                 " << a["precision"].get<double>() << "\n";
  for (const auto& b : a["by_radius"]["from"])
    if (b["min_mm"].get<double>() > 0)
      os << "airway TD, radius >= " << std::left << std::setw(12)
         << (std::to_string(b["min_mm"].get<double>()).substr(0, 4) + " mm") << b["tree_length_detected"].get<double>()
         << "\n";
  if (s.contains("tree")) {
    const auto& t = s["tree"];
    os << "tree branches (r >= 1 mm) found  " << t["matched_fraction"].get<double>() << "  (" << t["matched"] << " of "
       << t["truth_branches_radius_ge_1mm"] << ")\n";
    os << "centreline distance mean / p95   " << t["centreline_mean_mm"].get<double>() << " / "
       << t["centreline_p95_mm"].get<double>() << " mm\n";
    os << "radius error                     " << t["radius_error_mm"].get<double>()
       << " mm = " << t["radius_error_voxels"].get<double>() << " voxel (bias " << t["radius_bias_mm"].get<double>()
       << " mm)\n";
    os << "generations right                " << t["generations_right"].get<double>() << "\n";
    if (t["lobes_checked"].get<int>() > 0)
      os << "lobes named right                " << t["lobes_named_right"].get<double>() << " of "
         << t["lobes_checked"].get<int>() << " branches\n";
    os << "root in trachea                  " << (t["root_in_trachea"].get<bool>() ? "yes" : "no") << "\n";
  }
  return os.str();
}

}  // namespace lungplan::phantom
