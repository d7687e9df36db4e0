// Fissures and lobes from the CT itself: a multiscale sheetness filter for the fissures, then the
// lobes between them (lobes_from_fissures), checked, with a confidence for each boundary.
#include <algorithm>
#include <cmath>
#include <iostream>
#include <map>

#include "core/edt.hpp"
#include "core/filters.hpp"
#include "core/morphology.hpp"
#include "core/parallel.hpp"
#include "core/progress.hpp"
#include "core/stats.hpp"
#include "segmentation/internal.hpp"
#include "segmentation/segment.hpp"

namespace lungplan::segmentation {

namespace detail {

namespace {

// Sheetness (Descoteaux, Audette, Chinzei and Siddiqi, 2005): a bright plate has one large
// negative eigenvalue and two small ones. alpha weighs plate against line, beta plate against
// blob, and c (HU of the scale-normalised Hessian) the contrast: a fissure is a faint sheet,
// about 100 to 200 HU above the parenchyma and a millimetre thick.
constexpr double kSheetAlpha = 0.5, kSheetBeta = 0.5, kSheetC = 25.0;
// Noise and texture make the parenchyma's Hessian strong everywhere: the contrast c is at least
// this many times the median Hessian norm of the candidate voxels at the finest scale (the
// background's, where the noise dominates it; coarser scales see the anatomy's own structure too),
// so that a sheet must stand out of its own lung's noise, not out of a clean scan's. On the clean
// real CT (RICORD) the background reads 17 HU (c stays 25), on a low-dose soft-kernel render 29.5.
constexpr double kBackgroundC = 1.4;
constexpr std::size_t kBackgroundSample = 20000;
constexpr double kAwayFromAirwayMm = 3.0;  // airway walls are bright plates too
constexpr double kAwayFromVesselMm = 2.0;  // and the edges of large vessels
constexpr double kAwayFromPleuraMm = 4.0;  // and the pleura, where the lung ends
constexpr double kTubeRisk = 0.2;          // vesselness above this is a small vessel, not a sheet
constexpr double kMinSheetMm3 = 1500.0;    // a fissure is a large sheet: about 10 cm2 at 1.5 mm thick
constexpr double kMaxNormalX = 0.6;        // a fissure's normal leans at most this far to the side (cosine)
constexpr double kBoundaryNearMm = 2.0;    // a lobe boundary within this of a found fissure is seen
// A lobe outside these shares of the lung volume is a failed division (the smallest, the right
// middle lobe, is about 5-10 %; the largest, a lower lobe, about 25-30 %).
constexpr double kMinLobeFraction = 0.03, kMaxLobeFraction = 0.5;
// A right lung in two parts ("RUL+RML" and "RLL") is kept only when the CT shows a fissure along
// this share of their boundary (boundary_confidence); the full phantom's and the real scans'
// boundaries are seen along 0.8 or more, the small phantom's right-lung split along 0.54.
constexpr double kMinPairConfidence = 0.7;

// The unit eigenvector of the symmetric matrix h (xx, yy, zz, xy, xz, yz) for its eigenvalue l:
// the largest cross product of two rows of h - l I.
Vec3 eigenvector(const std::array<double, 6>& h, double l) {
  const Vec3 r0(h[0] - l, h[3], h[4]), r1(h[3], h[1] - l, h[5]), r2(h[4], h[5], h[2] - l);
  Vec3 best = r0.cross(r1);
  for (const Vec3& c : {Vec3(r0.cross(r2)), Vec3(r1.cross(r2))})
    if (c.squaredNorm() > best.squaredNorm()) best = c;
  return best.norm() > 0 ? Vec3(best.normalized()) : Vec3::UnitZ();
}

double sheetness(const std::array<double, 3>& l, double c) {
  if (l[2] >= 0) return 0;
  const double a3 = std::abs(l[2]), a2 = std::abs(l[1]), a1 = std::abs(l[0]);
  const double r_sheet = a2 / a3, r_blob = std::abs(2 * a3 - a2 - a1) / a3;
  const double ss = l[0] * l[0] + l[1] * l[1] + l[2] * l[2];
  return std::exp(-r_sheet * r_sheet / (2 * kSheetAlpha * kSheetAlpha)) *
         (1 - std::exp(-r_blob * r_blob / (2 * kSheetBeta * kSheetBeta))) * (1 - std::exp(-ss / (2 * c * c)));
}

// The voxels (in the box) where a fissure may be looked for: lung, away from what else is bright.
std::vector<std::size_t> fissure_candidates(const Mask& lungs_c, const Mask& airways_c, const Mask& vessels_c,
                                            const FloatVolume& risk_c) {
  const FloatVolume to_airway = distance_transform(airways_c, Feature::nonzero);
  const FloatVolume to_vessel = distance_transform(vessels_c, Feature::nonzero);
  const FloatVolume to_outside = distance_transform(lungs_c, Feature::zero);
  std::vector<std::size_t> out;
  for (std::size_t n = 0; n < lungs_c.data.size(); ++n)
    if (lungs_c.data[n] && to_airway.data[n] > kAwayFromAirwayMm && to_vessel.data[n] > kAwayFromVesselMm &&
        to_outside.data[n] > kAwayFromPleuraMm && risk_c.data[n] <= kTubeRisk)
      out.push_back(n);
  return out;
}

// The lung's background at a scale: the median Hessian norm over a sample of the candidates.
double background_norm(const std::vector<float>& img, const Grid& cg, const std::vector<std::size_t>& inside,
                       double sigma) {
  std::vector<double> norms;
  const std::size_t stride = std::max<std::size_t>(1, inside.size() / kBackgroundSample);
  for (std::size_t t = 0; t < inside.size(); t += stride) {
    const auto h = hessian_at(img, cg, cg.unlinear(inside[t]), sigma * sigma);
    const auto l = symmetric_eigenvalues(h[0], h[1], h[2], h[3], h[4], h[5]);
    norms.push_back(std::sqrt(l[0] * l[0] + l[1] * l[1] + l[2] * l[2]));
  }
  return norms.empty() ? 0.0 : upper_median(norms);
}

// best[t]: the larger of itself and the sheetness of candidate t at this scale.
void keep_best_sheetness(const std::vector<float>& img, const Grid& cg, const std::vector<std::size_t>& inside,
                         double sigma, double c, std::vector<float>& best) {
  parallel_for(
      0, std::int64_t(inside.size()),
      [&](std::int64_t b, std::int64_t e) {
        for (std::int64_t t = b; t < e; ++t) {
          const auto h = hessian_at(img, cg, cg.unlinear(inside[std::size_t(t)]), sigma * sigma);
          const auto l = symmetric_eigenvalues(h[0], h[1], h[2], h[3], h[4], h[5]);
          double v = sheetness(l, c);
          // The fissures run across the lung from side to side (the oblique ones lean forward,
          // the horizontal one lies flat), so their normal has little of the left-right axis;
          // the walls of vessels and airways face every way.
          if (v > 0 && std::abs((cg.direction * eigenvector(h, l[2])).x()) > kMaxNormalX) v = 0;
          best[std::size_t(t)] = std::max(best[std::size_t(t)], float(v));
        }
      },
      4096);
}

}  // namespace

Mask find_fissures(const CtVolume& ct, const Mask& lungs, const Mask& airways, const Mask& vessels,
                   const FloatVolume& risk, const Settings& s, json& log) {
  const Grid& g = ct.grid;
  Mask out(g, 0);
  const Box box = bounding_box(lungs).grown(2, g);
  if (box.empty()) return out;
  const Grid cg = crop_grid(g, box);
  const std::vector<std::size_t> inside =
      fissure_candidates(crop(lungs, box), crop(airways, box), crop(vessels, box), crop(risk, box));
  std::vector<float> best(inside.size(), 0.0f);
  const int scales = int(s.lobes_scales);
  Progress progress("fissures", std::uint64_t(scales));
  json contrasts = json::array();
  double finest_background = 0;
  for (int q = 0; q < scales; ++q) {
    const double sigma = scales == 1 ? s.lobes_min_scale_mm
                                     : s.lobes_min_scale_mm * std::pow(s.lobes_max_scale_mm / s.lobes_min_scale_mm,
                                                                       double(q) / (scales - 1));
    const std::vector<float> img = hessian_image(ct, box, sigma);
    const double background = background_norm(img, cg, inside, sigma);
    if (q == 0) finest_background = background;
    const double c = std::max(kSheetC, kBackgroundC * finest_background);
    contrasts.push_back({{"sigma_mm", sigma}, {"background_norm_hu", background}, {"c_hu", c}});
    keep_best_sheetness(img, cg, inside, sigma, c, best);
    progress.advance();
  }
  Mask sheet(cg, 0);
  for (std::size_t t = 0; t < inside.size(); ++t) sheet.data[inside[t]] = best[t] >= s.lobes_fissure_threshold;
  const Components cc = connected_components(sheet, Connectivity::full26);
  const double min_voxels = kMinSheetMm3 / g.voxel_volume_mm3();
  std::uint64_t kept = 0, found = 0;
  sheet = paint_components(cg, cc, [&](std::uint32_t l) {
    found += cc.sizes[l];
    const bool big = double(cc.sizes[l]) >= min_voxels;
    kept += big ? cc.sizes[l] : 0;
    return big;
  });
  paste(out, sheet, box);
  log["fissures_from_ct"] = {{"method", "multiscale sheetness (Descoteaux et al. 2005)"},
                             {"scales_mm", {s.lobes_min_scale_mm, s.lobes_max_scale_mm}},
                             {"scales", scales},
                             {"threshold", s.lobes_fissure_threshold},
                             {"contrast", contrasts},
                             {"candidate_voxels", inside.size()},
                             {"sheet_ml", double(found) * g.voxel_volume_mm3() / 1000.0},
                             {"kept_ml", double(kept) * g.voxel_volume_mm3() / 1000.0}};
  return out;
}

namespace {

// For each pair of neighbouring lobes, the share of their common boundary (voxel faces) that lies
// within kBoundaryNearMm of a found fissure: how much of it the CT showed, the rest drawn by the
// watershed across the fissure's gaps.
json boundary_confidence(const Mask& lobes, const Mask& fissures, const std::vector<std::string>& names) {
  const FloatVolume near = distance_transform(fissures, Feature::nonzero);
  std::map<std::pair<int, int>, std::pair<std::uint64_t, std::uint64_t>> faces;  // (seen, all)
  const Grid& g = lobes.grid;
  const std::int64_t steps[3] = {1, g.size[0], g.size[0] * g.size[1]};
  for (std::int64_t k = 0; k + 1 < g.size[2]; ++k)
    for (std::int64_t j = 0; j + 1 < g.size[1]; ++j)
      for (std::int64_t i = 0; i + 1 < g.size[0]; ++i) {
        const std::size_t n = g.linear(i, j, k);
        const int a = lobes.data[n];
        if (a == 0) continue;
        for (const std::int64_t st : steps) {
          const int b = lobes.data[n + std::size_t(st)];
          if (b == 0 || b == a) continue;
          auto& f = faces[{std::min(a, b), std::max(a, b)}];
          ++f.second;
          f.first += near.data[n] <= kBoundaryNearMm;
        }
      }
  json out = json::object();
  const auto side = [&](int label) {
    return names[std::size_t(label - 1)][0] == 'R' || names[std::size_t(label - 1)][0] == 'r';
  };
  for (const auto& [pair, f] : faces)
    if (side(pair.first) == side(pair.second))  // the two lungs' faces where they touch are no lobe boundary
      out[names[std::size_t(pair.first - 1)] + "|" + names[std::size_t(pair.second - 1)]] =
          double(f.first) / double(std::max<std::uint64_t>(1, f.second));
  return out;
}

// The divisions a lung may have: its lobes, or (right) a lobe and a pair whose fissure is open.
const std::vector<std::vector<std::string>> kRightDivisions = {
    {"RUL", "RML", "RLL"}, {"RUL+RML", "RLL"}, {"RUL", "RML+RLL"}};
const std::vector<std::vector<std::string>> kLeftDivisions = {{"LUL", "LLL"}};

struct Division {
  std::vector<std::string> names;  // after the per-lung check
  json per_lung = json::object();  // "right", "left": the lobes kept, or why the lung stays whole
  std::string whole;               // the lungs kept whole and why, in words ("" when none)
};

// Per lung, the division between fissures kept only when its parts are that lung's lobes (right:
// RUL, RML, RLL, or with one fissure not closed RUL+RML and RLL, or RUL and RML+RLL; left: LUL,
// LLL), each at a plausible share of the lung volume; otherwise the lung is merged back whole
// ("right lung", "left lung"). Relabels `lobes` to the names kept.
Division check_division(Mask& lobes, const std::vector<std::string>& names, const json& confidence, json& fractions) {
  std::vector<std::uint64_t> counts(names.size() + 1, 0);
  for (auto v : lobes.data) ++counts[v];
  std::uint64_t total = 0;
  for (std::size_t q = 1; q < counts.size(); ++q) total += counts[q];
  const auto right = [](const std::string& n) { return n[0] == 'R' || n.rfind("right", 0) == 0; };
  Division d;
  for (const bool side_right : {true, false}) {
    const auto& wanted = side_right ? kRightDivisions : kLeftDivisions;
    std::vector<std::string> got;
    std::string odd;
    for (std::size_t q = 0; q < names.size(); ++q) {
      if (right(names[q]) != side_right) continue;
      got.push_back(names[q]);
      const double f = double(counts[q + 1]) / double(std::max<std::uint64_t>(1, total));
      fractions[names[q]] = f;
      if (f < kMinLobeFraction || f > kMaxLobeFraction)
        odd += (odd.empty() ? "" : ", ") + names[q] + " " + std::to_string(int(std::lround(100 * f))) + " %";
    }
    if (got.empty()) continue;
    const std::string key = side_right ? "right" : "left";
    std::string why;
    if (std::find(wanted.begin(), wanted.end(), got) == wanted.end()) {
      std::string list;
      for (const auto& n : got) list += (list.empty() ? "" : ", ") + n;
      why = got.size() == 1 ? "its fissures were not found"
                            : "the fissures found divide it into " + std::to_string(got.size()) + " parts (" + list +
                                  "), not its lobes";
    } else if (const double seen = got.size() == 2 ? confidence.value(got[0] + "|" + got[1], 0.0) : 1.0;
               side_right && seen < kMinPairConfidence) {
      // A lobe pair is named by elimination (its missing fissure was not seen), so the fissure
      // that parts it from the third lobe must be: along most of their boundary.
      why = "the boundary of its two parts (" + got[0] + ", " + got[1] + ") lies along a fissure seen in the CT for " +
            std::to_string(int(std::lround(100 * seen))) + " % only (a lobe pair needs 70 %)";
    } else if (!odd.empty()) {
      why = "implausible lobe sizes (" + odd + " of the lung volume; expected " +
            std::to_string(int(100 * kMinLobeFraction)) + " to " + std::to_string(int(100 * kMaxLobeFraction)) + " %)";
    }
    if (why.empty()) {
      d.per_lung[key] = got;
      for (const auto& n : got) d.names.push_back(n);
    } else {
      d.per_lung[key] = "kept whole: " + why;
      d.whole += (d.whole.empty() ? "" : "; ") + std::string("the ") + key + " lung kept whole, " + why;
      d.names.push_back(key + " lung");
    }
  }
  // Relabel: each old part to its kept name's number, in the order of d.names.
  std::vector<std::uint8_t> map(names.size() + 1, 0);
  for (std::size_t q = 0; q < names.size(); ++q) {
    const std::string kept = std::find(d.names.begin(), d.names.end(), names[q]) != d.names.end()
                                 ? names[q]
                                 : (right(names[q]) ? "right lung" : "left lung");
    map[q + 1] = std::uint8_t(std::find(d.names.begin(), d.names.end(), kept) - d.names.begin() + 1);
  }
  for (auto& v : lobes.data) v = map[v];
  return d;
}

// Only the fissure found along a lobe boundary stays a fissure (an obstacle); a sheet inside a
// lobe was something else.
void keep_on_boundaries(Mask& fissures, const Mask& lobes) {
  Mask boundary(lobes.grid, 0);
  for (std::size_t n = 0; n < boundary.data.size(); ++n)
    if (lobes.data[n])
      lobes.grid.for_each_face_neighbour(n, [&](std::size_t m) {
        if (lobes.data[m] && lobes.data[m] != lobes.data[n]) boundary.data[n] = 1;
      });
  const FloatVolume to_boundary = distance_transform(boundary, Feature::nonzero);
  for (std::size_t n = 0; n < fissures.data.size(); ++n)
    fissures.data[n] = fissures.data[n] && to_boundary.data[n] <= kBoundaryNearMm;
}

}  // namespace

bool lobes_from_ct(Result& r, const CtVolume& ct, const Settings& s) {
  json log = json::object();
  Mask fissures = find_fissures(ct, r.lungs, r.airways, r.vessels, r.risk, s, log);
  // Kept whole as obstacles, whatever the lobes made of them (a needle must not cross a fissure
  // the watershed did not use, nor one in a lung whose lobes were not found).
  r.fissure_sheets = fissures.clone();
  log["sheets_ml"] = double(count_nonzero(fissures)) * fissures.grid.voxel_volume_mm3() / 1000.0;
  Mask lobes = r.lungs.clone();
  std::vector<std::string> names = r.lung_labels;
  json lobe_log;
  std::string problem;
  json fractions = json::object();
  Division division;
  if (count_nonzero(fissures) == 0) {
    problem = "no fissure was found in the CT (no large bright sheet in the lungs)";
  } else if (!lobes_from_fissures(lobes, fissures, names, lobe_log)) {
    problem = "the fissures found do not divide either lung";
  } else {
    division = check_division(lobes, names, boundary_confidence(lobes, fissures, names), fractions);
    names = division.names;
    if (std::all_of(names.begin(), names.end(), [](const std::string& n) { return n.ends_with(" lung"); }))
      problem = division.whole;
  }
  log["lobe_fractions"] = fractions;
  log["per_lung"] = division.per_lung;
  if (!problem.empty()) {
    log["found"] = false;
    log["reason"] = problem;
    r.report["lobes_from_ct"] = log;
    r.report["planning_regions"] =
        "left and right lung: lobes were looked for in the CT and not found (" + problem + ")";
    r.report["warning"] = "lobes not found in the CT, planning in whole lungs: " + problem;
    std::cerr << "warning: lobes not found in the CT, so plans are kept in the target's lung only: " << problem << "\n";
    return false;
  }
  if (!division.whole.empty()) {
    r.report["warning"] = "lobes found in the CT for one lung only: " + division.whole;
    std::cerr << "warning: " << division.whole << "; plans there are kept in the target's lung only\n";
  }
  log["found"] = true;
  log["method"] = "fissures by sheetness, lobes by a seeded watershed on the distance to them";
  log["boundary_confidence"] = boundary_confidence(lobes, fissures, names);
  log["lobes"] = lobe_log["lobes"];
  keep_on_boundaries(fissures, lobes);
  r.lungs = std::move(lobes);
  r.lung_labels = names;
  r.fissures = std::move(fissures);
  r.planning_regions = "lobes";
  r.report["planning_regions"] = "lobes, from fissures found in the CT (sheetness, then a seeded watershed)" +
                                 (division.whole.empty() ? std::string() : "; " + division.whole);
  r.report["lobes_from_ct"] = log;
  return true;
}

}  // namespace detail

}  // namespace lungplan::segmentation
