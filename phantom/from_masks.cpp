#include "phantom/from_masks.hpp"

#include <algorithm>
#include <cmath>
#include <numeric>

#include "core/edt.hpp"
#include "core/error.hpp"
#include "core/filters.hpp"
#include "core/morphology.hpp"
#include "core/parallel.hpp"
#include "core/progress.hpp"
#include "core/version.hpp"
#include "phantom/anatomy.hpp"
#include "phantom/noise.hpp"
#include "segmentation/segment.hpp"
#include "skeleton/thinning.hpp"
#include "skeleton/tree_builder.hpp"

namespace lungplan::phantom {

namespace stdfs = std::filesystem;

namespace {

// HU of each tissue. A fissure is a sheet of about 0.3 mm drawn by the experts some two voxels
// thick: its voxels carry the share of tissue that sheet would give them.
constexpr float kHuAir = -1000, kHuSkin = 30, kHuFat = -100, kHuMuscle = 45, kHuParenchyma = -850, kHuFissure = -620,
                kHuWall = 30, kHuBlood = 40, kHuNodule = 30;
// Where the two lungs' masks touch (the anterior and posterior junction lines), the four layers
// of pleura between them, about 0.8 mm of tissue over the two voxels either side of the contact
// (after the point spread the line stays above -400 HU, as a visible junction line does).
constexpr float kHuJunction = -100;
constexpr double kPadMm = 30;         // the masks end at the lungs: room for the chest wall
constexpr double kBodyMarginMm = 22;  // chest wall and mediastinum beyond the lungs and airways
constexpr double kSkinMm = 2, kFatMm = 9;
constexpr double kMaxWallMm = 2.0;
// Emphysema-like patches (Settings::emphysema): where a smooth field of this feature size lies in its
// top share over the parenchyma, the lung is at kHuEmphysema, blended in over kEmphysemaEdge of the
// field (about a millimetre at the patch's rim).
constexpr double kEmphysemaMm = 8.0, kEmphysemaEdge = 0.04;
constexpr float kHuEmphysema = -950;

struct Masks {
  Mask lungs, airways, vessels, fissures, nodules;  // lungs: 1..5 = RUL..LLL
  std::vector<std::pair<std::string, Vec3>> targets;
};

// The truth's regions: the lungs' parts between the expert fissures, as the importer names them
// (the five lobes, or where a right fissure does not close a lobe and a pair, "RUL" and "RML+RLL"
// or "RUL+RML" and "RLL"), numbered 1..5 = RUL..LLL by their first lobe. Returns value -> name.
json name_regions(segmentation::Result& r, const std::string& fissures) {
  static const char* kNames[] = {"RUL", "RML", "RLL", "LUL", "LLL"};
  std::vector<std::uint8_t> to_value(r.lung_labels.size() + 1, 0);
  json names = json::object();
  for (std::size_t q = 0; q < r.lung_labels.size(); ++q)
    for (std::uint8_t l = 1; l <= 5; ++l)
      if (r.lung_labels[q].substr(0, 3) == kNames[l - 1] && !names.contains(std::to_string(l))) {
        to_value[q + 1] = l;
        names[std::to_string(l)] = r.lung_labels[q];
      }
  if (names.size() != r.lung_labels.size() || r.lung_labels.size() < 4)
    throw_input("--from-masks: the fissures of '" + fissures +
                "' do not divide the lungs into lobes (found: " + json(r.lung_labels).dump() + ")");
  for (auto& v : r.lungs.data) v = to_value[v];
  return names;
}

// Reads the Med-MPD layout through the import stage's reader, which checks the grids and finds the
// lungs' parts between the fissures.
Masks read_masks(const stdfs::path& dir, json& report) {
  segmentation::ImportPaths paths;
  paths.airways = dir / "bronchialTree.nii.gz";
  paths.lung = dir / "pleuralBoundary.nii.gz";
  paths.fissures = dir / "fissures.nii.gz";
  paths.vessels = dir / "vessels.nii.gz";
  if (stdfs::exists(dir / "nodule.nii.gz")) paths.nodules = dir / "nodule.nii.gz";
  for (const auto& p : {paths.airways, paths.lung, *paths.fissures, *paths.vessels})
    if (!stdfs::exists(p)) throw_input("--from-masks: '" + p.string() + "' is missing (the Med-MPD layout needs it)");
  segmentation::Settings s;
  s.qc_images = false;
  segmentation::Result r = segmentation::import_masks(paths, s, {});
  report["lobes"] = name_regions(r, paths.fissures->string());
  report["import"] = r.report;
  return {std::move(r.lungs),
          std::move(r.airways),
          std::move(r.vessels),
          std::move(r.fissures),
          r.nodules.empty() ? Mask(r.airways.grid, 0) : std::move(r.nodules),
          std::move(r.targets)};
}

Mask widened(const Mask& m, const Grid& big, std::int64_t pad_i, std::int64_t pad_j) {
  Mask out(big, 0);
  paste(out, m, Box{{pad_i, pad_j, 0}, {pad_i + m.grid.size[0] - 1, pad_j + m.grid.size[1] - 1, m.grid.size[2] - 1}});
  return out;
}

void widen(Masks& m) {
  const Grid& g = m.lungs.grid;
  const auto pad_i = std::int64_t(std::ceil(kPadMm / g.spacing.x())),
             pad_j = std::int64_t(std::ceil(kPadMm / g.spacing.y()));
  Grid big = g;
  big.size[0] += 2 * pad_i;
  big.size[1] += 2 * pad_j;
  big.origin = g.to_world(Vec3(-double(pad_i), -double(pad_j), 0));
  for (Mask* v : {&m.lungs, &m.airways, &m.vessels, &m.fissures, &m.nodules}) *v = widened(*v, big, pad_i, pad_j);
}

// The body: within the margin of the lungs and airways, with every slice's enclosed gaps (the
// mediastinum) filled.
Mask body_of(const Masks& m) {
  Mask any(m.lungs.grid, 0);
  for (std::size_t n = 0; n < any.data.size(); ++n) any.data[n] = (m.lungs.data[n] || m.airways.data[n]) ? 1 : 0;
  const FloatVolume d2 = squared_distance_transform(any);
  for (std::size_t n = 0; n < any.data.size(); ++n)
    any.data[n] = d2.data[n] <= float(kBodyMarginMm * kBodyMarginMm) ? 1 : 0;
  fill_holes_2d(any);
  return any;
}

// Tissue HU and truth label of one voxel, before the airway walls are drawn.
std::pair<float, std::uint8_t> tissue(const Masks& m, const Mask& body, float depth, std::size_t n, const Vec3& p,
                                      const Settings& s) {
  const auto seed = std::uint64_t(s.seed);
  if (m.airways.data[n]) return {kHuAir, kAirwayLumen};
  if (m.nodules.data[n]) return {kHuNodule, kNodule};
  const std::uint8_t lobe = m.lungs.data[n];
  if (m.vessels.data[n]) return {kHuBlood, lobe ? kLargeVessel : kHeartVessels};
  if (lobe) {
    if (m.fissures.data[n]) return {kHuFissure, kFissure};
    double h = kHuParenchyma + 18.0 * texture(p, seed, 5.0) + 8.0 * texture(p, seed + 7, 2.0);
    if (s.texture_hu > 0) h += 2.0 * s.texture_hu * texture(p, seed + 13, s.texture_mm);  // texture()'s SD is 0.5
    return {float(h), std::uint8_t(kParenchymaRUL + lobe - 1)};
  }
  if (!body.data[n]) return {kHuAir, kAir};
  if (depth < kSkinMm) return {kHuSkin, kSoftTissue};
  if (depth < kFatMm) return {kHuFat, kFat};
  return {kHuMuscle, kSoftTissue};
}

void draw_tissues(const Masks& m, const Mask& body, const Settings& s, std::vector<float>& hu, Mask& labels) {
  const Grid& g = m.lungs.grid;
  const FloatVolume depth = distance_transform(body, Feature::zero);
  Progress progress("tissues", std::uint64_t(g.size[2]));
  parallel_for(0, g.size[2], [&](std::int64_t kb, std::int64_t ke) {
    for (std::int64_t k = kb; k < ke; ++k) {
      for (std::int64_t j = 0; j < g.size[1]; ++j)
        for (std::int64_t i = 0; i < g.size[0]; ++i) {
          const std::size_t n = g.linear(i, j, k);
          const auto [h, label] = tissue(m, body, depth.data[n], n, g.to_world(i, j, k), s);
          hu[n] = h;
          labels.data[n] = label;
        }
      progress.advance();
    }
  });
}

bool parenchyma(std::uint8_t label) { return label >= kParenchymaRUL && label < kParenchymaRUL + 5; }

// Emphysema-like patches over `share` of the parenchyma: the smooth field's threshold is its
// quantile over a sample of the parenchyma's voxels. Returns the share drawn.
double draw_emphysema(const Mask& labels, double share, std::uint64_t seed, std::vector<float>& hu) {
  const Grid& g = labels.grid;
  const auto field = [&](std::size_t n) {
    const Index3 q = g.unlinear(n);
    return texture(g.to_world(q[0], q[1], q[2]), seed + 29, kEmphysemaMm);
  };
  std::vector<double> sample;
  for (std::size_t n = 0; n < labels.data.size(); n += 37)
    if (parenchyma(labels.data[n])) sample.push_back(field(n));
  if (sample.empty()) return 0;
  std::sort(sample.begin(), sample.end());
  const double t = sample[std::min(sample.size() - 1, std::size_t(double(sample.size()) * (1.0 - share)))];
  std::vector<std::uint64_t> in(std::size_t(g.size[2]), 0), all(std::size_t(g.size[2]), 0);
  Progress progress("emphysema", std::uint64_t(g.size[2]));
  parallel_for(0, g.size[2], [&](std::int64_t kb, std::int64_t ke) {
    for (std::int64_t k = kb; k < ke; ++k) {
      for (std::int64_t j = 0; j < g.size[1]; ++j)
        for (std::int64_t i = 0; i < g.size[0]; ++i) {
          const std::size_t n = g.linear(i, j, k);
          if (!parenchyma(labels.data[n])) continue;
          ++all[std::size_t(k)];
          const double w = std::clamp((field(n) - t) / kEmphysemaEdge + 0.5, 0.0, 1.0);
          if (w <= 0) continue;
          hu[n] += float(w) * (kHuEmphysema - hu[n]);
          in[std::size_t(k)] += w >= 0.5;
        }
      progress.advance();
    }
  });
  const double total = double(std::accumulate(all.begin(), all.end(), std::uint64_t(0)));
  return total > 0 ? double(std::accumulate(in.begin(), in.end(), std::uint64_t(0))) / total : 0.0;
}

// Thick slices: each voxel the average of the `thickness` (mm) of voxels around it along z, the
// stack's ends repeated.
void thicken_slices(std::vector<float>& hu, const Grid& g, double thickness) {
  const auto half = std::int64_t(std::lround(0.5 * (thickness / g.spacing.z() - 1.0)));
  if (half < 1) return;
  Progress progress("thick slices");
  const std::int64_t nz = g.size[2];
  parallel_for(0, g.size[1], [&](std::int64_t jb, std::int64_t je) {
    std::vector<float> column(static_cast<std::size_t>(nz));
    for (std::int64_t j = jb; j < je; ++j)
      for (std::int64_t i = 0; i < g.size[0]; ++i) {
        for (std::int64_t k = 0; k < nz; ++k) column[std::size_t(k)] = hu[g.linear(i, j, k)];
        for (std::int64_t k = 0; k < nz; ++k) {
          double sum = 0;
          for (std::int64_t d = -half; d <= half; ++d)
            sum += column[std::size_t(std::clamp(k + d, std::int64_t(0), nz - 1))];
          hu[g.linear(i, j, k)] = float(sum / double(2 * half + 1));
        }
      }
  });
}

// The junction lines: lung voxels whose face neighbour lies in the other lung. Returns their count.
std::uint64_t draw_junctions(const Mask& lobes, const Mask& labels, std::vector<float>& hu) {
  const Grid& g = lobes.grid;
  const auto side = [](std::uint8_t lobe) { return lobe == 0 ? 0 : lobe <= 3 ? 1 : 2; };  // 1..3 right, 4..5 left
  std::vector<std::size_t> line;
  for (std::size_t n = 0; n < lobes.data.size(); ++n) {
    const int s = side(lobes.data[n]);
    if (s == 0) continue;
    bool touches = false;
    g.for_each_face_neighbour(n, [&](std::size_t m) { touches |= side(lobes.data[m]) == 3 - s; });
    if (touches) line.push_back(n);
  }
  // Parenchyma only: an airway, vessel or fissure there keeps its own.
  std::uint64_t drawn = 0;
  for (const std::size_t n : line)
    if (parenchyma(labels.data[n])) hu[n] = kHuJunction, ++drawn;
  return drawn;
}

// The airway walls: every voxel near the lumen takes the share of it that a wall of the nearest
// centreline point's thickness covers (the wall runs from the lumen's voxel faces outward).
// Returns the number of voxels drawn.
std::uint64_t draw_walls(const Mask& lumen, const Tree& tree, std::vector<float>& hu, Mask& labels) {
  const Grid& g = lumen.grid;
  const double h = g.spacing.minCoeff(), reach = kMaxWallMm + h;
  const Box box = bounding_box(lumen).grown(std::int64_t(std::ceil(reach / h)) + 1, g);
  const Mask part = crop(lumen, box);
  const FloatVolume d = distance_transform(part);
  // For each voxel of the band, the nearest centreline point's radius.
  FloatVolume nearest(part.grid, INFINITY), radius(part.grid, 0.0f);
  for (const auto& e : tree.edges)
    for (std::size_t q = 0; q < e.centreline.size(); ++q) {
      const double r = e.radius_profile.size() == e.centreline.size() ? e.radius_profile[q] : e.radius_mm;
      const Vec3 c = part.grid.to_index(e.centreline[q]);
      const Vec3 span = (Vec3::Constant(r + reach).array() / part.grid.spacing.array()).matrix();
      for (auto k = std::max<std::int64_t>(0, std::int64_t(c.z() - span.z()));
           k <= std::min<std::int64_t>(part.grid.size[2] - 1, std::int64_t(c.z() + span.z()) + 1); ++k)
        for (auto j = std::max<std::int64_t>(0, std::int64_t(c.y() - span.y()));
             j <= std::min<std::int64_t>(part.grid.size[1] - 1, std::int64_t(c.y() + span.y()) + 1); ++j)
          for (auto i = std::max<std::int64_t>(0, std::int64_t(c.x() - span.x()));
               i <= std::min<std::int64_t>(part.grid.size[0] - 1, std::int64_t(c.x() + span.x()) + 1); ++i) {
            const std::size_t n = part.grid.linear(i, j, k);
            if (d.data[n] <= 0 || d.data[n] > reach) continue;
            const auto dist = float((part.grid.to_world(i, j, k) - e.centreline[q]).norm());
            if (dist < nearest.data[n]) nearest.data[n] = dist, radius.data[n] = float(r);
          }
    }
  std::uint64_t drawn = 0;
  for (std::int64_t k = 0; k < part.grid.size[2]; ++k)
    for (std::int64_t j = 0; j < part.grid.size[1]; ++j)
      for (std::int64_t i = 0; i < part.grid.size[0]; ++i) {
        const std::size_t n = part.grid.linear(i, j, k);
        if (d.data[n] <= 0 || d.data[n] > reach || !std::isfinite(nearest.data[n])) continue;
        // The voxel spans [d - h/2, d + h/2] along the normal; the wall [h/2, h/2 + t].
        const double t = airway_wall_mm(radius.data[n]), lo = d.data[n] - 0.5 * h;
        const double cover = std::clamp((std::min(lo + h, 0.5 * h + t) - std::max(lo, 0.5 * h)) / h, 0.0, 1.0);
        if (cover <= 0) continue;
        const std::size_t m = g.linear(i + box.lo[0], j + box.lo[1], k + box.lo[2]);
        if (labels.data[m] == kAir || labels.data[m] == kAirwayLumen) continue;
        hu[m] += float(cover) * (kHuWall - hu[m]);
        if (cover >= 0.5 && labels.data[m] != kNodule) labels.data[m] = kAirwayWall;
        ++drawn;
      }
  return drawn;
}

// The scanner: point spread (and thick slices), then noise of standard deviation sigma whose grain
// is the reconstruction kernel's.
CtVolume scan(std::vector<float>& hu, const Grid& g, const Settings& s, json& report) {
  Progress progress("scanner blur and noise");
  gaussian_blur(hu, g, s.blur_mm);
  if (s.slice_thickness_mm > 0) thicken_slices(hu, g, s.slice_thickness_mm);
  std::vector<float> noise(hu.size());
  const auto seed = std::uint64_t(s.seed);
  parallel_for(
      0, std::int64_t(noise.size()),
      [&](std::int64_t b, std::int64_t e) {
        for (std::int64_t n = b; n < e; ++n)
          noise[std::size_t(n)] = float(hash_normal((seed << 40) ^ std::uint64_t(n)));
      },
      1 << 16);
  if (s.noise_grain_mm > 0) gaussian_blur(noise, g, s.noise_grain_mm);
  double sum2 = 0;
  for (float v : noise) sum2 += double(v) * double(v);
  const double gain = s.noise_hu / std::sqrt(std::max(sum2 / double(noise.size()), 1e-12));
  CtVolume ct(g, 0);
  for (std::size_t n = 0; n < hu.size(); ++n)
    ct.data[n] = std::int16_t(std::clamp(std::lround(double(hu[n]) + gain * double(noise[n])), -1024L, 3071L));
  report["scanner"] = {{"psf_sigma_mm", s.blur_mm},
                       {"noise_hu", s.noise_hu},
                       {"noise_grain_mm", s.noise_grain_mm},
                       {"slice_thickness_mm", s.slice_thickness_mm}};
  return ct;
}

}  // namespace

double airway_wall_mm(double lumen_radius_mm) { return std::min(kMaxWallMm, 0.15 + 0.18 * lumen_radius_mm); }

MasksPhantom render_from_masks(const stdfs::path& dir, const Settings& s) {
  MasksPhantom out;
  out.report["masks"] = dir.string();
  Masks m = read_masks(dir, out.report);
  {
    Progress progress("the expert lumen's centreline tree");
    json tree_report;
    out.airway_truth = skeleton::build_tree(skeleton::thin(m.airways, skeleton::ThinningMode::preserve), m.airways,
                                            skeleton::Settings{}, tree_report);
    out.airway_truth.extra["source"] =
        "lungplan-phantom --from-masks: the skeleton of " + (dir / "bronchialTree.nii.gz").string();
    out.airway_truth.extra["stats"] = skeleton::anatomical_generations(out.airway_truth);
  }
  widen(m);
  const Grid g = m.lungs.grid;  // a copy: the lungs move into the result below
  out.report["grid"] = g.describe();
  std::vector<float> hu(g.voxel_count());
  out.rendered.labels = Mask(g, kAir);
  {
    const Mask body = body_of(m);
    draw_tissues(m, body, s, hu, out.rendered.labels);
  }
  out.report["parenchyma"] = {{"texture_hu", s.texture_hu}, {"texture_mm", s.texture_mm}, {"emphysema", 0.0}};
  if (s.emphysema > 0)
    out.report["parenchyma"]["emphysema"] = draw_emphysema(out.rendered.labels, s.emphysema, std::uint64_t(s.seed), hu);
  out.report["junction_voxels"] = draw_junctions(m.lungs, out.rendered.labels, hu);
  const std::uint64_t walls = draw_walls(m.airways, out.airway_truth, hu, out.rendered.labels);
  out.report["airway_wall"] = {{"voxels", walls},
                               {"thickness_mm", "min(2, 0.15 + 0.18 r), r the nearest centreline point's radius"}};
  out.rendered.lobes = std::move(m.lungs);
  out.rendered.ct = scan(hu, g, s, out.report);
  const json& lobes = out.report["lobes"];
  for (const auto& [id, c] : m.targets)
    out.nodules.push_back({id, c, 0.0, lobes.value(std::to_string(out.rendered.lobes.at_world(c, 0)), "")});
  return out;
}

std::vector<std::string> write_masks_phantom(const stdfs::path& out, const MasksPhantom& p, const Provenance& origin) {
  const json names = {{"format", "lungplan.labels/1"},
                      {"labels", label_table()},
                      {"lobes", p.report.at("lobes")},
                      {"from_masks", p.report},
                      {"tool_version", kVersion}};
  return write_truth(out, {p.rendered, p.airway_truth, nullptr, p.nodules, names}, origin);
}

}  // namespace lungplan::phantom
