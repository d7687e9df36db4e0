// Tip tracking: each end of the airway tree is followed on through the CT, half a millimetre at a
// time, while a lumen shows there. Region growing asks of each voxel whether it is dark enough; a
// bronchus under 1.5 mm wide in a noisy scan is not, voxel by voxel (its core is only 13-40 HU
// darker than the parenchyma under about 50 HU of noise). Averaged over a disc across the branch
// and over 3 mm along it, it is: the disc's mean is compared with the median of a ring around it.
#include <algorithm>
#include <cmath>

#include "core/error.hpp"
#include "core/filters.hpp"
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

std::vector<Tip> tree_tips(const Tree& tree) {
  const auto kids = tree.children();
  std::vector<Tip> tips;
  for (std::size_t e = 0; e < tree.edges.size(); ++e) {
    const TreeEdge& edge = tree.edges[e];
    if (!kids[e].empty() || edge.parent < 0 || edge.centreline.size() < 2) continue;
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

// The radius of the disc sampled across a tip's branch.
double core_radius(const Tip& tip) { return std::max(kMinCoreRadiusMm, kCoreRadiusFactor * tip.radius); }

// The points of one track that show a lumen (empty when none).
std::vector<Vec3> follow(const Sampler& hu, const Mask& low_density, const Mask& airways, const Tip& tip,
                         double min_contrast) {
  const Grid& g = hu.ct.grid;
  const double disc = core_radius(tip);
  std::vector<Vec3> points;
  std::vector<double> contrast;
  Vec3 p = tip.position, d = tip.direction;
  bool left_tree = false;
  for (int step = 0; step < int(kMaxTrackMm / kStepMm); ++step) {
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
    if (in_tree && left_tree) return points;  // joined another branch: what led there was lumen
    left_tree = left_tree || !in_tree;
    contrast.push_back(ring_median(hu, plane, q, disc + kRingGapMm) - best);
    points.push_back(q);
    d = (kDirectionMemory * d + (1 - kDirectionMemory) * (q - p).normalized()).normalized();
    p = q;
    if (int(contrast.size()) >= kWindowSteps) {
      double mean = 0;
      for (int w = 1; w <= kWindowSteps; ++w) mean += contrast[contrast.size() - std::size_t(w)];
      if (mean / kWindowSteps < min_contrast) break;
    }
  }
  // The last window is where the lumen faded: drop it.
  points.resize(points.size() > std::size_t(kWindowSteps) ? points.size() - kWindowSteps : 0);
  return points;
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
  Index3 r;
  for (int a = 0; a < 3; ++a) r[std::size_t(a)] = std::int64_t(std::ceil(radius / g.spacing[a]));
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
    const Index3 c = g.nearest_index(next);
    for (std::int64_t k = c[2] - r[2]; k <= c[2] + r[2]; ++k)
      for (std::int64_t j = c[1] - r[1]; j <= c[1] + r[1]; ++j)
        for (std::int64_t i = c[0] - r[0]; i <= c[0] + r[0]; ++i)
          if (g.contains(i, j, k) && (g.to_world(i, j, k) - next).norm() <= radius) mark(i, j, k);
    prev = next;
  }
  return set;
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
  const std::vector<Tip> tips = tree_tips(tree);
  const double min_contrast = std::max(s.airway_track_contrast_hu, kNoiseFactor * lumen.noise_hu);
  const Sampler hu(ct);
  // Every track is followed in the tree as it was (it may end where it joins it), then all are
  // added: no copy of the mask is needed.
  std::vector<std::vector<Vec3>> tracks(tips.size());
  for (std::size_t t = 0; t < tips.size(); ++t) tracks[t] = follow(hu, low_density, airways, tips[t], min_contrast);
  std::size_t kept = 0, added = 0;
  double length = 0;
  for (std::size_t t = 0; t < tips.size(); ++t) {
    if (tracks[t].empty()) continue;
    ++kept;
    length += kStepMm * double(tracks[t].size());
    added += paint(airways, low_density, tips[t].position, tracks[t],
                   std::max(core_radius(tips[t]), kPaintRadiusFactor * tips[t].radius));
  }
  log["airway_tracking"] = {{"tips", tips.size()},
                            {"tracks", kept},
                            {"length_mm", length},
                            {"min_contrast_hu", min_contrast},
                            {"added_ml", double(added) * g.voxel_volume_mm3() / 1000.0}};
}

}  // namespace lungplan::segmentation::detail
