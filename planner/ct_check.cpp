#include "planner/ct_check.hpp"

#include <algorithm>
#include <cmath>

#include "core/error.hpp"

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

double hu_at(const CtVolume& ct, const Vec3& p) { return ct.interpolate(ct.grid.to_index(p)); }

// The axis's HU and the highest over the axis and the ring round it, at each point.
struct Samples {
  std::vector<double> axis, most;
};
// Points outside the lungs (when given) are left out: the masks say what is there (the chest
// wall, the mediastinum), and the rules keep the paths off it or let them through the wall. A ring
// at each radius: with a margin, the contact ring and the one the margin adds, so that what the
// planner keeps passes lungplan-verify's ring (0 margin) too (the highest HU is not monotone in
// the radius: a thin structure can lie between two rings).
Samples sample(const CtVolume& ct, const std::vector<Vec3>& pts, const std::vector<double>& radii, const Mask* lungs) {
  Samples s;
  const auto counted = [&](const Vec3& p) { return !lungs || lungs->at_world(p, 0) != 0; };
  for (std::size_t i = 0; i < pts.size(); ++i) {
    const Vec3 t = (pts[std::min(i + 1, pts.size() - 1)] - pts[i == 0 ? 0 : i - 1]);
    const Vec3 dir = t.norm() > 1e-9 ? Vec3(t.normalized()) : Vec3::UnitZ();
    const Vec3 u = dir.unitOrthogonal(), v = dir.cross(u);
    const double a = hu_at(ct, pts[i]);
    double m = counted(pts[i]) ? a : -INFINITY;
    for (const double radius : radii)
      for (int k = 0; k < kRing; ++k) {
        const double th = 2.0 * M_PI * k / kRing;
        const Vec3 q = pts[i] + radius * (std::cos(th) * u + std::sin(th) * v);
        if (counted(q)) m = std::max(m, hu_at(ct, q));
      }
    s.axis.push_back(a);
    s.most.push_back(m);
  }
  return s;
}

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

// Whether each point lies within the wall allowance of the lumen (airway_wall_mm and `radius`
// from a lumen voxel's centre): the wall there is its airway's, which the lumen accounts for.
std::vector<bool> near_lumen(const std::vector<Vec3>& pts, const CtCheckInputs& in, double radius) {
  std::vector<bool> out(pts.size(), false);
  if (!in.airways) return out;
  const Grid& ag = in.airways->grid;
  const double allowance = in.airway_wall_mm + radius;
  std::int64_t r[3];
  for (int d = 0; d < 3; ++d) r[d] = std::int64_t(std::ceil(allowance / ag.spacing[d])) + 1;
  for (std::size_t i = 0; i < pts.size(); ++i) {
    const Vec3 c = ag.to_index(pts[i]);
    const std::int64_t ci = std::llround(c.x()), cj = std::llround(c.y()), ck = std::llround(c.z());
    bool near = false;
    for (std::int64_t k = ck - r[2]; k <= ck + r[2] && !near; ++k)
      for (std::int64_t j = cj - r[1]; j <= cj + r[1] && !near; ++j)
        for (std::int64_t q = ci - r[0]; q <= ci + r[0] && !near; ++q)
          near = ag.contains(q, j, k) && (*in.airways)(q, j, k) && (ag.to_world(q, j, k) - pts[i]).norm() <= allowance;
    out[i] = near;
  }
  return out;
}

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
  const auto rings = [&](double radius) {
    return in.margin_mm > 0 ? std::vector<double>{radius + half, radius + half + in.margin_mm}
                            : std::vector<double>{radius + half};
  };
  json m = {{"threshold_hu", t}, {"parenchyma_hu", in.tissue.parenchyma_hu}, {"soft_hu", in.tissue.soft_hu}};
  // The needle.
  const std::vector<Vec3> needle = points_every(plan.needle, kStepMm);
  const Samples ns = sample(ct, needle, rings(in.needle_radius_mm), in.lungs);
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
  const std::vector<bool> wall = near_lumen(needle, in, in.needle_radius_mm + half);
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
    const Samples ts = sample(ct, tube, rings(in.tube_radius_mm), in.lungs);
    const std::vector<bool> pierced = near_lumen(tube, in, in.tube_radius_mm + half);
    first_run(tube, ts, pierced, t, "tube", out, highest);
    m["tube_max_hu"] = std::isfinite(highest) ? highest : t;
  }
  out.measures["ct"] = m;
  return out;
}

}  // namespace lungplan::planner
