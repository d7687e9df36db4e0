// Lungs, large vessels and the vesselness risk map.
#include <algorithm>
#include <cmath>

#include "core/edt.hpp"
#include "core/error.hpp"
#include "core/filters.hpp"
#include "core/morphology.hpp"
#include "core/parallel.hpp"
#include "core/progress.hpp"
#include "segmentation/internal.hpp"

namespace lungplan::segmentation::detail {

namespace {

// Tuning constants of this file, each with its reason.

// The lungs (find_lungs, label_left_right, split_lungs).
constexpr std::uint32_t kMaxLungCandidates = 4;  // the largest low-density regions looked at
constexpr double kSecondLungRatio = 0.08;        // a second region at least this fraction of the largest is a lung
constexpr double kMaxSplitErosionMm = 20.0;      // lungs touching over more than this do not split
constexpr double kSplitPartFraction = 0.1;       // each part of a split at least this fraction of both

// Large vessels (find_large_vessels): bright, in the lung, away from the airway walls.
constexpr double kWallZoneMm = 1.1;                      // the zone around every lumen
constexpr double kWallLumenRadiiMm[] = {2.0, 3.5, 5.5};  // lumen radii whose wider walls are kept out
constexpr double kWallFraction = 0.25;                   // a wall about a quarter of its lumen radius
constexpr double kLesionCoreMm = 2.5;                    // a core this deep that is compact is a nodule, not a vessel
constexpr double kLesionElongation = 1.6;  // compact: extent at most this times its radius beyond the core
constexpr int kHessianFloorHu = -1024;     // HU below this (padding) read as air
constexpr double kMinHessianSigmaMm = 0.7;
constexpr double kSheetEigenvalue = -50.0;  // a fissure: one strongly negative eigenvalue ...
constexpr double kSheetRatio = 0.5;         // ... the middle one at most half of it
constexpr double kMinVesselMm3 = 20.0;      // smaller pieces are noise

// Vesselness (Frangi et al. 1998, bright tubes): alpha = beta = 0.5, c in HU of the
// scale-normalised Hessian.
constexpr double kFrangiAlpha = 0.5, kFrangiBeta = 0.5, kFrangiC = 40.0;

// Binary closing by a ball, through two distance transforms.
Mask close_ball(const Mask& m, double radius) {
  Mask d = dilate(m, radius);
  return erode(d, radius);
}

// Splits one component holding both lungs: erode until it falls into two large parts, then give
// every voxel to the part it is nearer along the mask.
bool split_lungs(const Mask& both, Mask& labels) {
  const FloatVolume depth = distance_transform(both, Feature::zero);
  const std::uint64_t total = count_nonzero(both);
  for (double r = 1.0; r <= kMaxSplitErosionMm; r += 1.0) {
    Mask core(both.grid, 0);
    for (std::size_t n = 0; n < core.data.size(); ++n) core.data[n] = depth.data[n] > r;
    const Components cc = connected_components(core, Connectivity::face6);
    if (cc.count() < 2 || double(cc.sizes[1]) < kSplitPartFraction * double(total)) continue;
    // Multi-source breadth-first growth of the two cores through the mask.
    labels = paint_components(both.grid, cc, [](std::uint32_t l) { return l < 2; });
    for (const auto& run : cc.runs)
      if (run.label == 1)
        std::fill_n(labels.data.begin() + run.row * both.grid.size[0] + run.i0, run.i1 - run.i0, std::uint8_t(2));
    std::vector<std::size_t> frontier;
    for (std::size_t n = 0; n < labels.data.size(); ++n)
      if (labels.data[n]) frontier.push_back(n);
    const Grid& g = both.grid;
    while (!frontier.empty()) {
      std::vector<std::size_t> next;
      for (const std::size_t n : frontier) {
        g.for_each_face_neighbour(n, [&](std::size_t m) {
          if (labels.data[m] || !both.data[m]) return;
          labels.data[m] = labels.data[n];
          next.push_back(m);
        });
      }
      frontier.swap(next);
    }
    return true;
  }
  return false;
}

double centroid_x(const Mask& labels, std::uint8_t l) {
  double sx = 0, n = 0;
  const Grid& g = labels.grid;
  for (std::int64_t k = 0; k < g.size[2]; k += 2)
    for (std::int64_t j = 0; j < g.size[1]; j += 2)
      for (std::int64_t i = 0; i < g.size[0]; i += 2)
        if (labels(i, j, k) == l) sx += g.to_world(i, j, k).x(), n += 1;
  return n > 0 ? sx / n : 0;
}

}  // namespace

Mask label_left_right(const Mask& lung, std::string& how) {
  const Grid& g = lung.grid;
  const Components cc = connected_components(lung, Connectivity::face6);
  Mask labels(g, 0);
  if (cc.count() >= 2 && double(cc.sizes[1]) > kSecondLungRatio * double(cc.sizes[0])) {
    for (const auto& run : cc.runs)
      if (run.label < 2)
        std::fill_n(labels.data.begin() + run.row * g.size[0] + run.i0, run.i1 - run.i0, std::uint8_t(run.label + 1));
    how = "two separate regions";
  } else if (cc.count() >= 1) {
    const Mask one = paint_components(g, cc, [](std::uint32_t l) { return l == 0; });
    if (split_lungs(one, labels)) {
      how = "one region, split where the lungs touch";
    } else {
      labels = one.clone();
      how = "one region that could not be split";
    }
  }
  // Label 1 = right lung (smaller LPS x), 2 = left.
  const bool two = std::find(labels.data.begin(), labels.data.end(), 2) != labels.data.end();
  if (two && centroid_x(labels, 1) > centroid_x(labels, 2))
    for (auto& v : labels.data) v = v == 1 ? 2 : v == 2 ? 1 : 0;
  return labels;
}

Mask find_lungs(const CtVolume& ct, const Mask& body, const Mask& airways, const Settings& s, json& log, Mask* core) {
  const Grid& g = ct.grid;
  Progress progress("lungs");
  Mask low(g, 0);
  for (std::size_t n = 0; n < low.data.size(); ++n)
    low.data[n] = body.data[n] && !airways.data[n] && ct.data[n] < s.lung_threshold_hu;
  const Components cc = connected_components(low, Connectivity::face6);
  const double min_voxels = s.min_lung_volume_ml * 1000.0 / g.voxel_volume_mm3();
  std::vector<std::uint32_t> big;
  for (std::uint32_t l = 0; l < cc.count() && l < kMaxLungCandidates; ++l)
    if (double(cc.sizes[l]) >= min_voxels &&
        (big.empty() || double(cc.sizes[l]) > kSecondLungRatio * double(cc.sizes[0])))
      big.push_back(l);
  if (big.empty()) {
    log["lungs"] = {{"found", 0}};
    if (core) *core = Mask(g, 0);
    return Mask(g, 0);
  }
  std::string how;
  Mask labels = label_left_right(paint_components(g, cc,
                                                  [&](std::uint32_t l) {
                                                    return std::find(big.begin(), big.end(), l) != big.end() &&
                                                           (l == big[0] || (big.size() > 1 && l == big[1]));
                                                  }),
                                 how);
  low = Mask();
  const bool two = std::find(labels.data.begin(), labels.data.end(), 2) != labels.data.end();
  // Smooth each lung and take in its vessels and bronchi: closing, then filling holes.
  Mask out(g, 0);
  if (core) *core = Mask(g, 0);
  json volumes = json::array();
  for (std::uint8_t l = 1; l <= (two ? 2 : 1); ++l) {
    Mask one(g, 0);
    for (std::size_t n = 0; n < one.data.size(); ++n) one.data[n] = labels.data[n] == l;
    const Box box = bounding_box(one).grown(std::int64_t(std::ceil(s.lung_closing_mm / g.spacing.minCoeff())) + 2, g);
    Mask part = crop(one, box);
    one = Mask();
    // 3D holes only: in a single slice the diaphragm's dome looks like a hole in the lung.
    fill_holes(part);
    if (s.lung_closing_mm > 0) {
      part = close_ball(part, s.lung_closing_mm);
      fill_holes(part);
    }
    std::uint64_t count = 0;
    for (std::int64_t k = 0; k < part.grid.size[2]; ++k)
      for (std::int64_t j = 0; j < part.grid.size[1]; ++j)
        for (std::int64_t i = 0; i < part.grid.size[0]; ++i) {
          std::uint8_t& dst = out(box.lo[0] + i, box.lo[1] + j, box.lo[2] + k);
          if (part(i, j, k) && !dst && body(box.lo[0] + i, box.lo[1] + j, box.lo[2] + k)) {
            dst = l, ++count;
            if (core) (*core)(box.lo[0] + i, box.lo[1] + j, box.lo[2] + k) = l;
          }
        }
    volumes.push_back(double(count) * g.voxel_volume_mm3() / 1e6);
  }
  // Intrapulmonary bronchi were holes and are lung now; the trachea and main bronchi, outside
  // the lungs' hull, stay out.
  log["lungs"] = {{"found", two ? 2 : 1}, {"how", how}, {"volumes_litres", volumes}};
  return out;
}

Mask airway_wall_zone(const Mask& air) {
  // Airway walls are bright too: a zone around the lumen whose width grows with the airway (walls
  // are about a fifth of the lumen radius thick, plus partial volume).
  Mask zone = dilate(air, kWallZoneMm);
  const FloatVolume depth = distance_transform(air, Feature::zero);
  for (const double r : kWallLumenRadiiMm) {
    Mask thick(air.grid, 0);
    for (std::size_t n = 0; n < thick.data.size(); ++n) thick.data[n] = depth.data[n] >= r;
    if (count_nonzero(thick) == 0) break;
    const Mask part = dilate(thick, r + kWallFraction * r + 1.0);
    for (std::size_t n = 0; n < zone.data.size(); ++n) zone.data[n] |= part.data[n];
  }
  return zone;
}

namespace {

// Round lesions among the bright voxels `vessel` (`depth`: their distance to the outside): where a
// ball of 2.5 mm fits, a compact core (no longer than it is wide) is a nodule, not a vessel.
Mask round_lesions(const Mask& vessel, const FloatVolume& depth) {
  const Grid& cg = vessel.grid;
  Mask lesion(cg, 0);
  const double r_blob = kLesionCoreMm;
  Mask cores(cg, 0);
  for (std::size_t n = 0; n < cores.data.size(); ++n) cores.data[n] = depth.data[n] >= r_blob;
  const Components cc = connected_components(cores, Connectivity::full26);
  struct Core {
    Vec3 sum = Vec3::Zero();
    double count = 0, depth = 0, extent = 0;
  };
  std::vector<Core> core(cc.count());
  const std::int64_t cny = cg.size[1];
  for (const auto& run : cc.runs)
    for (std::int32_t i = run.i0; i < run.i1; ++i) {
      Core& c = core[run.label];
      c.sum += cg.to_world(i, run.row % cny, run.row / cny);
      c.count += 1;
      c.depth = std::max(c.depth, double(depth.data[std::size_t(run.row * cg.size[0] + i)]));
    }
  for (const auto& run : cc.runs)
    for (std::int32_t i = run.i0; i < run.i1; ++i) {
      Core& c = core[run.label];
      c.extent = std::max(c.extent, (cg.to_world(i, run.row % cny, run.row / cny) - c.sum / c.count).norm());
    }
  const Mask blob_cores = paint_components(cg, cc, [&](std::uint32_t l) {
    return core[l].extent <= kLesionElongation * std::max(0.0, core[l].depth - r_blob) + 2.0 * cg.spacing.maxCoeff();
  });
  // The lesion: the vessel voxels within its radius of a compact core.
  const FloatVolume to_core = distance_transform(blob_cores, Feature::nonzero);
  for (std::size_t n = 0; n < lesion.data.size(); ++n)
    lesion.data[n] = vessel.data[n] && to_core.data[n] <= r_blob + 1.0;
  return lesion;
}

}  // namespace

// Long because its steps (airway-wall zone, lesions, the ball opening, sheets) share the candidate
// mask and the Hessian over the lung; they are marked below.
Mask find_large_vessels(const CtVolume& ct, const Mask& lung_core, const Mask& airways, const Settings& s, json& log,
                        Mask* lesions) {
  const Grid& g = ct.grid;
  Progress progress("large vessels");
  if (lesions) *lesions = Mask(g, 0);
  const Box box = bounding_box(lung_core).grown(2, g);
  if (box.empty()) return Mask(g, 0);
  const Grid cg = crop_grid(g, box);
  Mask zone = airway_wall_zone(crop(airways, box));
  Mask vessel(cg, 0);
  {
    const Mask lung_c = crop(lung_core, box);
    const CtVolume hu = crop(ct, box);
    for (std::size_t n = 0; n < vessel.data.size(); ++n)
      vessel.data[n] = lung_c.data[n] && !zone.data[n] && hu.data[n] > s.vessels_threshold_hu;
  }
  zone = Mask();
  const FloatVolume depth = distance_transform(vessel, Feature::zero);
  const Mask lesion = round_lesions(vessel, depth);
  // Opening by a ball of the large-vessel radius: what a ball that thick fits in.
  const double r = std::max(0.0, s.vessels_large_radius_mm - 0.5 * cg.spacing.minCoeff());
  Mask centre(cg, 0);
  for (std::size_t n = 0; n < centre.data.size(); ++n) centre.data[n] = depth.data[n] >= r && !lesion.data[n];
  // Fissures are bright too, and where they meet other structures a ball fits: drop centres
  // where the image is a sheet (one strongly negative Hessian eigenvalue, the other two small).
  std::size_t sheets = 0;
  {
    const double sigma = std::max(kMinHessianSigmaMm, r);
    const std::vector<float> img = hessian_image(ct, box, sigma);
    const std::int64_t nx = cg.size[0], ny = cg.size[1], nz = cg.size[2];
    const Vec3 sp = cg.spacing;
    for (std::size_t n = 0; n < centre.data.size(); ++n) {
      if (!centre.data[n]) continue;
      const Index3 p = cg.unlinear(n);
      if (p[0] < 1 || p[1] < 1 || p[2] < 1 || p[0] >= nx - 1 || p[1] >= ny - 1 || p[2] >= nz - 1) continue;
      auto at = [&](std::int64_t dx, std::int64_t dy, std::int64_t dz) {
        return double(img[std::size_t((p[0] + dx) + nx * ((p[1] + dy) + ny * (p[2] + dz)))]);
      };
      const double v0 = at(0, 0, 0), nrm = sigma * sigma;
      const auto l = symmetric_eigenvalues(
          nrm * (at(1, 0, 0) - 2 * v0 + at(-1, 0, 0)) / (sp[0] * sp[0]),
          nrm * (at(0, 1, 0) - 2 * v0 + at(0, -1, 0)) / (sp[1] * sp[1]),
          nrm * (at(0, 0, 1) - 2 * v0 + at(0, 0, -1)) / (sp[2] * sp[2]),
          nrm * (at(1, 1, 0) - at(1, -1, 0) - at(-1, 1, 0) + at(-1, -1, 0)) / (4 * sp[0] * sp[1]),
          nrm * (at(1, 0, 1) - at(1, 0, -1) - at(-1, 0, 1) + at(-1, 0, -1)) / (4 * sp[0] * sp[2]),
          nrm * (at(0, 1, 1) - at(0, 1, -1) - at(0, -1, 1) + at(0, -1, -1)) / (4 * sp[1] * sp[2]));
      if (l[2] < kSheetEigenvalue && std::abs(l[1]) < kSheetRatio * std::abs(l[2])) centre.data[n] = 0, ++sheets;
    }
  }
  const FloatVolume to_centre = squared_distance_transform(centre, Feature::nonzero);
  const float reach = float((r + 0.5 * cg.spacing.maxCoeff()) * (r + 0.5 * cg.spacing.maxCoeff()));
  Mask large(cg, 0);
  for (std::size_t n = 0; n < large.data.size(); ++n)
    large.data[n] = vessel.data[n] && !lesion.data[n] && to_centre.data[n] <= reach;
  // Specks are noise, not vessels.
  const Components cc = connected_components(large, Connectivity::full26);
  const double min_voxels = kMinVesselMm3 / g.voxel_volume_mm3();
  large = paint_components(cg, cc, [&](std::uint32_t l) { return double(cc.sizes[l]) >= min_voxels; });
  Mask out(g, 0);
  paste(out, large, box);
  if (lesions) paste(*lesions, lesion, box);
  log["vessels"] = {{"large_ml", double(count_nonzero(large)) * g.voxel_volume_mm3() / 1000.0},
                    {"all_ml", double(count_nonzero(vessel)) * g.voxel_volume_mm3() / 1000.0},
                    {"round_lesions_ml", double(count_nonzero(lesion)) * g.voxel_volume_mm3() / 1000.0},
                    {"sheet_voxels_dropped", sheets}};
  return out;
}

std::array<double, 3> symmetric_eigenvalues(double a, double b, double c, double d, double e, double f) {
  // Matrix [[a, d, e], [d, b, f], [e, f, c]]; trigonometric solution of the characteristic cubic.
  const double p1 = d * d + e * e + f * f;
  std::array<double, 3> ev;
  if (p1 < 1e-30) {
    ev = {a, b, c};
  } else {
    const double q = (a + b + c) / 3.0;
    const double p2 = (a - q) * (a - q) + (b - q) * (b - q) + (c - q) * (c - q) + 2.0 * p1;
    const double p = std::sqrt(p2 / 6.0);
    const double b11 = (a - q) / p, b22 = (b - q) / p, b33 = (c - q) / p, b12 = d / p, b13 = e / p, b23 = f / p;
    const double detb = b11 * (b22 * b33 - b23 * b23) - b12 * (b12 * b33 - b23 * b13) + b13 * (b12 * b23 - b22 * b13);
    const double rr = std::clamp(detb / 2.0, -1.0, 1.0);
    const double phi = std::acos(rr) / 3.0;
    const double e1 = q + 2.0 * p * std::cos(phi);
    const double e3 = q + 2.0 * p * std::cos(phi + 2.0 * M_PI / 3.0);
    ev = {e1, 3.0 * q - e1 - e3, e3};
  }
  std::sort(ev.begin(), ev.end(), [](double x, double y) { return std::abs(x) < std::abs(y); });
  return ev;
}

// Long because it is Frangi's filter as published, per scale and per voxel, the eigenvalues and the
// response in one loop.
std::array<double, 3> hessian_eigenvalues(const std::vector<float>& img, const Grid& g, const Index3& p, double norm) {
  const auto h = hessian_at(img, g, p, norm);
  return symmetric_eigenvalues(h[0], h[1], h[2], h[3], h[4], h[5]);
}

std::array<double, 6> hessian_at(const std::vector<float>& img, const Grid& g, const Index3& p, double norm) {
  const std::int64_t nx = g.size[0], ny = g.size[1], nz = g.size[2];
  const Vec3 sp = g.spacing;
  const std::int64_t i = std::clamp<std::int64_t>(p[0], 1, nx - 2), j = std::clamp<std::int64_t>(p[1], 1, ny - 2),
                     k = std::clamp<std::int64_t>(p[2], 1, nz - 2);
  auto at = [&](std::int64_t x, std::int64_t y, std::int64_t z) {
    return double(img[std::size_t(x + nx * (y + ny * z))]);
  };
  const double v0 = at(i, j, k);
  const double hxx = (at(i + 1, j, k) - 2 * v0 + at(i - 1, j, k)) / (sp[0] * sp[0]);
  const double hyy = (at(i, j + 1, k) - 2 * v0 + at(i, j - 1, k)) / (sp[1] * sp[1]);
  const double hzz = (at(i, j, k + 1) - 2 * v0 + at(i, j, k - 1)) / (sp[2] * sp[2]);
  const double hxy =
      (at(i + 1, j + 1, k) - at(i + 1, j - 1, k) - at(i - 1, j + 1, k) + at(i - 1, j - 1, k)) / (4 * sp[0] * sp[1]);
  const double hxz =
      (at(i + 1, j, k + 1) - at(i + 1, j, k - 1) - at(i - 1, j, k + 1) + at(i - 1, j, k - 1)) / (4 * sp[0] * sp[2]);
  const double hyz =
      (at(i, j + 1, k + 1) - at(i, j + 1, k - 1) - at(i, j - 1, k + 1) + at(i, j - 1, k - 1)) / (4 * sp[1] * sp[2]);
  return {norm * hxx, norm * hyy, norm * hzz, norm * hxy, norm * hxz, norm * hyz};
}

std::vector<float> hessian_image(const CtVolume& ct, const Box& box, double sigma_mm) {
  const Grid cg = crop_grid(ct.grid, box);
  std::vector<float> img(std::size_t(cg.voxel_count()));
  {
    const CtVolume hu = crop(ct, box);
    for (std::size_t n = 0; n < img.size(); ++n) img[n] = float(std::max<int>(hu.data[n], kHessianFloorHu));
  }
  gaussian_blur(img, cg, sigma_mm);
  return img;
}

FloatVolume vesselness(const CtVolume& ct, const Mask& lungs, const Settings& s, json& log) {
  const Grid& g = ct.grid;
  FloatVolume risk(g, 0.0f);
  const Box box = bounding_box(lungs).grown(2, g);
  if (box.empty()) return risk;
  const Grid cg = crop_grid(g, box);
  const Mask lung_c = crop(lungs, box);
  std::vector<std::size_t> inside;
  for (std::size_t n = 0; n < lung_c.data.size(); ++n)
    if (lung_c.data[n]) inside.push_back(n);
  std::vector<float> best(inside.size(), 0.0f);
  const int scales = int(s.vessels_scales);
  Progress progress("vesselness", std::uint64_t(scales));
  const double alpha = kFrangiAlpha, beta = kFrangiBeta, c = kFrangiC;
  for (int q = 0; q < scales; ++q) {
    const double sigma = scales == 1
                             ? s.vessels_min_scale_mm
                             : s.vessels_min_scale_mm *
                                   std::pow(s.vessels_max_scale_mm / s.vessels_min_scale_mm, double(q) / (scales - 1));
    const std::vector<float> img = hessian_image(ct, box, sigma);
    const double norm = sigma * sigma;
    parallel_for(
        0, std::int64_t(inside.size()),
        [&](std::int64_t b, std::int64_t e) {
          for (std::int64_t t = b; t < e; ++t) {
            const std::size_t n = inside[std::size_t(t)];
            const auto l = hessian_eigenvalues(img, cg, cg.unlinear(n), norm);
            if (l[1] >= 0 || l[2] >= 0) continue;  // not a bright tube
            const double ra = std::abs(l[1]) / std::abs(l[2]);
            const double rb = std::abs(l[0]) / std::sqrt(std::abs(l[1] * l[2]));
            const double ss = l[0] * l[0] + l[1] * l[1] + l[2] * l[2];
            const double v = (1 - std::exp(-ra * ra / (2 * alpha * alpha))) * std::exp(-rb * rb / (2 * beta * beta)) *
                             (1 - std::exp(-ss / (2 * c * c)));
            best[std::size_t(t)] = std::max(best[std::size_t(t)], float(v));
          }
        },
        4096);
    progress.advance();
  }
  FloatVolume part(cg, 0.0f);
  for (std::size_t t = 0; t < inside.size(); ++t) part.data[inside[t]] = std::clamp(best[t], 0.0f, 1.0f);
  paste(risk, part, box);
  double mean = 0;
  for (float v : best) mean += v;
  log["risk"] = {{"source", "multiscale Frangi vesselness"},
                 {"scales", scales},
                 {"mean_in_lung", best.empty() ? 0.0 : mean / double(best.size())}};
  return risk;
}

}  // namespace lungplan::segmentation::detail
