// Body, trachea and airway lumen.
#include <algorithm>
#include <cmath>
#include <deque>

#include "core/edt.hpp"
#include "core/error.hpp"
#include "core/filters.hpp"
#include "core/morphology.hpp"
#include "core/parallel.hpp"
#include "core/progress.hpp"
#include "core/stats.hpp"
#include "segmentation/internal.hpp"

namespace lungplan::segmentation::detail {

namespace {

// Tuning constants of this file, each with its reason. Hounsfield units (HU): air -1000, lung
// parenchyma about -850, soft tissue 0 to 100.

// What a chest CT in HU looks like (check_is_ct).
constexpr double kMinAxialCosine = 0.7;    // the third axis within 45 degrees of head-feet
constexpr int kAirHu = -900;               // at or below: air (outside the body, lumen)
constexpr int kMaskLabelCount = 16;        // at most this many distinct values in 0..255: a label map
constexpr int kMinCtRangeHu = 600;         // air to soft tissue spans at least this much
constexpr double kMinAirFraction = 0.005;  // a chest CT shows some air around the body and in the lungs

// The body (find_body).
constexpr int kOutsideAirHu = -960;      // below: outside air; parenchyma (about -850) stops it
constexpr double kCropFraction = 0.97;   // a body this much of the volume: a crop, with no outside air
constexpr int kTissueHu = -500;          // above: tissue (skin, muscle, blankets)
constexpr double kTorsoOpeningMm = 6.0;  // opens clothes and blankets away from the torso
constexpr double kTorsoClosingMm = 8.0;  // closes gaps in the torso's ring up to twice this wide

// The trachea (find_trachea): a round, dark, centred tube in the top of the body.
constexpr std::int64_t kSliceProbeStep = 7;      // voxels skipped when asking whether a slice holds body
constexpr double kTracheaSearchFraction = 0.45;  // of the body's height, from the top
constexpr std::int64_t kMinSearchSlices = 8;
constexpr double kMaxOffCentreMm = 30.0;       // the trachea's centre from the body's midline,
constexpr double kMaxOffCentreFraction = 0.2;  // ... or this fraction of the body's width
constexpr double kMinTracheaDiameterMm = 8;    // adult tracheas are 13-25 mm across
constexpr double kMaxTracheaDiameterMm = 32;
constexpr double kMinRoundness = 0.35;        // area over the disc of the blob's extent
constexpr double kMaxStepMm = 8.0;            // a tube's centre moves less between slices
constexpr double kMinTracheaLengthMm = 20.0;  // a tube this long is the trachea

// Refinement of the airway lumen (refine_airways): small bronchi as dark lines below the
// resolution of the threshold growth, kept only where they are small and thin.
constexpr std::int64_t kBoxMarginVoxels = 4;
constexpr std::size_t kNoiseSampleStep = 17;   // every 17th voxel samples the noise
constexpr double kMadToSigma = 1.4826;         // median absolute deviation to a normal's sigma
constexpr double kContrastNoiseFactor = 4.0;   // the top-hat contrast at least 4 sigma of noise
constexpr double kDefaultParenchymaHu = -850;  // when no parenchyma voxel is sampled
constexpr std::size_t kParenchymaSampleStep = 13;
constexpr double kMinAlikeHu = 50.0;  // a piece this close to the parenchyma's HU is parenchyma
constexpr double kAlikeNoiseFactor = 2.0;
constexpr double kTopHatHalfWidthMm = 2.4;  // a closing about 5 mm wide: bronchi up to ~4 mm
constexpr double kMaxPieceMm3 = 3000.0;     // 3 ml: a piece added at one level is a bronchus, not a leak
constexpr double kMaxPieceDepthMm = 2.5;    // and thin: no point deeper than 2.5 mm inside it
// The levels, loosest first: contrast (times the base) and the darkest HU a lumen voxel may have.
constexpr double kLevels[][2] = {{1.0, -650}, {1.2, -700}, {1.4, -750}, {1.7, -800}, {2.0, -850}};
constexpr int kLumenOutsideLowDensityHu = -750;  // outside the low-density region, only this dark

}  // namespace

void check_is_ct(const CtVolume& ct) {
  if (std::abs(ct.grid.direction(2, 2)) < kMinAxialCosine)
    throw_input("the volume's third axis is not head-feet (direction " + std::to_string(ct.grid.direction(2, 2)) +
                "); lungplan segments axial CTs");
  std::int64_t lo = 32767, hi = -32768, air = 0, distinct_small = 0;
  std::vector<char> seen(256, 0);
  for (const auto v : ct.data) {
    lo = std::min<std::int64_t>(lo, v);
    hi = std::max<std::int64_t>(hi, v);
    air += v <= kAirHu;
    if (v >= 0 && v < 256 && !seen[std::size_t(v)]) seen[std::size_t(v)] = 1, ++distinct_small;
  }
  const std::string range = "values " + std::to_string(lo) + " to " + std::to_string(hi);
  if (lo >= 0 && hi < 256 && distinct_small <= kMaskLabelCount)
    throw_input("the volume looks like a mask or label map (" + range + ", " + std::to_string(distinct_small) +
                " distinct values), not a CT in Hounsfield units");
  if (hi - lo < kMinCtRangeHu)
    throw_input("the volume's " + range +
                " span too little for a CT in Hounsfield units (air -1000 to tissue and bone)");
  if (double(air) < kMinAirFraction * double(ct.data.size()))
    throw_input("the volume has almost no voxels at or below -900 HU (" + range +
                "); a chest CT in Hounsfield units shows air around the body and in the lungs");
}

// Long because it is one pass per step of the body's outline (outside air per slice, the largest
// part, then the torso and the mend of its ring), sharing the slices' loops.
Mask find_body(const CtVolume& ct, json* log) {
  const Grid& g = ct.grid;
  const std::int64_t nx = g.size[0], ny = g.size[1], nz = g.size[2];
  Progress progress("body", std::uint64_t(nz));
  // Outside air: per axial slice, reached from the slice border through voxels below -960 HU.
  // Lung parenchyma (about -850) stops it, so lungs cut off by a crop stay inside the body.
  Mask body(g, 1);
  parallel_for(0, nz, [&](std::int64_t b, std::int64_t e) {
    std::vector<std::int64_t> stack;
    for (std::int64_t k = b; k < e; ++k) {
      std::uint8_t* s = body.data.data() + k * nx * ny;
      const std::int16_t* h = ct.data.data() + k * nx * ny;
      auto push = [&](std::int64_t n) {
        if (s[n] && h[n] < kOutsideAirHu) s[n] = 0, stack.push_back(n);
      };
      for (std::int64_t i = 0; i < nx; ++i) push(i), push(i + nx * (ny - 1));
      for (std::int64_t j = 0; j < ny; ++j) push(nx * j), push(nx - 1 + nx * j);
      while (!stack.empty()) {
        const std::int64_t n = stack.back();
        stack.pop_back();
        const std::int64_t i = n % nx, j = n / nx;
        if (i > 0) push(n - 1);
        if (i + 1 < nx) push(n + 1);
        if (j > 0) push(n - nx);
        if (j + 1 < ny) push(n + nx);
      }
      progress.advance();
    }
  });
  keep_largest_component(body, Connectivity::face6);
  fill_holes_2d(body);
  // In a full field of view, air trapped between the skin and blankets or clothes is not reached
  // from the border; the torso -- the tissue with thin layers opened away, its holes filled --
  // leaves it out. A crop (hardly any outside air) is all body.
  const std::uint64_t inside = count_nonzero(body);
  if (double(inside) < kCropFraction * double(body.data.size())) {
    Mask tissue(g, 0);
    for (std::size_t n = 0; n < tissue.data.size(); ++n) tissue.data[n] = body.data[n] && ct.data[n] > kTissueHu;
    Mask torso = dilate(erode(tissue, kTorsoOpeningMm), kTorsoOpeningMm);
    tissue = Mask();
    keep_largest_component(torso, Connectivity::face6);
    // The ring round the lungs must close for them to be filled in: where the volume's edge cuts
    // the chest (a crop), the edge closes it; where the opening took a thin chest wall away, or
    // a gap breaks it, a closing mends it (seen on a held-out lung: 21 slices of it lost). Only
    // what the mended ring encloses is added: the closing itself would join the arms to the torso
    // where they lie close, widening the body that the trachea is looked for in the middle of (on
    // the RICORD CT, a lung's apex then passed for the trachea).
    Mask filled = torso.clone();
    fill_holes_2d(filled);
    const std::uint64_t before = count_nonzero(filled);
    for (std::int64_t k = 0; k < nz; ++k)
      for (std::int64_t j = 0; j < ny; ++j)
        for (std::int64_t i = 0; i < nx; ++i)
          if ((i == 0 || j == 0 || i == nx - 1 || j == ny - 1) && body(i, j, k)) torso(i, j, k) = 1;
    torso = erode(dilate(torso, kTorsoClosingMm), kTorsoClosingMm);
    Mask enclosed = torso.clone();
    fill_holes_2d(enclosed);
    for (std::size_t n = 0; n < torso.data.size(); ++n) filled.data[n] |= enclosed.data[n] && !torso.data[n];
    enclosed = Mask();
    torso = std::move(filled);
    const std::uint64_t after = count_nonzero(torso);
    if (log)
      (*log)["body"] = {
          {"torso_mended_ml", double(after > before ? after - before : 0) * g.voxel_volume_mm3() / 1000.0}};
    for (std::size_t n = 0; n < body.data.size(); ++n) body.data[n] = body.data[n] && torso.data[n];
  }
  return body;
}

namespace {

struct Blob {
  double area_mm2 = 0;
  Vec3 centre = Vec3::Zero();  // world
  std::size_t seed = 0;        // a voxel of the blob nearest its centroid
  double roundness = 0;
};

// Air blobs of one axial slice inside the body.
std::vector<Blob> slice_blobs(const CtVolume& ct, const Mask& body, std::int64_t k, std::int16_t threshold) {
  const Grid& g = ct.grid;
  const std::int64_t nx = g.size[0], ny = g.size[1];
  std::vector<int> label(std::size_t(nx * ny), -1);
  std::vector<Blob> blobs;
  std::vector<std::int64_t> stack, members;
  const double pixel_area = g.spacing[0] * g.spacing[1];
  for (std::int64_t start = 0; start < nx * ny; ++start) {
    const std::size_t n0 = std::size_t(start + k * nx * ny);
    if (label[std::size_t(start)] >= 0 || !body.data[n0] || ct.data[n0] >= threshold) continue;
    const int id = int(blobs.size());
    stack.assign(1, start);
    members.clear();
    label[std::size_t(start)] = id;
    std::int64_t imin = nx, imax = -1, jmin = ny, jmax = -1;
    while (!stack.empty()) {
      const std::int64_t n = stack.back();
      stack.pop_back();
      members.push_back(n);
      const std::int64_t i = n % nx, j = n / nx;
      imin = std::min(imin, i), imax = std::max(imax, i), jmin = std::min(jmin, j), jmax = std::max(jmax, j);
      for (const std::int64_t m :
           {i > 0 ? n - 1 : -1, i + 1 < nx ? n + 1 : -1, j > 0 ? n - nx : -1, j + 1 < ny ? n + nx : -1}) {
        if (m < 0 || label[std::size_t(m)] >= 0) continue;
        const std::size_t mm = std::size_t(m + k * nx * ny);
        if (!body.data[mm] || ct.data[mm] >= threshold) continue;
        label[std::size_t(m)] = id;
        stack.push_back(m);
      }
    }
    Blob b;
    b.area_mm2 = double(members.size()) * pixel_area;
    Vec3 c = Vec3::Zero();
    for (auto n : members) c += g.to_world(n % nx, n / nx, k);
    b.centre = c / double(members.size());
    double best = 1e30;
    for (auto n : members) {
      const double d = (g.to_world(n % nx, n / nx, k) - b.centre).squaredNorm();
      if (d < best) best = d, b.seed = std::size_t(n + k * nx * ny);
    }
    const double extent = std::max(double(imax - imin + 1) * g.spacing[0], double(jmax - jmin + 1) * g.spacing[1]);
    b.roundness = b.area_mm2 / (M_PI * 0.25 * extent * extent);
    blobs.push_back(b);
  }
  return blobs;
}

}  // namespace

// Long because the slice search and the tube tracking share per-slice extents of the body; its
// steps are marked below.
std::optional<std::size_t> find_trachea(const CtVolume& ct, const Mask& body, json& log) {
  const Grid& g = ct.grid;
  const std::int64_t nz = g.size[2];
  // Slices from the top of the body (largest world z) downward.
  std::vector<std::int64_t> order(static_cast<std::size_t>(nz));
  for (std::int64_t k = 0; k < nz; ++k) order[std::size_t(k)] = k;
  const bool up = g.to_world(0, 0, 1).z() > g.to_world(0, 0, 0).z();
  if (up) std::reverse(order.begin(), order.end());
  // Body extent and its left-right centre, per slice.
  const std::int64_t nx = g.size[0], ny = g.size[1];
  auto body_centre_x = [&](std::int64_t k, double& width) {
    double lo = 1e30, hi = -1e30;
    for (std::int64_t j = 0; j < ny; j += 2)
      for (std::int64_t i = 0; i < nx; i += 2)
        if (body(i, j, k)) {
          const double x = g.to_world(i, j, k).x();
          lo = std::min(lo, x), hi = std::max(hi, x);
        }
    width = hi - lo;
    return 0.5 * (lo + hi);
  };
  std::int64_t first = -1, last = -1;
  for (std::size_t q = 0; q < order.size(); ++q) {
    bool any = false;
    const std::int64_t k = order[q];
    for (std::int64_t n = 0; n < nx * ny && !any; n += kSliceProbeStep)
      any = body.data[std::size_t(n + k * nx * ny)] != 0;
    if (any) {
      if (first < 0) first = std::int64_t(q);
      last = std::int64_t(q);
    }
  }
  if (first < 0) return std::nullopt;
  // Search the top of the body's height.
  const std::int64_t search_end =
      first + std::max<std::int64_t>(kMinSearchSlices, std::int64_t(kTracheaSearchFraction * double(last - first + 1)));
  struct Track {
    Vec3 last_centre;
    double top_z, length_mm = 0;
    std::vector<Blob> blobs;
    std::int64_t last_q;
  };
  std::vector<Track> tracks;
  json examined = json::array();
  const double slice_mm = std::abs(g.to_world(0, 0, 1).z() - g.to_world(0, 0, 0).z());
  for (std::int64_t q = first; q <= std::min<std::int64_t>(search_end, std::int64_t(order.size()) - 1); ++q) {
    const std::int64_t k = order[std::size_t(q)];
    double width = 0;
    const double cx = body_centre_x(k, width);
    for (const Blob& b : slice_blobs(ct, body, k, kAirHu)) {
      const double diameter = 2 * std::sqrt(b.area_mm2 / M_PI);
      const bool centred = std::abs(b.centre.x() - cx) <= std::max(kMaxOffCentreMm, kMaxOffCentreFraction * width);
      if (diameter < kMinTracheaDiameterMm || diameter > kMaxTracheaDiameterMm || b.roundness < kMinRoundness ||
          !centred)
        continue;
      Track* match = nullptr;
      for (auto& t : tracks)
        if (t.last_q == q - 1 && (t.last_centre - b.centre).head<2>().norm() < kMaxStepMm) match = &t;
      if (!match) {
        tracks.push_back({b.centre, b.centre.z(), 0, {}, q});
        match = &tracks.back();
      }
      match->last_centre = b.centre;
      match->length_mm += slice_mm;
      match->blobs.push_back(b);
      match->last_q = q;
      if (match->length_mm >= kMinTracheaLengthMm) {
        // Seed a third of the way down the tube found so far.
        const Blob& s = match->blobs[match->blobs.size() / 3];
        log["trachea"] = {
            {"found", true},
            {"seed", to_json(g.to_world(g.unlinear(s.seed)[0], g.unlinear(s.seed)[1], g.unlinear(s.seed)[2]))},
            {"diameter_mm", 2 * std::sqrt(s.area_mm2 / M_PI)},
            {"top_z_mm", match->top_z}};
        return s.seed;
      }
    }
  }
  for (const auto& t : tracks)
    examined.push_back(
        {{"top", to_json(Vec3(t.last_centre.x(), t.last_centre.y(), t.top_z))}, {"length_mm", t.length_mm}});
  log["trachea"] = {{"found", false}, {"candidate_tubes", examined}};
  return std::nullopt;
}

namespace {

// Priority flood from the seed: a voxel's level is the highest HU on its best path, so the
// region at threshold T is every voxel of level <= T, for all T at once. Returns the voxels in
// pop order (levels non-decreasing), at most `cap` + 1 of them.
void priority_flood(const CtVolume& ct, const Mask& body, std::size_t seed, int t_max, std::size_t cap,
                    std::vector<std::uint32_t>& order, std::vector<std::int16_t>& level_of) {
  const Grid& g = ct.grid;
  const int offset = 1024;
  order.clear();
  level_of.clear();
  std::vector<std::vector<std::uint32_t>> buckets(static_cast<std::size_t>(t_max + offset + 1));
  std::vector<std::uint8_t> visited(g.voxel_count(), 0);
  auto hu = [&](std::size_t n) { return std::max<int>(ct.data[n], -offset); };
  buckets[std::size_t(hu(seed) + offset)].push_back(std::uint32_t(seed));
  visited[seed] = 1;
  for (std::size_t b = 0; b < buckets.size() && order.size() <= cap; ++b) {
    auto& bucket = buckets[b];
    while (!bucket.empty() && order.size() <= cap) {
      const std::uint32_t n = bucket.back();
      bucket.pop_back();
      order.push_back(n);
      level_of.push_back(std::int16_t(int(b) - offset));
      g.for_each_face_neighbour(n, [&](std::size_t m) {
        if (visited[m] || !body.data[m]) return;
        const int h = hu(m);
        if (h > t_max) return;
        visited[m] = 1;
        buckets[std::size_t(std::max<int>(int(b), h + offset))].push_back(std::uint32_t(m));
      });
    }
    std::vector<std::uint32_t>().swap(bucket);
  }
}

}  // namespace

Mask grow_airways(const CtVolume& ct, const Mask& body, std::size_t seed, const Settings& s, json& log) {
  const Grid& g = ct.grid;
  Progress progress("airway region growing");
  const int t_max = int(s.airway_max_threshold_hu);
  const std::size_t cap = std::size_t(s.airway_max_volume_ml * 1000.0 / g.voxel_volume_mm3());
  if (ct.data[seed] > t_max) throw_input("the airway seed is not air (" + std::to_string(ct.data[seed]) + " HU)");
  const double min_voxels = 5000.0 / g.voxel_volume_mm3();  // growth ratios of tiny regions mean nothing
  std::vector<std::uint32_t> order;
  std::vector<std::int16_t> level_of;
  double chosen = s.airway_start_threshold_hu;
  std::string stop = "reached the maximum threshold";
  // Raise the threshold step by step; the first step that makes the lumen explode is a leak and
  // is rolled back (the explosion-controlled growth of 3D Slicer's airway segmentation).
  priority_flood(ct, body, seed, t_max, cap, order, level_of);
  auto volume_at = [&](double t) {
    return double(std::upper_bound(level_of.begin(), level_of.end(), std::int16_t(std::floor(t))) - level_of.begin());
  };
  json steps = json::array();
  for (double t = chosen + s.airway_threshold_step_hu; t <= s.airway_max_threshold_hu + 1e-9;
       t += s.airway_threshold_step_hu) {
    const double before = volume_at(t - s.airway_threshold_step_hu), after = volume_at(t);
    steps.push_back({{"threshold_hu", t}, {"volume_ml", after * g.voxel_volume_mm3() / 1000.0}});
    if (after > double(cap)) {
      stop = "the lumen would exceed " + std::to_string(int(s.airway_max_volume_ml)) + " ml at " +
             std::to_string(int(t)) + " HU; rolled back";
      break;
    }
    if (before >= min_voxels && after > s.airway_leak_growth * before) {
      stop = "leak at " + std::to_string(int(t)) + " HU (volume x" + std::to_string(after / before) + "); rolled back";
      break;
    }
    chosen = t;
  }
  Mask lumen(g, 0);
  const std::size_t keep = std::size_t(
      std::upper_bound(level_of.begin(), level_of.end(), std::int16_t(std::floor(chosen))) - level_of.begin());
  for (std::size_t q = 0; q < keep; ++q) lumen.data[order[q]] = 1;
  log["airway_growth"] = {{"threshold_hu", chosen},
                          {"stop", stop},
                          {"volume_ml", double(keep) * g.voxel_volume_mm3() / 1000.0},
                          {"steps", steps}};
  return lumen;
}

// Long because its steps (noise estimate, parenchyma level, top-hat, leak-checked growth) share
// working volumes over the low-density box, and splitting would hand each step several volumes; the
// steps are marked below.
LumenStats refine_airways(const CtVolume& ct, const Mask& low_density, Mask& airways, const Settings& s, json& log) {
  const Grid& g = ct.grid;
  Progress progress("airway refinement");
  // Work inside the box of the low-density region.
  const Box box = bounding_box(low_density).grown(kBoxMarginVoxels, g);
  if (box.empty()) return {};
  const Grid cg = crop_grid(g, box);
  const CtVolume hu_c = crop(ct, box);
  const Mask low_c = crop(low_density, box);
  Mask air_c = crop(airways, box);
  // Robust noise estimate in the parenchyma: differences of x-neighbours.
  std::vector<float> diffs;
  for (std::size_t n = 1; n < hu_c.data.size(); n += kNoiseSampleStep)
    if (low_c.data[n] && low_c.data[n - 1] && !air_c.data[n])
      diffs.push_back(std::abs(float(hu_c.data[n] - hu_c.data[n - 1])));
  double noise = 0;
  if (!diffs.empty()) {
    noise = kMadToSigma * double(upper_median(diffs)) / std::sqrt(2.0);
  }
  const double contrast = std::max(s.airway_refine_contrast_hu, kContrastNoiseFactor * noise);
  // The parenchyma's typical HU: a piece that is on average as dark as the parenchyma around it,
  // no darker (lumen) and no brighter (a small lumen's partial volume), is parenchyma.
  double parenchyma = kDefaultParenchymaHu;
  {
    std::vector<std::int16_t> sample;
    for (std::size_t n = 0; n < hu_c.data.size(); n += kParenchymaSampleStep)
      if (low_c.data[n] && !air_c.data[n]) sample.push_back(hu_c.data[n]);
    if (!sample.empty()) parenchyma = upper_median(sample);
  }
  const double alike = std::max(kMinAlikeHu, kAlikeNoiseFactor * noise);
  // Black top-hat: a grey closing over a box about 5 mm wide, minus the image.
  std::vector<float> closing(hu_c.data.begin(), hu_c.data.end());
  Index3 r;
  for (int d = 0; d < 3; ++d)
    r[std::size_t(d)] = std::max<std::int64_t>(1, std::llround(kTopHatHalfWidthMm / cg.spacing[d]));
  box_max(closing, cg, r);
  box_min(closing, cg, r);
  // Leaks are rolled back level by level: a piece that fails the leak test is grown again,
  // inside itself only, with a stricter contrast and a darker lumen.
  const double max_piece = kMaxPieceMm3 / g.voxel_volume_mm3();
  std::size_t added = 0, rejected = 0;
  Mask allowed(cg, 1);  // where the next level may grow
  json per_level = json::array();
  for (const auto& level : kLevels) {
    const float c_level = float(level[0] * contrast);
    Mask candidate(cg, 0);
    for (std::size_t n = 0; n < candidate.data.size(); ++n)
      candidate.data[n] =
          (allowed.data[n] && !air_c.data[n] && hu_c.data[n] < level[1] &&
           closing[n] - float(hu_c.data[n]) >= c_level && (low_c.data[n] || hu_c.data[n] < kLumenOutsideLowDensityHu))
              ? 1
              : 0;
    std::vector<std::size_t> seeds;
    for (std::size_t n = 0; n < air_c.data.size(); ++n)
      if (air_c.data[n]) seeds.push_back(n);
    Mask grown = flood_fill(
        cg, seeds, [&](std::size_t n) { return air_c.data[n] || candidate.data[n]; }, Connectivity::face6);
    for (std::size_t n = 0; n < grown.data.size(); ++n) grown.data[n] = grown.data[n] && !air_c.data[n];
    // Leak test: each piece added must be small and thin, as small bronchi are.
    const Components cc = connected_components(grown, Connectivity::full26);
    const FloatVolume depth = distance_transform(grown, Feature::zero);
    std::vector<float> max_depth(cc.count(), 0);
    std::vector<double> mean_hu(cc.count(), 0);
    const std::int64_t cnx = cg.size[0];
    for (const auto& run : cc.runs)
      for (std::int32_t i = run.i0; i < run.i1; ++i) {
        const std::size_t n = std::size_t(run.row * cnx + i);
        max_depth[run.label] = std::max(max_depth[run.label], depth.data[n]);
        mean_hu[run.label] += double(hu_c.data[n]) / double(cc.sizes[run.label]);
      }
    std::vector<char> ok(cc.count());
    std::size_t level_added = 0, level_rejected = 0;
    for (std::uint32_t l = 0; l < cc.count(); ++l) {
      ok[l] = double(cc.sizes[l]) <= max_piece && max_depth[l] <= kMaxPieceDepthMm &&
              std::abs(mean_hu[l] - parenchyma) > alike;
      (ok[l] ? level_added : level_rejected) += cc.sizes[l];
    }
    std::fill(allowed.data.begin(), allowed.data.end(), 0);
    for (const auto& run : cc.runs)
      for (std::int32_t i = run.i0; i < run.i1; ++i) {
        const std::size_t n = std::size_t(run.row * cnx + i);
        if (ok[run.label])
          air_c.data[n] = 1;
        else
          allowed.data[n] = 1;
      }
    added += level_added;
    rejected = level_rejected;
    per_level.push_back({{"contrast_hu", c_level},
                         {"max_hu", level[1]},
                         {"added_ml", double(level_added) * g.voxel_volume_mm3() / 1000.0},
                         {"leaking_ml", double(level_rejected) * g.voxel_volume_mm3() / 1000.0}});
    if (level_rejected == 0) break;
  }
  std::vector<float>().swap(closing);
  paste(airways, air_c, box);
  log["airway_refinement"] = {{"noise_hu", noise},
                              {"contrast_hu", contrast},
                              {"parenchyma_hu", parenchyma},
                              {"added_ml", double(added) * g.voxel_volume_mm3() / 1000.0},
                              {"rejected_ml", double(rejected) * g.voxel_volume_mm3() / 1000.0},
                              {"levels", per_level}};
  return {noise};
}

}  // namespace lungplan::segmentation::detail
