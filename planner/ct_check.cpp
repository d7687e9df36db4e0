#include "planner/ct_check.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <optional>
#include <utility>

#include "core/edt.hpp"
#include "core/error.hpp"
#include "core/filters.hpp"

namespace lungplan::planner {

namespace {

constexpr double kStepMm = 0.1;
// One sample above the threshold is tissue: a path that grazes a vessel touches it for less than
// 0.1 mm, and a sample of noise reaches the threshold (at least 6 spreads above the parenchyma)
// about once in a hundred million.
constexpr int kMinRunSamples = 1;
constexpr double kRimMm = 1.5;          // before the target's own tissue: a nodule's rim
constexpr double kProfileStepMm = 0.5;  // the needle's HU profile kept for the review page
constexpr int kRing = 16;               // 22.5 degrees apart: 0.4 mm at 1 mm, where a voxel is wider

std::vector<Vec3> points_every(const std::vector<Pose>& poses, double step) {
  std::vector<Vec3> out;
  if (poses.empty()) return out;
  out.push_back(poses.front().p);
  for (std::size_t i = 1; i < poses.size(); ++i) {
    const Vec3 a = poses[i - 1].p, b = poses[i].p;
    const int n = std::max(1, int(std::ceil((b - a).norm() / step)));
    for (int q = 1; q <= n; ++q) out.push_back(a + (b - a) * (double(q) / n));
  }
  return out;
}

// World to continuous index for one grid, its matrix inverted once (Grid::to_index inverts it at
// every call, which was most of the check's time).
struct ToIndex {
  Mat3 inverse;
  Vec3 origin;
  explicit ToIndex(const Grid& g) : inverse(g.index_to_world_matrix().inverse()), origin(g.origin) {}
  Vec3 operator()(const Vec3& p) const { return inverse * (p - origin); }
};

// The ring's directions, kRing of them evenly round.
const std::array<std::pair<double, double>, kRing>& ring_angles() {
  static const auto table = [] {
    std::array<std::pair<double, double>, kRing> t{};
    for (int k = 0; k < kRing; ++k)
      t[std::size_t(k)] = {std::cos(2.0 * M_PI * k / kRing), std::sin(2.0 * M_PI * k / kRing)};
    return t;
  }();
  return table;
}

// The axis's HU and the highest over the axis and the ring round it, at each point.
struct Samples {
  std::vector<double> axis, most;
};

// Points outside the lungs (when given) are left out: the masks say what is there (the chest
// wall, the mediastinum), and the rules keep the paths off it or let them through the wall. A ring
// at each radius: with a margin, the contact ring and the one the margin adds, so that what the
// planner keeps passes lungplan-verify's ring (0 margin) too (the highest HU is not monotone in
// the radius: a thin structure can lie between two rings).
class RingSampler {
 public:
  RingSampler(const CtVolume& ct, std::vector<double> radii, const Mask* lungs, const CtBlocks* blocks,
              double threshold)
      : ct_(ct), radii_(std::move(radii)), lungs_(lungs), blocks_(blocks), threshold_(threshold), ct_index_(ct.grid) {
    widest_ = radii_.empty() ? 0.0 : *std::max_element(radii_.begin(), radii_.end());
    half_ = ct.grid.half_diagonal();
    hot_ = blocks && !blocks->hot.empty() && blocks->hot_hu == threshold;
    if (lungs) lung_index_.emplace(lungs->grid);
  }
  double axis(const Vec3& p) const { return ct_.interpolate(ct_index_(p)); }
  // The axis's HU at point i of pts and the highest HU counted there (the axis and the rings).
  std::pair<double, double> at(const std::vector<Vec3>& pts, std::size_t i) const {
    const Vec3 x = ct_index_(pts[i]);
    const double a = ct_.interpolate(x);
    double m = counted(pts[i]) ? a : -INFINITY;
    // No sample round it can reach the threshold: its ring is not needed (`most` is then the axis).
    if (blocks_ && blocks_->bound(ct_.grid, x, widest_) <= threshold_) return {a, m};
    const Vec3 t = (pts[std::min(i + 1, pts.size() - 1)] - pts[i == 0 ? 0 : i - 1]);
    const Vec3 dir = t.norm() > 1e-9 ? Vec3(t.normalized()) : Vec3::UnitZ();
    const Vec3 u = dir.unitOrthogonal(), v = dir.cross(u);
    for (const double radius : radii_)
      for (const auto& [c, sn] : ring_angles()) {
        const Vec3 q = pts[i] + radius * (c * u + sn * v);
        const double h = ct_.interpolate(ct_index_(q));
        if (h > m && counted(q)) m = h;
      }
    return {a, m};
  }
  // Whether a counted sample at point i of pts (the axis or a ring) reads above the threshold:
  // at's verdict alone, the rings stepped in index space and stopped at the first sample that does.
  //
  // A sample reads above the threshold only if a voxel of its cell does, within a voxel diagonal
  // (2 half) of it: a ring of radius r round a point is clear where the point lies farther than
  // r + 2 half from any such voxel (clear_run), and one sample where its cell's lowest corner lies
  // farther than 2 half.
  bool over(const std::vector<Vec3>& pts, std::size_t i) const {
    const Vec3 x = ct_index_(pts[i]);
    if (may_be_over(x) && hu(x) > threshold_ && counted(pts[i])) return true;
    if (!hot_ && blocks_ && blocks_->bound(ct_.grid, x, widest_) <= threshold_) return false;
    const Vec3 t = (pts[std::min(i + 1, pts.size() - 1)] - pts[i == 0 ? 0 : i - 1]);
    const Vec3 dir = t.norm() > 1e-9 ? Vec3(t.normalized()) : Vec3::UnitZ();
    const Vec3 u = dir.unitOrthogonal(), v = dir.cross(u);
    const Vec3 iu = ct_index_.inverse * u, iv = ct_index_.inverse * v;
    for (const double radius : radii_)
      for (const auto& [c, sn] : ring_angles()) {
        const Vec3 xq = x + radius * (c * iu + sn * iv);
        if (may_be_over(xq) && hu(xq) > threshold_ && counted(pts[i] + radius * (c * u + sn * v))) return true;
      }
    return false;
  }
  // How many points from i on (at most kStepMm apart) are certainly clear: their rings lie farther
  // than a voxel diagonal from any voxel above the threshold. 0 when point i is not.
  std::size_t clear_run(const std::vector<Vec3>& pts, std::size_t i) const {
    if (!hot_) return 0;
    const Vec3 x = ct_index_(pts[i]);
    const std::int64_t a = round_down(x[0] + 0.5), b = round_down(x[1] + 0.5), c = round_down(x[2] + 0.5);
    const double off = (pts[i] - ct_.grid.to_world(a, b, c)).norm();
    const double spare = blocks_->hot_distance(a, b, c) - off - (widest_ + 2 * half_);
    return spare > 0 ? std::size_t(std::ceil(spare / kStepMm)) : 0;
  }
  Samples all(const std::vector<Vec3>& pts) const {
    Samples s;
    for (std::size_t i = 0; i < pts.size(); ++i) {
      const auto [a, m] = at(pts, i);
      s.axis.push_back(a);
      s.most.push_back(m);
    }
    return s;
  }

 private:
  // The CT's trilinear HU at a continuous index: CtVolume::interpolate, its corners read by
  // stride away from the grid's edge (where it holds the edge values, as interpolate does).
  double hu(const Vec3& x) const {
    const Index3& n = ct_.grid.size;
    const double fi = std::floor(x[0]), fj = std::floor(x[1]), fk = std::floor(x[2]);
    if (!(fi >= 0 && fj >= 0 && fk >= 0 && fi < double(n[0] - 1) && fj < double(n[1] - 1) && fk < double(n[2] - 1)))
      return ct_.interpolate(x);
    const std::int64_t sj = n[0], sk = n[0] * n[1];
    const std::int16_t* c = &ct_.data[std::size_t(std::int64_t(fi) + sj * std::int64_t(fj) + sk * std::int64_t(fk))];
    const double ax = x[0] - fi, ay = x[1] - fj, az = x[2] - fk;
    const double y0 = (1 - ay) * ((1 - ax) * c[0] + ax * c[1]) + ay * ((1 - ax) * c[sj] + ax * c[sj + 1]);
    const double y1 =
        (1 - ay) * ((1 - ax) * c[sk] + ax * c[sk + 1]) + ay * ((1 - ax) * c[sk + sj] + ax * c[sk + sj + 1]);
    return (1 - az) * y0 + az * y1;
  }
  static std::int64_t round_down(double v) {
    const auto t = std::int64_t(v);
    return double(t) > v ? t - 1 : t;
  }
  // Whether the sample at continuous index x can read above the threshold (without the distances,
  // always): a voxel of its cell, each within a voxel diagonal of the cell's lowest corner, does.
  bool may_be_over(const Vec3& x) const {
    return !hot_ || blocks_->hot_distance(round_down(x[0]), round_down(x[1]), round_down(x[2])) <= 2 * half_;
  }
  bool counted(const Vec3& p) const {
    if (!lungs_) return true;
    const Vec3 c = (*lung_index_)(p);
    const std::int64_t i = std::llround(c.x()), j = std::llround(c.y()), k = std::llround(c.z());
    return lungs_->grid.contains(i, j, k) && (*lungs_)(i, j, k) != 0;
  }
  const CtVolume& ct_;
  std::vector<double> radii_;
  const Mask* lungs_;
  const CtBlocks* blocks_;
  double threshold_, widest_ = 0, half_ = 0;
  bool hot_ = false;  // the blocks hold distances to this threshold's voxels
  ToIndex ct_index_;
  std::optional<ToIndex> lung_index_;
};

// The first stretch of kMinRunSamples or more flagged samples above the threshold: a violation
// naming the instrument, its length, the highest HU and where it starts. The highest HU of the
// samples not exempt goes to `highest`.
void first_run(const std::vector<Vec3>& pts, const Samples& s, const std::vector<bool>& exempt, double threshold,
               const std::string& what, CtVerdict& out, double& highest) {
  highest = -INFINITY;
  int run = 0;
  std::size_t start = 0;
  double run_max = -INFINITY;
  bool reported = false;
  for (std::size_t i = 0; i <= pts.size(); ++i) {
    const bool above = i < pts.size() && !exempt[i] && s.most[i] > threshold;
    if (i < pts.size() && !exempt[i]) highest = std::max(highest, s.most[i]);
    if (above) {
      if (run == 0) start = i, run_max = -INFINITY;
      ++run;
      run_max = std::max(run_max, s.most[i]);
      continue;
    }
    if (run >= kMinRunSamples && !reported) {
      reported = true;
      out.violations.push_back("the CT shows soft tissue on the " + what + "'s path at " + point_text(pts[start]) +
                               ": up to " + message_number(run_max) + " HU over " + message_number(run * kStepMm) +
                               " mm, above the scan's soft-tissue threshold " + message_number(threshold) +
                               " HU (a vessel or an airway wall no mask holds)");
    }
    run = 0;
  }
}

}  // namespace

// The scan's soft-tissue threshold over the masks' parenchyma (obstacles free) and the vessels'
// cores, the CT resampled onto the masks' grid by nearest neighbour when it lies on another.
TissueStats tissue_stats_on(const CtVolume& ct, const Mask& lungs, const Mask& obstacles, const Mask& vessels) {
  if (ct.grid.same_as(lungs.grid)) return tissue_stats(ct, lungs, &obstacles, &vessels);
  CtVolume on(lungs.grid, -1000);
  for (std::size_t n = 0; n < on.data.size(); ++n) {
    const Index3 p = lungs.grid.unlinear(n);
    on.data[n] = ct.at_world(lungs.grid.to_world(p[0], p[1], p[2]), -1000);
  }
  return tissue_stats(on, lungs, &obstacles, &vessels);
}

// Whether a point lies within the wall allowance of the lumen (airway_wall_mm and `radius` from a
// lumen voxel's centre): the wall there is its airway's, which the lumen accounts for. Asked only
// where a sample reads above the threshold (elsewhere there is nothing to exempt): the search
// visits some thousand voxels a point.
bool near_lumen(const Vec3& p, const CtCheckInputs& in, double radius) {
  if (!in.airways) return false;
  const Grid& ag = in.airways->grid;
  const double allowance = in.airway_wall_mm + radius;
  std::int64_t r[3];
  for (int d = 0; d < 3; ++d) r[d] = std::int64_t(std::ceil(allowance / ag.spacing[d])) + 1;
  const Vec3 c = ag.to_index(p);
  const std::int64_t ci = std::llround(c.x()), cj = std::llround(c.y()), ck = std::llround(c.z());
  for (std::int64_t k = ck - r[2]; k <= ck + r[2]; ++k)
    for (std::int64_t j = cj - r[1]; j <= cj + r[1]; ++j)
      for (std::int64_t q = ci - r[0]; q <= ci + r[0]; ++q)
        if (ag.contains(q, j, k) && (*in.airways)(q, j, k) && (ag.to_world(q, j, k) - p).norm() <= allowance)
          return true;
  return false;
}

std::vector<bool> near_lumen(const std::vector<Vec3>& pts, const CtCheckInputs& in, double radius, const Samples& s,
                             double threshold) {
  std::vector<bool> out(pts.size(), false);
  for (std::size_t i = 0; i < pts.size(); ++i) out[i] = s.most[i] > threshold && near_lumen(pts[i], in, radius);
  return out;
}

namespace {

std::shared_ptr<CtBlocks> block_maxima(const CtVolume& ct) {
  constexpr std::int64_t kSide = CtBlocks::kSide;
  auto b = std::make_shared<CtBlocks>();
  const Index3& n = ct.grid.size;
  for (std::size_t d = 0; d < 3; ++d) b->size[d] = (n[d] + kSide - 1) / kSide;
  b->max.assign(std::size_t(b->size[0] * b->size[1] * b->size[2]), std::numeric_limits<std::int16_t>::min());
  for (std::int64_t k = 0; k < n[2]; ++k)
    for (std::int64_t j = 0; j < n[1]; ++j) {
      const std::int16_t* row = &ct(0, j, k);
      std::int16_t* out = &b->max[std::size_t((k / kSide * b->size[1] + j / kSide) * b->size[0])];
      for (std::int64_t i = 0; i < n[0]; ++i) out[i / kSide] = std::max(out[i / kSide], row[i]);
    }
  return b;
}

}  // namespace

std::shared_ptr<const CtBlocks> CtBlocks::build(const CtVolume& ct) { return block_maxima(ct); }

std::shared_ptr<const CtBlocks> CtBlocks::build(const CtVolume& ct, double threshold_hu, const Mask& lungs,
                                                std::int64_t slab) {
  const std::shared_ptr<CtBlocks> made = block_maxima(ct);
  CtBlocks& b = *made;
  const Box in_lungs = bounding_box(lungs);
  if (in_lungs.empty()) return made;
  // The lungs' box on the CT's grid, from its corners.
  Vec3 lo = Vec3::Constant(INFINITY), hi = Vec3::Constant(-INFINITY);
  for (int c = 0; c < 8; ++c) {
    const Vec3 x = ct.grid.to_index(lungs.grid.to_world(c & 1 ? in_lungs.hi[0] : in_lungs.lo[0],
                                                        c & 2 ? in_lungs.hi[1] : in_lungs.lo[1],
                                                        c & 4 ? in_lungs.hi[2] : in_lungs.lo[2]));
    lo = lo.cwiseMin(x), hi = hi.cwiseMax(x);
  }
  // The distances are kept over that box and a cap round it, and computed a slab of slices at a
  // time, each with a cap of voxels round it: a voxel above the threshold beyond lies more than a
  // cap from every voxel kept, so the distance capped is exact, and one slab's floats are held.
  Box trusted;
  Index3 halo{0, 0, 0};
  for (std::size_t d = 0; d < 3; ++d) {
    const std::int64_t last = ct.grid.size[d] - 1;
    halo[d] = std::int64_t(std::ceil(kHotCapMm / ct.grid.spacing[int(d)])) + 1;
    // (rounding of the corners' mapping aside)
    const std::int64_t a = std::int64_t(std::floor(lo[int(d)] + 1e-6)), z = std::int64_t(std::ceil(hi[int(d)] - 1e-6));
    trusted.lo[d] = std::clamp<std::int64_t>(a - halo[d], 0, last);
    trusted.hi[d] = std::clamp<std::int64_t>(z + halo[d], 0, last);
  }
  if (trusted.empty() || slab < 1) return made;
  b.hot_hu = threshold_hu;
  b.hot_lo = trusted.lo;
  for (std::size_t d = 0; d < 3; ++d) b.hot_size[d] = trusted.hi[d] - trusted.lo[d] + 1;
  b.hot.assign(std::size_t(b.hot_size[0] * b.hot_size[1] * b.hot_size[2]), 0);
  const double most = std::floor(kHotCapMm / kHotStepMm);
  for (std::int64_t z0 = trusted.lo[2]; z0 <= trusted.hi[2]; z0 += slab) {
    const std::int64_t z1 = std::min(z0 + slab - 1, trusted.hi[2]);
    Box part;
    for (std::size_t d = 0; d < 3; ++d) {
      const std::int64_t from = d == 2 ? z0 : trusted.lo[d], to = d == 2 ? z1 : trusted.hi[d];
      part.lo[d] = std::max<std::int64_t>(from - halo[d], 0);
      part.hi[d] = std::min<std::int64_t>(to + halo[d], ct.grid.size[d] - 1);
    }
    Mask above(crop_grid(ct.grid, part), 0);
    for (std::int64_t k = 0; k < above.grid.size[2]; ++k)
      for (std::int64_t j = 0; j < above.grid.size[1]; ++j) {
        const std::int16_t* row = &ct(part.lo[0], part.lo[1] + j, part.lo[2] + k);
        std::uint8_t* out = &above(0, j, k);
        for (std::int64_t i = 0; i < above.grid.size[0]; ++i) out[i] = double(row[i]) > threshold_hu;
      }
    const FloatVolume dist = distance_transform(above);
    for (std::int64_t k = z0; k <= z1; ++k)
      for (std::int64_t j = trusted.lo[1]; j <= trusted.hi[1]; ++j)
        for (std::int64_t i = trusted.lo[0]; i <= trusted.hi[0]; ++i) {
          const float mm = dist(i - part.lo[0], j - part.lo[1], k - part.lo[2]);
          b.hot[std::size_t(((k - trusted.lo[2]) * b.hot_size[1] + j - trusted.lo[1]) * b.hot_size[0] + i -
                            trusted.lo[0])] = std::uint8_t(std::min(most, std::floor(double(mm) / kHotStepMm)));
        }
  }
  return made;
}

double CtBlocks::bound(const Grid& g, const Vec3& x, double radius) const {
  std::int64_t lo[3], hi[3];
  for (int d = 0; d < 3; ++d) {
    // A world step of r moves index d by at most r over its spacing; a sample reads the voxels at
    // the floor of its index and one beyond, held at the grid's edge.
    const double r = radius / g.spacing[d];
    const std::int64_t last = g.size[std::size_t(d)] - 1;
    if (!std::isfinite(x[d])) return INFINITY;
    lo[d] = std::clamp<std::int64_t>(std::int64_t(std::floor(x[d] - r)), 0, last) / kSide;
    hi[d] = std::clamp<std::int64_t>(std::int64_t(std::floor(x[d] + r)) + 1, 0, last) / kSide;
  }
  std::int16_t m = std::numeric_limits<std::int16_t>::min();
  for (std::int64_t k = lo[2]; k <= hi[2]; ++k)
    for (std::int64_t j = lo[1]; j <= hi[1]; ++j)
      for (std::int64_t i = lo[0]; i <= hi[0]; ++i) m = std::max(m, max[std::size_t((k * size[1] + j) * size[0] + i)]);
  return double(m);
}

namespace {

// The rings' radii round an instrument of `radius`: the contact ring, and the margin's beyond it.
std::vector<double> ring_radii(const CtCheckInputs& in, double radius, double half) {
  return in.margin_mm > 0 ? std::vector<double>{radius + half, radius + half + in.margin_mm}
                          : std::vector<double>{radius + half};
}

}  // namespace

// Long because it walks both instruments, each with its own exemptions (the target's tissue and a
// given start for the needle, the wall it pierces for the tube), and keeps the needle's profile.
CtVerdict check_ct(const Plan& plan, const CtCheckInputs& in) {
  CtVerdict out;
  if (!in.ct || in.ct->empty()) throw_internal("check_ct without a CT");
  const CtVolume& ct = *in.ct;
  // The ring at the instrument's radius and half the CT voxel's diagonal: the contact rule the
  // checker holds a path to against the masks (a voxel's tissue reaches that far from its centre);
  // with a margin, a second ring that much farther out. The exemptions (an airway's wall) take the
  // contact ring alone, so that a margin never exempts more.
  const double half = ct.grid.half_diagonal(), t = in.tissue.threshold_hu;
  const auto rings = [&](double radius) { return ring_radii(in, radius, half); };
  json m = {{"threshold_hu", t}, {"parenchyma_hu", in.tissue.parenchyma_hu}, {"soft_hu", in.tissue.soft_hu}};
  // The needle.
  const std::vector<Vec3> needle = points_every(plan.needle, kStepMm);
  const Samples ns = RingSampler(ct, rings(in.needle_radius_mm), in.lungs, in.blocks, t).all(needle);
  std::vector<bool> exempt(needle.size(), false);
  if (!needle.empty() && ns.axis.back() > t) {
    std::size_t j = needle.size();
    while (j > 0 && ns.axis[j - 1] > t) --j;
    const std::size_t rim = std::size_t(std::llround(kRimMm / kStepMm));
    for (std::size_t i = j > rim ? j - rim : 0; i < needle.size(); ++i) exempt[i] = true;
    m["needle_target_tissue_mm"] = double(needle.size() - j) * kStepMm;
  }
  if (const double waived = plan.start_clearance_waived_mm(); waived > 0)
    for (std::size_t i = 0; i < needle.size(); ++i)
      if ((needle[i] - needle.front()).norm() <= waived) exempt[i] = true;
  // A segmented airway's wall: its lumen keeps the needle clear of it by the masks' rule.
  const std::vector<bool> wall = near_lumen(needle, in, in.needle_radius_mm + half, ns, t);
  for (std::size_t i = 0; i < needle.size(); ++i) exempt[i] = exempt[i] || wall[i];
  double highest = -INFINITY;
  first_run(needle, ns, exempt, t, "needle", out, highest);
  m["needle_max_hu"] = std::isfinite(highest) ? highest : t;
  json profile = json::array();
  const std::size_t every = std::size_t(std::llround(kProfileStepMm / kStepMm));
  for (std::size_t i = 0; i < needle.size(); i += every) profile.push_back(int(std::lround(ns.axis[i])));
  m["needle_hu"] = profile;
  m["profile_step_mm"] = kProfileStepMm;
  // The tube, outside the lumen and beyond the wall it pierces.
  if (!plan.tube.empty()) {
    const std::vector<Vec3> tube = points_every(plan.tube, kStepMm);
    const Samples ts = RingSampler(ct, rings(in.tube_radius_mm), in.lungs, in.blocks, t).all(tube);
    const std::vector<bool> pierced = near_lumen(tube, in, in.tube_radius_mm + half, ts, t);
    first_run(tube, ts, pierced, t, "tube", out, highest);
    m["tube_max_hu"] = std::isfinite(highest) ? highest : t;
  }
  out.measures["ct"] = m;
  return out;
}

// check_ct's verdict alone, sampled in order and stopped at the first sample that is a violation
// there (one suffices: kMinRunSamples is 1): the same exemptions, decided point by point.
bool ct_clear(const Plan& plan, const CtCheckInputs& in) {
  static_assert(kMinRunSamples == 1, "ct_clear stops at the first flagged sample");
  if (!in.ct || in.ct->empty()) throw_internal("ct_clear without a CT");
  const CtVolume& ct = *in.ct;
  const double half = ct.grid.half_diagonal(), t = in.tissue.threshold_hu;
  const std::vector<Vec3> needle = points_every(plan.needle, kStepMm);
  const RingSampler ns(ct, ring_radii(in, in.needle_radius_mm, half), in.lungs, in.blocks, t);
  // The target's tissue: the last stretch whose axis reads above the threshold, and the rim before.
  std::size_t exempt_from = needle.size();
  if (!needle.empty() && ns.axis(needle.back()) > t) {
    std::size_t j = needle.size();
    while (j > 0 && ns.axis(needle[j - 1]) > t) --j;
    const std::size_t rim = std::size_t(std::llround(kRimMm / kStepMm));
    exempt_from = j > rim ? j - rim : 0;
  }
  const double waived = plan.start_clearance_waived_mm();
  for (std::size_t i = 0; i < exempt_from; ++i) {
    if (const std::size_t run = ns.clear_run(needle, i); run > 0) {
      i += run - 1;
      continue;
    }
    if (waived > 0 && (needle[i] - needle.front()).norm() <= waived) continue;
    if (ns.over(needle, i) && !near_lumen(needle[i], in, in.needle_radius_mm + half)) return false;
  }
  if (!plan.tube.empty()) {
    const std::vector<Vec3> tube = points_every(plan.tube, kStepMm);
    const RingSampler ts(ct, ring_radii(in, in.tube_radius_mm, half), in.lungs, in.blocks, t);
    for (std::size_t i = 0; i < tube.size(); ++i) {
      if (const std::size_t run = ts.clear_run(tube, i); run > 0) {
        i += run - 1;
        continue;
      }
      if (ts.over(tube, i) && !near_lumen(tube[i], in, in.tube_radius_mm + half)) return false;
    }
  }
  return true;
}

}  // namespace lungplan::planner
