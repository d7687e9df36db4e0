// Tip tracking: each end of the airway tree is followed on through the CT, half a millimetre at a
// time, while a lumen shows there. Region growing asks of each voxel whether it is dark enough; a
// bronchus under 1.5 mm wide in a noisy scan is not, voxel by voxel (its core is only 13-40 HU
// darker than the parenchyma under about 50 HU of noise). Averaged over a disc across the branch
// and over 3 mm along it, it is: the disc's mean is compared with the median of a ring around it.
// A track ends where its lumen does (a change point of the contrast), and goes on past a short gap
// where a bronchus narrows or passes under a vessel, if the lumen shows clearly beyond.
#include <algorithm>
#include <cmath>
#include <random>

#include "core/error.hpp"
#include "core/filters.hpp"
#include "core/morphology.hpp"
#include "core/progress.hpp"
#include "core/stats.hpp"
#include "core/tree.hpp"
#include "segmentation/internal.hpp"
#include "skeleton/thinning.hpp"
#include "skeleton/tree_builder.hpp"

namespace lungplan::segmentation::detail {

namespace {

constexpr double kStepMm = 0.5;              // along the branch
constexpr int kWindowSteps = 6;              // the contrast is averaged over the last 3 mm
constexpr double kMaxTrackMm = 40.0;         // a track goes no further
constexpr double kMaxTipRadiusMm = 2.5;      // wider ends stop for another reason (mucus, tissue)
constexpr double kMinCoreRadiusMm = 0.45;    // the disc sampled across the branch
constexpr double kCoreRadiusFactor = 0.5;    // of the tip's radius
constexpr double kPaintRadiusFactor = 0.75;  // a track is added as a tube 3/4 of the tip's radius
constexpr double kRingGapMm = 0.6;           // the ring starts this far outside the disc
constexpr double kRingWidthMm = 1.0;
constexpr double kSearchMm = 0.4;         // the centre is sought this far to each side
constexpr double kDirectionMemory = 0.7;  // new direction: 0.7 old + 0.3 the step just made
constexpr double kTipDirectionMm = 3.0;   // the tip's direction over its last 3 mm
constexpr double kTrackTissueHu = -650;   // a disc brighter than this is tissue: stop
constexpr double kNoiseFactor = 1.2;      // the contrast at least 1.2 sigma of the voxel noise
constexpr int kAngles = 12;
// The threshold's null: tracks started in parenchyma away from every airway, in random directions,
// with the real tips' radii. Their first window's mean contrast is what noise and texture alone
// give a track that seeks the darkest path; a branch is followed only while its window beats the
// null's 95th percentile (and the configured floor). Correlated noise and parenchymal texture raise
// that percentile over the voxel sigma's 1.2 times, which counted independent voxels.
constexpr int kNullTracks = 600;
constexpr int kNullTries = 60;            // random draws per null track at most
constexpr double kNullClearanceMm = 6.0;  // a null start has only non-airway lung this near (box):
                                          // its ring and search never reach the tree or the chest wall
constexpr int kMinNullTracks = 100;       // fewer (a small lung): no null threshold
constexpr double kNullQuantile = 0.95;
constexpr std::uint32_t kNullSeed = 43;  // fixed: the same CT gives the same threshold
// Pruning: a branch thinner than kPruneMaxRadiusMm whose disc-ring contrast, averaged along its
// centreline, is below the tracking threshold does not behave like a bronchus (a dark core inside a
// wall) over its length: on the 60 HU, 1 mm-grain renders of Med-MPD P1 and P5 such branches are 2
// to 8 % of the true thin branches' length and 36 to 40 % of the false ones' (noise the refinement
// grew). A subtree mostly of such branches is erased before the tips are tracked (weak_branches).
constexpr double kPruneMaxRadiusMm = 1.5;
constexpr double kPruneWeakShare = 0.5;  // of a subtree's length weak: a bush, not a bronchus
constexpr int kPruneMinPoints = 3;       // fewer centreline points past the parent's radius: not judged
// Bridging (follow_bridged): where a track fades, gaps of 1, 2 and 3 mm straight on are tried,
// three times at most per track. Beyond a gap every window of the first 6 mm must beat the
// threshold by as much as the null's 99th percentile beats its 95th (three gaps are tried where a
// tip is tried once).
constexpr double kBridgeGapsMm[] = {1.0, 2.0, 3.0};
constexpr int kMaxBridges = 3;
constexpr int kBridgeCheckSteps = 2 * kWindowSteps;
constexpr int kSmoothSteps = 2;   // a track's points are averaged over 1 mm each way before painting
constexpr int kBorderVoxels = 2;  // thinning needs background around the mask

struct Sampler {
  const CtVolume& ct;
  Mat3 to_index;
  Vec3 origin;
  Sampler(const CtVolume& v) : ct(v), to_index(v.grid.index_to_world_matrix().inverse()), origin(v.grid.origin) {}
  // Trilinear HU at a world point; outside the volume's voxel centres reads as tissue.
  double operator()(const Vec3& world) const {
    const Vec3 c = to_index * (world - origin);
    const Grid& g = ct.grid;
    for (int a = 0; a < 3; ++a)
      if (c[a] < 0 || std::floor(c[a]) + 1 >= double(g.size[std::size_t(a)])) return 0.0;
    return ct.interpolate(c);
  }
};

struct Plane {
  Vec3 u, v;
  explicit Plane(const Vec3& d) {
    const Vec3 a = std::abs(d.x()) < 0.9 ? Vec3(1, 0, 0) : Vec3(0, 1, 0);
    u = d.cross(a).normalized();
    v = d.cross(u);
  }
  Vec3 at(const Vec3& q, double radius, int angle) const {
    const double t = 2.0 * M_PI * angle / kAngles;
    return q + radius * (std::cos(t) * u + std::sin(t) * v);
  }
};

// Mean HU over a disc (its centre and two rings of points).
double disc_mean(const Sampler& hu, const Plane& p, const Vec3& q, double radius) {
  double sum = hu(q);
  for (int ring = 1; ring <= 2; ++ring)
    for (int a = 0; a < kAngles; ++a) sum += hu(p.at(q, radius * ring / 2.0, a));
  return sum / (1 + 2 * kAngles);
}

// Median HU over a ring around the disc: a vessel crossing it moves a median little.
double ring_median(const Sampler& hu, const Plane& p, const Vec3& q, double inner) {
  std::vector<double> v;
  for (int ring = 0; ring < 3; ++ring)
    for (int a = 0; a < kAngles; ++a) v.push_back(hu(p.at(q, inner + kRingWidthMm * ring / 2.0, a)));
  return upper_median(v);
}

struct Tip {
  Vec3 position, direction;
  double radius;
};

// The ends of the tree's branches, but those `removed`: a branch whose children are all removed
// ends there.
std::vector<Tip> tree_tips(const Tree& tree, const std::vector<char>& removed) {
  const auto kids = tree.children();
  std::vector<Tip> tips;
  for (std::size_t e = 0; e < tree.edges.size(); ++e) {
    const TreeEdge& edge = tree.edges[e];
    const bool end = std::all_of(kids[e].begin(), kids[e].end(), [&](int k) { return removed[std::size_t(k)] != 0; });
    if (removed[e] || !end || edge.parent < 0 || edge.centreline.size() < 2) continue;
    const auto& c = edge.centreline;
    std::size_t back = c.size() - 2;
    double along = 0;
    while (back > 0 && along < kTipDirectionMm) {
      along += (c[back + 1] - c[back]).norm();
      if (along < kTipDirectionMm) --back;
    }
    const Vec3 d = c.back() - c[back];
    if (d.norm() < 1e-6) continue;
    std::vector<double> r(
        edge.radius_profile.end() - std::min<std::ptrdiff_t>(5, std::ptrdiff_t(edge.radius_profile.size())),
        edge.radius_profile.end());
    double radius = edge.radius_mm;
    if (!r.empty()) radius = upper_median(r);
    if (radius <= kMaxTipRadiusMm) tips.push_back({c.back(), d.normalized(), radius});
  }
  return tips;
}

// The radius of the disc sampled across a tip's branch, and of the tube a track is painted as.
double core_radius(const Tip& tip) { return std::max(kMinCoreRadiusMm, kCoreRadiusFactor * tip.radius); }
double paint_radius(const Tip& tip) { return std::max(core_radius(tip), kPaintRadiusFactor * tip.radius); }

struct Track {
  std::vector<Vec3> points;       // those that show a lumen (none: no track)
  Vec3 direction = Vec3::Zero();  // at the end, over its last kTipDirectionMm
  bool faded = false;             // it ended where the lumen's contrast fell (not at tissue, a join, ...)
};

// The direction of a run of points over its last kTipDirectionMm (or all of it).
Vec3 end_direction(const std::vector<Vec3>& points, const Vec3& fallback) {
  if (points.size() < 2) return fallback;
  const std::size_t back = points.size() - 1 - std::min(points.size() - 1, std::size_t(kTipDirectionMm / kStepMm));
  const Vec3 d = points.back() - points[back];
  return d.norm() < 1e-6 ? fallback : d.normalized();
}

// One track from a tip: each window must show a lumen, its mean contrast at least `first_contrast`
// over the first kBridgeCheckSteps steps and `min_contrast` after. With `contrasts`, the disc-ring
// contrast of every step is also written there, and the track stops after `max_steps`.
Track follow(const Sampler& hu, const Mask& low_density, const Mask& airways, const Tip& tip, double min_contrast,
             double first_contrast, int max_steps = int(kMaxTrackMm / kStepMm),
             std::vector<double>* contrasts = nullptr) {
  const Grid& g = hu.ct.grid;
  const double disc = core_radius(tip);
  std::vector<Vec3> points;
  std::vector<double> contrast;
  Vec3 p = tip.position, d = tip.direction;
  bool left_tree = false;
  std::size_t passed = 0;  // steps taken when the last window passed
  bool faded = false;
  for (int step = 0; step < max_steps; ++step) {
    const Vec3 c = p + kStepMm * d;
    const Plane plane(d);
    double best = 1e9;
    Vec3 q = c;
    for (double a = -kSearchMm; a <= kSearchMm + 1e-9; a += kSearchMm)
      for (double b = -kSearchMm; b <= kSearchMm + 1e-9; b += kSearchMm) {
        const Vec3 x = c + a * plane.u + b * plane.v;
        const double m = disc_mean(hu, plane, x, disc);
        if (m < best) best = m, q = x;
      }
    if (best > kTrackTissueHu) break;
    const Index3 n = g.nearest_index(q);
    if (!g.contains(n[0], n[1], n[2]) || !low_density.data[g.linear(n[0], n[1], n[2])]) break;
    const bool in_tree = airways.data[g.linear(n[0], n[1], n[2])] != 0;
    if (in_tree && left_tree) return {points, end_direction(points, d), false};  // joined a branch: lumen led there
    left_tree = left_tree || !in_tree;
    contrast.push_back(ring_median(hu, plane, q, disc + kRingGapMm) - best);
    points.push_back(q);
    d = (kDirectionMemory * d + (1 - kDirectionMemory) * (q - p).normalized()).normalized();
    p = q;
    if (int(contrast.size()) >= kWindowSteps) {
      double mean = 0;
      for (int w = 1; w <= kWindowSteps; ++w) mean += contrast[contrast.size() - std::size_t(w)];
      if (mean / kWindowSteps < (int(contrast.size()) < kBridgeCheckSteps ? first_contrast : min_contrast)) {
        faded = passed > 0;
        break;
      }
      passed = contrast.size();
    }
  }
  if (contrasts) *contrasts = contrast;
  // The lumen ends within the last window that showed it or the one after: where the sum of the
  // steps' contrast above the threshold, from the start of that window, is highest (a change point:
  // every step before it gains, every step after it loses). None passed: no track.
  std::size_t keep = 0;
  if (passed > 0) {
    double sum = 0, best = 0;
    keep = passed - kWindowSteps;
    for (std::size_t k = passed - kWindowSteps; k < contrast.size(); ++k) {
      sum += contrast[k] - min_contrast;
      if (sum > best) best = sum, keep = k + 1;
    }
  }
  points.resize(keep);
  return {points, end_direction(points, d), faded};
}

// A bronchus passes under a vessel, or narrows below the scan's resolution, for a millimetre or
// two and shows again beyond. Where a track fades it is started again kBridgeGapsMm straight on
// (the first gap whose window beats `bridge_contrast`), at most kMaxBridges times; the gap is part
// of the track. `bridges` counts the gaps crossed.
std::vector<Vec3> follow_bridged(const Sampler& hu, const Mask& low_density, const Mask& airways, const Tip& tip,
                                 double min_contrast, double bridge_contrast, double tube_radius, int& bridges) {
  const Grid& g = airways.grid;
  Track t = follow(hu, low_density, airways, tip, min_contrast, min_contrast);
  std::vector<Vec3> all = t.points;
  for (int b = 0; b < kMaxBridges && t.faded && !all.empty(); ++b) {
    const Vec3 from = all.back(), d = t.direction;
    Track next;
    double gap = 0;
    for (double mm : kBridgeGapsMm) {
      const Index3 n = g.nearest_index(from + mm * d);
      if (!g.contains(n[0], n[1], n[2]) || !low_density.data[g.linear(n[0], n[1], n[2])]) break;
      next = follow(hu, low_density, airways, {from + mm * d, d, tip.radius}, min_contrast, bridge_contrast);
      gap = mm;
      if (!next.points.empty()) break;
    }
    if (next.points.empty() || kStepMm * double(all.size()) + gap > kMaxTrackMm) break;
    for (double mm = kStepMm; mm <= gap + 1e-9; mm += kStepMm) all.push_back(from + mm * d);
    all.insert(all.end(), next.points.begin(), next.points.end());
    t = next;
    ++bridges;
  }
  // Where the lumen faded, the tube painted along the track (`tube_radius`) should end there, not a
  // ball's radius past it: as many whole steps are dropped.
  if (t.faded) all.resize(all.size() - std::min(all.size(), std::size_t(tube_radius / kStepMm)));
  return all;
}

// A track's points averaged over kSmoothSteps to each side (fewer at its ends): each step's centre
// is the darkest of a 3 x 3 search and jitters by up to kSearchMm; the bronchus is smooth.
std::vector<Vec3> smoothed(const std::vector<Vec3>& track) {
  std::vector<Vec3> out(track.size());
  const auto n = std::ptrdiff_t(track.size());
  for (std::ptrdiff_t i = 0; i < n; ++i) {
    const std::ptrdiff_t h = std::min({std::ptrdiff_t(kSmoothSteps), i, n - 1 - i});
    Vec3 sum = Vec3::Zero();
    for (std::ptrdiff_t j = i - h; j <= i + h; ++j) sum += track[std::size_t(j)];
    out[std::size_t(i)] = sum / double(2 * h + 1);
  }
  return out;
}

// Calls f(i, j, k) for every voxel of the grid whose centre lies within `radius` of `centre`.
template <class F>
void for_each_voxel_within(const Grid& g, const Vec3& centre, double radius, F f) {
  Index3 r;
  for (int a = 0; a < 3; ++a) r[std::size_t(a)] = std::int64_t(std::ceil(radius / g.spacing[a]));
  const Index3 c = g.nearest_index(centre);
  for (std::int64_t k = c[2] - r[2]; k <= c[2] + r[2]; ++k)
    for (std::int64_t j = c[1] - r[1]; j <= c[1] + r[1]; ++j)
      for (std::int64_t i = c[0] - r[0]; i <= c[0] + r[0]; ++i)
        if (g.contains(i, j, k) && (g.to_world(i, j, k) - centre).norm() <= radius) f(i, j, k);
}

// A branch's lumen radius at centreline point i: its profile's, else its mean.
double radius_at(const TreeEdge& e, std::size_t i) {
  return i < e.radius_profile.size() ? e.radius_profile[i] : e.radius_mm;
}

// Sets the voxels of a tube along a track (its points `radius` wide) that lie in the low-density
// region: those within `radius` of each point, and a face-connected line of voxels through them,
// so that however thin, the tube is face-connected to the tree it leaves.
std::size_t paint(Mask& airways, const Mask& low_density, const Vec3& from, const std::vector<Vec3>& track,
                  double radius) {
  const Grid& g = airways.grid;
  std::size_t set = 0;
  auto mark = [&](std::int64_t i, std::int64_t j, std::int64_t k) {
    if (!g.contains(i, j, k)) return;
    const std::size_t n = g.linear(i, j, k);
    if (airways.data[n] || !low_density.data[n]) return;
    airways.data[n] = 1;
    ++set;
  };
  const double fine = 0.5 * g.spacing.minCoeff();
  Vec3 prev = from;
  Index3 line = g.nearest_index(from);
  for (const Vec3& next : track) {
    const int pieces = std::max(1, int(std::ceil((next - prev).norm() / fine)));
    for (int q = 1; q <= pieces; ++q) {
      const Index3 c = g.nearest_index(prev + (next - prev) * (double(q) / pieces));
      for (std::size_t a = 0; a < 3; ++a)  // one axis at a time: face neighbours
        while (line[a] != c[a]) {
          line[a] += line[a] < c[a] ? 1 : -1;
          mark(line[0], line[1], line[2]);
        }
    }
    for_each_voxel_within(g, next, radius, mark);
    prev = next;
  }
  return set;
}

// Whether every voxel within `clearance` (a box) of voxel c is low-density and none is airway.
bool clear_of(const Mask& airways, const Mask& low_density, const Index3& c, double clearance) {
  const Grid& g = airways.grid;
  Index3 r;
  for (int a = 0; a < 3; ++a) r[std::size_t(a)] = std::int64_t(std::ceil(clearance / g.spacing[a]));
  for (int a = 0; a < 3; ++a)
    if (c[a] - r[a] < 0 || c[a] + r[a] >= g.size[a]) return false;
  for (std::int64_t k = c[2] - r[2]; k <= c[2] + r[2]; ++k)
    for (std::int64_t j = c[1] - r[1]; j <= c[1] + r[1]; ++j)
      for (std::int64_t i = c[0] - r[0]; i <= c[0] + r[0]; ++i)
        if (const std::size_t n = g.linear(i, j, k); airways.data[n] || !low_density.data[n]) return false;
  return true;
}

struct Null {
  double threshold = 0;      // its kNullQuantile of the first window's mean contrast
  double bridge_margin = 0;  // from that to its 99th percentile (see null_contrast)
  int tracks = 0;            // how many were started
};

// The null (see kNullTracks); its figures are 0 when fewer than kMinNullTracks could be started.
// The bridges' margin comes from the null's median and kNullQuantile as if it were normal: its
// top few tracks may have met a real bronchus the tree does not hold yet.
Null null_contrast(const Sampler& hu, const Mask& low_density, const Mask& airways, const std::vector<Tip>& tips) {
  const Grid& g = airways.grid;
  std::mt19937 rng(kNullSeed);
  std::uniform_int_distribution<std::size_t> voxel(0, g.voxel_count() - 1);
  std::normal_distribution<double> normal(0.0, 1.0);
  std::vector<double> means;
  for (int t = 0; t < kNullTracks && !tips.empty(); ++t) {
    for (int attempt = 0; attempt < kNullTries; ++attempt) {
      const std::size_t n = voxel(rng);
      if (!low_density.data[n]) continue;
      const Index3 c = g.unlinear(n);
      if (!clear_of(airways, low_density, c, kNullClearanceMm)) continue;
      const Vec3 d(normal(rng), normal(rng), normal(rng));
      if (d.norm() < 1e-6) continue;
      const Tip tip{g.to_world(c[0], c[1], c[2]), d.normalized(), tips[std::size_t(t) % tips.size()].radius};
      std::vector<double> contrast;
      follow(hu, low_density, airways, tip, -1e9, -1e9, kWindowSteps, &contrast);
      if (int(contrast.size()) < kWindowSteps) continue;  // met tissue or left the lung: no window
      double mean = 0;
      for (double x : contrast) mean += x / kWindowSteps;
      means.push_back(mean);
      break;
    }
  }
  Null null;
  null.tracks = int(means.size());
  if (null.tracks < kMinNullTracks) return null;
  std::sort(means.begin(), means.end());
  const auto at = [&](double q) { return means[std::min(means.size() - 1, std::size_t(q * double(means.size())))]; };
  null.threshold = at(kNullQuantile);
  const double z_threshold = 1.6449, z_bridge = 2.3263;  // the normal's 95th and 99th percentiles
  null.bridge_margin = std::max(0.0, null.threshold - at(0.5)) * (z_bridge - z_threshold) / z_threshold;
  return null;
}

// The mean disc-ring contrast along a branch's centreline, from its parent's radius past its start
// (nearer, the ring meets the parent's lumen); `points` receives how many points counted.
double edge_contrast(const Sampler& hu, const Tree& tree, const TreeEdge& e, int& points) {
  const auto& c = e.centreline;
  const double skip = e.parent >= 0 ? tree.edges[std::size_t(e.parent)].radius_mm : 0.0;
  double along = 0, sum = 0;
  points = 0;
  for (std::size_t i = 0; i < c.size(); ++i) {
    if (i > 0) along += (c[i] - c[i - 1]).norm();
    if (along < skip) continue;
    const Vec3 d = c[std::min(c.size() - 1, i + 2)] - c[i >= 2 ? i - 2 : 0];
    if (d.norm() < 1e-6) continue;
    const Plane plane(d.normalized());
    const double disc = std::max(kMinCoreRadiusMm, kCoreRadiusFactor * radius_at(e, i));
    sum += ring_median(hu, plane, c[i], disc + kRingGapMm) - disc_mean(hu, plane, c[i], disc);
    ++points;
  }
  return points ? sum / points : 0.0;
}

// The branches to prune: a weak one (kPruneMaxRadiusMm) whose subtree is mostly weak
// (kPruneWeakShare of its length), and all of that subtree. A true bronchus a vessel crosses is weak
// there, but most of what lies below it is not; a noise bush may hold a strong-looking hair or two.
std::vector<char> weak_branches(const Sampler& hu, const Tree& tree, double min_contrast) {
  const auto kids = tree.children();
  const std::size_t n = tree.edges.size();
  std::vector<char> self(n, 0), judged(n, 1), weak(n, 0);
  std::vector<double> total(n, 0), weak_length(n, 0);
  for (const TreeEdge& e : tree.edges) {
    if (e.parent < 0 || e.radius_mm >= kPruneMaxRadiusMm) continue;
    int points = 0;
    const double contrast = edge_contrast(hu, tree, e, points);
    judged[std::size_t(e.id)] = points >= kPruneMinPoints;
    self[std::size_t(e.id)] = judged[std::size_t(e.id)] && contrast < min_contrast;
  }
  // Subtree lengths, children before parents (a post-order walk from the roots).
  std::vector<int> order, stack;
  for (const TreeEdge& e : tree.edges)
    if (e.parent < 0) stack.push_back(e.id);
  while (!stack.empty()) {
    const int q = stack.back();
    stack.pop_back();
    order.push_back(q);
    for (int k : kids[std::size_t(q)]) stack.push_back(k);
  }
  for (auto it = order.rbegin(); it != order.rend(); ++it) {
    const std::size_t u = std::size_t(*it);
    const double own = judged[u] ? tree.edges[u].length_mm() : 0.0;  // too short to judge: neutral
    total[u] = own;
    weak_length[u] = self[u] ? own : 0.0;
    for (int k : kids[u]) total[u] += total[std::size_t(k)], weak_length[u] += weak_length[std::size_t(k)];
  }
  // Top down: the first weak, mostly weak branch takes its subtree with it.
  for (int q : order) {
    const std::size_t u = std::size_t(q);
    const int p = tree.edges[u].parent;
    if ((p >= 0 && weak[std::size_t(p)]) || (self[u] && weak_length[u] >= kPruneWeakShare * total[u])) weak[u] = 1;
  }
  return weak;
}

// Erases the weak branches' lumen (within its radius and half a voxel of each centreline point
// past the parent's radius), then what no longer joins the tree; returns the voxels erased.
std::uint64_t erase_branches(Mask& airways, const Tree& tree, const std::vector<char>& weak) {
  const Grid& g = airways.grid;
  const double pad = 0.5 * g.spacing.maxCoeff();
  std::uint64_t erased = 0;
  for (const TreeEdge& e : tree.edges) {
    if (!weak[std::size_t(e.id)]) continue;
    const bool parent_kept = e.parent >= 0 && !weak[std::size_t(e.parent)];
    const double skip = parent_kept ? tree.edges[std::size_t(e.parent)].radius_mm : 0.0;
    double along = 0;
    for (std::size_t i = 0; i < e.centreline.size(); ++i) {
      if (i > 0) along += (e.centreline[i] - e.centreline[i - 1]).norm();
      if (along < skip) continue;
      for_each_voxel_within(g, e.centreline[i], radius_at(e, i) + pad,
                            [&](std::int64_t x, std::int64_t j, std::int64_t k) {
                              std::uint8_t& v = airways.data[g.linear(x, j, k)];
                              erased += v != 0;
                              v = 0;
                            });
    }
  }
  if (erased) {
    const std::uint64_t before = count_nonzero(airways);
    erased += before - keep_largest_component(airways, Connectivity::full26);
  }
  return erased;
}

}  // namespace

void track_airway_tips(const CtVolume& ct, const Mask& low_density, Mask& airways, const LumenStats& lumen,
                       const Settings& s, json& log) {
  Progress progress("airway tip tracking");
  const Grid& g = ct.grid;
  Box box = bounding_box(airways);
  if (box.empty()) return;
  box = box.grown(kBorderVoxels, g);
  const Mask part = crop(airways, box);
  json tree_report = json::object();
  Tree tree;
  try {
    tree = skeleton::build_tree(skeleton::thin(part, skeleton::ThinningMode::preserve), part, skeleton::Settings{},
                                tree_report);
  } catch (const Error& e) {
    log["airway_tracking"] = {{"skipped", std::string("no tree to track from: ") + e.what()}};
    return;
  }
  const Sampler hu(ct);
  const Null null = null_contrast(hu, low_density, airways, tree_tips(tree, std::vector<char>(tree.edges.size(), 0)));
  const double min_contrast = std::max({s.airway_track_contrast_hu, kNoiseFactor * lumen.noise_hu, null.threshold});
  const double bridge_contrast = min_contrast + null.bridge_margin;
  const std::vector<char> weak = weak_branches(hu, tree, min_contrast);
  const std::uint64_t pruned = erase_branches(airways, tree, weak);
  const std::vector<Tip> tips = tree_tips(tree, weak);
  // Every track is followed in the tree as it was (it may end where it joins it), then all are
  // added: no copy of the mask is needed.
  std::vector<std::vector<Vec3>> tracks(tips.size());
  int bridges = 0;
  for (std::size_t t = 0; t < tips.size(); ++t)
    tracks[t] = smoothed(follow_bridged(hu, low_density, airways, tips[t], min_contrast, bridge_contrast,
                                        paint_radius(tips[t]), bridges));
  std::size_t kept = 0, added = 0;
  double length = 0;
  for (std::size_t t = 0; t < tips.size(); ++t) {
    if (tracks[t].empty()) continue;
    ++kept;
    length += kStepMm * double(tracks[t].size());
    added += paint(airways, low_density, tips[t].position, tracks[t], paint_radius(tips[t]));
  }
  const double ml = g.voxel_volume_mm3() / 1000.0;
  log["airway_tracking"] = {{"tips", tips.size()},
                            {"tracks", kept},
                            {"length_mm", length},
                            {"min_contrast_hu", min_contrast},
                            {"null_contrast_hu", null.threshold},
                            {"null_tracks", null.tracks},
                            {"bridge_contrast_hu", bridge_contrast},
                            {"bridges", bridges},
                            {"pruned_branches", std::count(weak.begin(), weak.end(), char(1))},
                            {"pruned_ml", double(pruned) * ml},
                            {"added_ml", double(added) * ml}};
}

}  // namespace lungplan::segmentation::detail
