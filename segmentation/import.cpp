// Existing masks into the project's layout, and lobes from fissures.
#include <algorithm>
#include <cmath>

#include "core/edt.hpp"
#include "core/error.hpp"
#include "core/filters.hpp"
#include "core/io.hpp"
#include "core/morphology.hpp"
#include "core/progress.hpp"
#include "segmentation/internal.hpp"
#include "segmentation/segment.hpp"

namespace lungplan::segmentation {

namespace detail {

namespace {

struct Part {
  std::uint32_t component;
  std::uint8_t side;  // 1 right, 2 left
  Vec3 centroid;
  std::uint64_t size;
};

// Whether part `a` holds more of the front low corner of the two parts' lung than part `b`: the
// lowest 40 % of its height and the front 35 % of its depth, where the right middle lobe lies.
bool holds_front_low_corner(const Mask& lobes, std::uint8_t a, std::uint8_t b) {
  const Grid& g = lobes.grid;
  const auto each = [&](const auto& f) {  // every other voxel of the two parts, with its point
    for (std::int64_t k = 0; k < g.size[2]; k += 2)
      for (std::int64_t j = 0; j < g.size[1]; j += 2)
        for (std::int64_t i = 0; i < g.size[0]; i += 2)
          if (const std::uint8_t v = lobes(i, j, k); v == a || v == b) f(g.to_world(i, j, k), v);
  };
  Vec3 lo = Vec3::Constant(1e30), hi = Vec3::Constant(-1e30);
  each([&](const Vec3& p, std::uint8_t) { lo = lo.cwiseMin(p), hi = hi.cwiseMax(p); });
  std::uint64_t in_a = 0, in_b = 0;
  each([&](const Vec3& p, std::uint8_t v) {  // LPS: +z is up, +y is back
    if (p.z() < lo.z() + 0.4 * (hi.z() - lo.z()) && p.y() < lo.y() + 0.35 * (hi.y() - lo.y()))
      (v == a ? in_a : in_b) += 1;
  });
  return in_a > in_b;
}

}  // namespace

// Long because the seed search, the seeded watershed and the naming of the parts share the distance
// map and labels over the whole lung; its steps are marked below.
bool lobes_from_fissures(Mask& lungs, const Mask& fissures, std::vector<std::string>& names, json& log) {
  const Grid& g = lungs.grid;
  Progress progress("lobes from fissures");
  // Real fissures are incomplete surfaces, so the lung between them is rarely cut in pieces.
  // Seeds instead: per lung, the regions deeper than R from any fissure, for the R that gives
  // the most large regions (up to the lobes the lung has), the smallest of them largest; then a
  // seeded watershed on the distance to the fissures grows them back, meeting at the fissures
  // and, across their gaps, where the distance has its ridges.
  const FloatVolume d_fissure = distance_transform(fissures, Feature::nonzero);
  const std::int64_t nx = g.size[0], ny = g.size[1], nz = g.size[2];
  Mask seeds(g, 0);  // part index + 1
  std::vector<Part> parts;
  int sides_split = 0;
  json per_side = json::object();
  for (std::uint8_t side = 1; side <= 2; ++side) {
    std::uint64_t total = 0;
    for (auto v : lungs.data) total += v == side;
    if (total == 0) continue;
    const int wanted = side == 1 ? 3 : 2;
    int best_count = 0;
    double best_r = 0;
    std::uint64_t best_smallest = 0;
    Components best;
    // The depth giving the most seeds, and of those the one whose smallest seed is largest: a
    // fissure's gap joins two lobes' seeds at small depths, while a third seed found there may be
    // a fragment of a lobe; at the right depth each seed is the core of a lobe.
    for (double r = 5.0; r <= 40.0; r += 2.5) {
      Mask deep(g, 0);
      for (std::size_t n = 0; n < deep.data.size(); ++n) deep.data[n] = lungs.data[n] == side && d_fissure.data[n] > r;
      Components cc = connected_components(deep, Connectivity::face6);
      int count = 0;
      for (std::uint32_t l = 0; l < cc.count() && count < wanted; ++l)
        if (double(cc.sizes[l]) >= 0.03 * double(total)) ++count;
      const std::uint64_t smallest = count > 0 ? cc.sizes[std::size_t(count - 1)] : 0;
      if (count > best_count || (count == best_count && count > 0 && smallest > best_smallest))
        best_count = count, best_r = r, best_smallest = smallest, best = std::move(cc);
    }
    per_side[side == 1 ? "right" : "left"] = {{"parts", best_count},
                                              {"seed_depth_mm", best_r},
                                              {"smallest_seed_share", double(best_smallest) / double(total)}};
    if (best_count < 2) {  // this lung stays whole
      parts.push_back({0, side, Vec3::Zero(), total});
      const auto id = std::uint8_t(parts.size());
      for (std::size_t n = 0; n < seeds.data.size(); ++n)
        if (lungs.data[n] == side) seeds.data[n] = id;
      continue;
    }
    ++sides_split;
    for (std::uint32_t l = 0; l < std::uint32_t(best_count); ++l) {
      parts.push_back({l, side, Vec3::Zero(), best.sizes[l]});
      const auto id = std::uint8_t(parts.size());
      for (const auto& run : best.runs)
        if (run.label == l) std::fill_n(seeds.data.begin() + run.row * nx + run.i0, run.i1 - run.i0, id);
    }
  }
  if (sides_split == 0) {
    log["lobes"] = {{"found", false}, {"per_side", per_side}, {"reason", "the fissures do not divide either lung"}};
    return false;
  }
  // Seeded watershed: grow into the lung in order of decreasing distance to the fissures.
  const float step = 0.25f;
  float dmax = 0;
  for (std::size_t n = 0; n < d_fissure.data.size(); ++n)
    if (lungs.data[n] && std::isfinite(d_fissure.data[n])) dmax = std::max(dmax, d_fissure.data[n]);
  std::vector<std::vector<std::uint32_t>> buckets(std::size_t(dmax / step) + 2);
  auto bucket_of = [&](std::size_t n) {
    const float d = std::isfinite(d_fissure.data[n]) ? d_fissure.data[n] : dmax;
    return std::size_t(d / step);
  };
  Mask lobes = seeds.clone();
  for (std::size_t n = 0; n < lobes.data.size(); ++n)
    if (lobes.data[n]) buckets[bucket_of(n)].push_back(std::uint32_t(n));
  for (std::size_t b = buckets.size(); b-- > 0;) {
    while (!buckets[b].empty()) {
      const std::uint32_t n = buckets[b].back();
      buckets[b].pop_back();
      g.for_each_face_neighbour(n, [&](std::size_t m) {
        // Stay in the seed's own lung.
        if (lobes.data[m] || lungs.data[m] != parts[lobes.data[n] - 1u].side) return;
        lobes.data[m] = lobes.data[n];
        buckets[std::min(b, bucket_of(m))].push_back(std::uint32_t(m));
      });
    }
  }
  // Centroids of the parts.
  std::vector<Vec3> sum(parts.size(), Vec3::Zero());
  std::vector<double> count(parts.size(), 0);
  for (std::int64_t k = 0; k < nz; k += 2)
    for (std::int64_t j = 0; j < ny; j += 2)
      for (std::int64_t i = 0; i < nx; i += 2)
        if (const auto v = lobes(i, j, k)) sum[v - 1u] += g.to_world(i, j, k), count[v - 1u] += 1;
  for (std::size_t p = 0; p < parts.size(); ++p) parts[p].centroid = sum[p] / std::max(1.0, count[p]);
  // Names: the right lung's upper lobe is highest, its middle lobe the more anterior (smaller
  // LPS y) of the other two; two right parts are a lobe and a pair, the middle lobe with the
  // part that holds the lung's front low corner; the left upper lobe is the higher of two.
  std::vector<std::pair<int, std::string>> label_of(parts.size());
  auto order_side = [&](std::uint8_t side) {
    std::vector<std::size_t> idx;
    for (std::size_t p = 0; p < parts.size(); ++p)
      if (parts[p].side == side) idx.push_back(p);
    std::sort(idx.begin(), idx.end(),
              [&](std::size_t a, std::size_t b) { return parts[a].centroid.z() > parts[b].centroid.z(); });
    return idx;
  };
  std::vector<std::string> out_names;
  auto assign = [&](std::size_t p, const std::string& name) {
    out_names.push_back(name);
    label_of[p] = {int(out_names.size()), name};
  };
  const auto r = order_side(1), l = order_side(2);
  if (r.size() == 3) {
    assign(r[0], "RUL");
    const bool first_anterior = parts[r[1]].centroid.y() < parts[r[2]].centroid.y();
    assign(first_anterior ? r[1] : r[2], "RML");
    assign(first_anterior ? r[2] : r[1], "RLL");
  } else if (r.size() == 2) {
    // One of the right lung's fissures not closed: the middle lobe went with the upper lobe (the
    // horizontal fissure open) or with the lower one (the oblique fissure open below the
    // horizontal). It fills the lung's front low corner.
    const bool with_upper = holds_front_low_corner(lobes, std::uint8_t(r[0] + 1), std::uint8_t(r[1] + 1));
    assign(r[0], with_upper ? "RUL+RML" : "RUL");
    assign(r[1], with_upper ? "RLL" : "RML+RLL");
  } else {
    for (std::size_t q = 0; q < r.size(); ++q)
      assign(r[q], r.size() == 1 ? "right lung" : "right lobe " + std::to_string(q + 1));
  }
  if (l.size() == 2) {
    assign(l[0], "LUL");
    assign(l[1], "LLL");
  } else {
    for (std::size_t q = 0; q < l.size(); ++q)
      assign(l[q], l.size() == 1 ? "left lung" : "left lobe " + std::to_string(q + 1));
  }
  // Renumber the parts by their names' order.
  for (auto& v : lobes.data)
    if (v) v = std::uint8_t(label_of[v - 1u].first);
  lungs = std::move(lobes);
  names = out_names;
  json sizes = json::object();
  for (std::size_t q = 0; q < names.size(); ++q) {
    std::uint64_t c = 0;
    for (auto v : lungs.data) c += v == q + 1;
    sizes[names[q]] = double(c) * g.voxel_volume_mm3() / 1e6;
  }
  log["lobes"] = {{"found", true}, {"volumes_litres", sizes}, {"per_side", per_side}};
  return true;
}

}  // namespace detail

// Long because each imported mask is read, checked against the first one's grid and recorded in
// order, with the error naming its key; one block per mask.
Result import_masks(const ImportPaths& paths, const Settings& s, const std::filesystem::path& qc_dir) {
  Result r;
  Progress progress("importing masks");
  r.airways = with_context("reading the airway mask '" + paths.airways.string() + "'",
                           [&] { return io::read_mask(paths.airways); });
  const Grid g = r.airways.grid;
  r.report["grid"] = g.describe();
  r.report["reference"] = paths.airways.string();
  auto on_grid = [&](const std::filesystem::path& p, const std::string& what) {
    return with_context("reading the " + what + " mask '" + p.string() + "'",
                        [&] { return io::read_mask_on_grid(p, g); });
  };
  for (auto& v : r.airways.data) v = v ? 1 : 0;
  const std::uint64_t airway_voxels = count_nonzero(r.airways);
  if (airway_voxels == 0) throw_input("the airway mask '" + paths.airways.string() + "' is empty");
  keep_largest_component(r.airways, Connectivity::full26);
  r.report["airways"] = {{"voxels", airway_voxels},
                         {"dropped_voxels_outside_the_largest_tree", airway_voxels - count_nonzero(r.airways)}};

  Mask lung = on_grid(paths.lung, "lung");
  for (auto& v : lung.data) v = v ? 1 : 0;
  if (count_nonzero(lung) == 0) throw_input("the lung mask '" + paths.lung.string() + "' is empty");
  std::string how;
  r.lungs = detail::label_left_right(lung, how);
  lung = Mask();
  const bool two = std::find(r.lungs.data.begin(), r.lungs.data.end(), 2) != r.lungs.data.end();
  r.lung_labels = two ? std::vector<std::string>{"right lung", "left lung"} : std::vector<std::string>{"lung"};
  r.planning_regions = "lungs";
  r.report["lungs"] = {{"how", how}};
  if (paths.lobes) {
    Mask lobes = on_grid(*paths.lobes, "lobe");
    std::uint8_t top = 0;
    for (std::size_t n = 0; n < lobes.data.size(); ++n) {
      if (!r.lungs.data[n]) lobes.data[n] = 0;
      top = std::max(top, lobes.data[n]);
    }
    r.lungs = std::move(lobes);
    r.lung_labels.clear();
    const char* names[] = {"RUL", "RML", "RLL", "LUL", "LLL"};
    for (int l = 1; l <= top; ++l) r.lung_labels.push_back(top == 5 ? names[l - 1] : "lobe " + std::to_string(l));
    r.planning_regions = "lobes";
    r.report["planning_regions"] = "lobes, from the lobe volume " + paths.lobes->string();
  }
  if (paths.fissures) {
    r.fissures = on_grid(*paths.fissures, "fissure");
    for (auto& v : r.fissures.data) v = v ? 1 : 0;
    if (!paths.lobes && detail::lobes_from_fissures(r.lungs, r.fissures, r.lung_labels, r.report)) {
      r.planning_regions = "lobes";
      r.report["planning_regions"] = "lobes, the lungs' parts between the fissures of " + paths.fissures->string();
    }
  }
  if (r.planning_regions == "lungs") r.report["planning_regions"] = "left and right lung (no lobes or fissures given)";
  if (paths.vessels) {
    r.vessels = on_grid(*paths.vessels, "vessel");
    for (auto& v : r.vessels.data) v = v ? 1 : 0;
  } else {
    r.vessels = Mask(g, 0);
  }
  // No CT to find small vessels in: the risk falls from 1 at a vessel to 0 at the falloff distance.
  {
    const FloatVolume d = distance_transform(r.vessels);
    r.risk = FloatVolume(g, 0.0f);
    const double falloff = s.import_risk_falloff_mm;
    for (std::size_t n = 0; n < d.data.size(); ++n)
      if (r.lungs.data[n]) r.risk.data[n] = float(std::clamp(1.0 - double(d.data[n]) / falloff, 0.0, 1.0));
    r.report["risk"] = {{"source", "proximity to the vessel mask (imported masks carry no small-vessel image)"},
                        {"falloff_mm", falloff}};
  }
  if (paths.nodules) {
    Mask nod = on_grid(*paths.nodules, "nodule");
    for (auto& v : nod.data) v = v ? 1 : 0;
    const Components cc = connected_components(nod, Connectivity::full26);
    const std::int64_t ny = g.size[1];
    for (std::uint32_t l = 0; l < cc.count(); ++l) {
      Vec3 c = Vec3::Zero();
      double n = 0;
      for (const auto& run : cc.runs)
        if (run.label == l)
          for (std::int32_t i = run.i0; i < run.i1; ++i) c += g.to_world(i, run.row % ny, run.row / ny), n += 1;
      r.targets.push_back({"nodule" + std::to_string(l + 1), c / n});
    }
    r.report["nodules"] = cc.count();
    r.nodules = std::move(nod);
  }
  if (!qc_dir.empty() && s.qc_images) {
    std::vector<std::pair<std::string, Vec3>> centres;
    for (const auto& t : r.targets) centres.push_back(t);
    if (centres.empty()) {
      const Box b = bounding_box(r.airways);
      centres.push_back({"airways", g.to_world(Vec3(0.5 * double(b.lo[0] + b.hi[0]), 0.5 * double(b.lo[1] + b.hi[1]),
                                                    0.5 * double(b.lo[2] + b.hi[2])))});
    }
    r.report["qc_images"] = write_qc(qc_dir, nullptr, r, centres);
  }
  return r;
}

CheckMasks read_truth(const std::filesystem::path& dir, const Settings& settings) {
  namespace stdfs = std::filesystem;
  const auto file = [&](const char* name) { return dir / (std::string(name) + ".nii.gz"); };
  if (!stdfs::is_regular_file(file("bronchialTree")) || !stdfs::is_regular_file(file("pleuralBoundary")))
    throw_usage("--truth '" + dir.string() +
                "': no bronchialTree.nii.gz and pleuralBoundary.nii.gz there (the Med-MPD layout: those two, and "
                "vessels, fissures, nodule, lobes .nii.gz when there are)");
  ImportPaths p;
  p.airways = file("bronchialTree");
  p.lung = file("pleuralBoundary");
  const auto optional = [&](const char* name) {
    return stdfs::is_regular_file(file(name)) ? std::optional<stdfs::path>(file(name)) : std::nullopt;
  };
  p.vessels = optional("vessels");
  p.fissures = optional("fissures");
  p.nodules = optional("nodule");
  p.lobes = optional("lobes");
  Settings quiet = settings;
  quiet.qc_images = false;
  Result r = import_masks(p, quiet, {});
  Mask obstacles = obstacle_volume(r);
  const Mask every = io::read_mask_on_grid(p.airways, r.airways.grid);
  for (std::size_t n = 0; n < every.data.size(); ++n)
    if (every.data[n]) r.airways.data[n] = 1, obstacles.data[n] = obstacle::airway;
  return {std::move(r.lungs),   std::move(r.airways),     std::move(r.vessels),
          std::move(obstacles), std::move(r.lung_labels), dir.string()};
}

}  // namespace lungplan::segmentation
