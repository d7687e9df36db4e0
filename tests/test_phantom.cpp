// The phantom: determinism, realistic HU per tissue, and a truth tree with the promised shape.
#include <algorithm>
#include <cmath>
#include <map>

#include <gtest/gtest.h>

#include "core/morphology.hpp"
#include "core/parallel.hpp"
#include "phantom/eval.hpp"
#include "phantom/geometry.hpp"
#include "phantom/phantom.hpp"

using namespace lungplan;
using namespace lungplan::phantom;

namespace {

Settings small(std::int64_t seed) {
  Settings s;
  s.preset = phantom::Preset::small;
  s.seed = seed;
  return s;
}

const Rendered& small_rendered() {
  static const Rendered r = render(build_anatomy(small(1)));
  return r;
}

const Anatomy& full_anatomy() {
  static const Anatomy a = build_anatomy(Settings{});
  return a;
}

double median(std::vector<double> v) {
  std::nth_element(v.begin(), v.begin() + std::ptrdiff_t(v.size() / 2), v.end());
  return v[v.size() / 2];
}

// HU values of voxels of `label` at least `depth_mm` inside their region.
std::vector<double> hu_of(const Rendered& r, std::initializer_list<int> labels, double depth_mm) {
  Mask m(r.labels.grid, 0);
  for (std::size_t n = 0; n < m.data.size(); ++n)
    m.data[n] = std::find(labels.begin(), labels.end(), int(r.labels.data[n])) != labels.end();
  const Mask core = erode(m, depth_mm);
  std::vector<double> v;
  for (std::size_t n = 0; n < m.data.size(); ++n)
    if (core.data[n]) v.push_back(r.ct.data[n]);
  return v;
}

}  // namespace

TEST(Phantom, SameSeedSameVolumeAnyThreadCount) {
  const Rendered a = [&] {
    const ThreadLimit limit(1);
    return render(build_anatomy(small(5)));
  }();
  const Rendered b = [&] {
    const ThreadLimit limit(2);
    return render(build_anatomy(small(5)));
  }();
  EXPECT_EQ(a.ct.data, b.ct.data);
  EXPECT_EQ(a.labels.data, b.labels.data);
}

TEST(Phantom, DifferentSeedDifferentTree) {
  const Tree a = airway_truth_tree(build_anatomy(small(1)));
  const Tree b = airway_truth_tree(build_anatomy(small(2)));
  bool differs = a.edges.size() != b.edges.size();
  for (std::size_t e = 0; !differs && e < a.edges.size(); ++e)
    differs = (a.node(a.edges[e].end).position - b.node(b.edges[e].end).position).norm() > 0.5;
  EXPECT_TRUE(differs);
}

TEST(Phantom, TissueHounsfieldUnitsAreRealistic) {
  const Rendered& r = small_rendered();
  EXPECT_LT(median(hu_of(r, {kAir}, 6)), -980);
  EXPECT_NEAR(median(hu_of(r, {kFat}, 4)), -100, 20);
  EXPECT_NEAR(median(hu_of(r, {kSoftTissue}, 4)), 40, 20);
  EXPECT_NEAR(
      median(hu_of(r, {kParenchymaRUL, kParenchymaRUL + 1, kParenchymaRUL + 2, kParenchymaRUL + 3, kParenchymaRUL + 4},
                   4)),
      -850, 25);
  EXPECT_NEAR(median(hu_of(r, {kHeartVessels}, 4)), 40, 20);
  const auto bone = hu_of(r, {kBone}, 1.5);
  ASSERT_FALSE(bone.empty());
  const double mb = median(bone);
  EXPECT_GE(mb, 300);
  EXPECT_LE(mb, 1500);
  EXPECT_LE(*std::max_element(bone.begin(), bone.end()), 1700);
  // Scanner noise, measured in outside air far from the body (clipped at -1024 like a scanner).
  std::vector<double> corner;
  for (std::int64_t k = 80; k < 120; ++k)
    for (std::int64_t j = 0; j < 10; ++j)
      for (std::int64_t i = 0; i < 10; ++i) corner.push_back(r.ct(i, j, k));
  double mean = 0, var = 0;
  for (double v : corner) mean += v;
  mean /= double(corner.size());
  for (double v : corner) var += (v - mean) * (v - mean);
  const double sd = std::sqrt(var / double(corner.size()));
  EXPECT_GE(sd, 15);
  EXPECT_LE(sd, 40);
}

TEST(Phantom, FullSizeTreeHasTenGenerationsAndFiveHundredBranches) {
  const Anatomy& a = full_anatomy();
  EXPECT_EQ(a.grid.size, (Index3{512, 512, 350}));
  EXPECT_GE(a.stats.airway_generations, 10);
  EXPECT_GT(a.stats.airway_branches, 500);
  std::map<int, int> per_lobe;
  for (const auto& s : a.airways) per_lobe[s.lobe]++;
  for (int l = kRUL; l <= kLLL; ++l) EXPECT_GE(per_lobe[l], 20) << lobe_name(l);
  // The trachea is about 18 mm wide.
  EXPECT_NEAR(2 * a.airways.front().radius, 18.0, 0.5);
}

TEST(Phantom, EveryBranchLiesInsideItsLobe) {
  const Anatomy& a = full_anatomy();
  for (const auto& s : a.airways) {
    if (s.lobe == kNoLobe) continue;
    const double skip = s.parent >= 0 ? a.airways[std::size_t(s.parent)].radius : 0;
    const double len = (s.b - s.a).norm();
    for (double t = std::min(skip, 0.5 * len); t <= len; t += 0.5)
      ASSERT_EQ(a.lobe_of(s.a + (s.b - s.a) * (t / len)), s.lobe) << "airway " << s.id << " at " << t << " mm";
  }
}

TEST(Phantom, AirwaysAndVesselsDoNotIntersect) {
  const Anatomy& a = full_anatomy();
  int checked = 0;
  for (const auto* tree : {&a.arteries, &a.veins, &a.central_vessels})
    for (const auto& v : *tree)
      for (const auto& w : a.airways) {
        const double d = segment_segment_distance(v.a, v.b, w.a, w.b);
        ASSERT_GE(d, v.radius + w.radius + w.wall) << "vessel " << v.id << " touches airway " << w.id;
        ++checked;
      }
  EXPECT_GT(checked, 1000000);
}

TEST(Phantom, NodulesAreTargetsInsideTheLungs) {
  const Anatomy& a = full_anatomy();
  ASSERT_EQ(a.nodules.size(), 4u);
  for (const auto& n : a.nodules) {
    EXPECT_EQ(a.lobe_of(n.centre), n.lobe);
    EXPECT_GE(2 * n.radius, 5.0);
    EXPECT_LE(2 * n.radius, 20.0);
  }
}

// The scoring tool on the truth itself, then on the truth with one lobe's bronchi removed: the
// drop must be exactly the share of the truth tree that lies in that lobe.
TEST(Scoring, TruthIsPerfectAndARemovedLobeDropsByItsShare) {
  const Anatomy anatomy = build_anatomy(small(1));
  const Rendered& r = small_rendered();
  const Tree truth = airway_truth_tree(anatomy);
  Mask lumen(r.labels.grid, 0);
  for (std::size_t n = 0; n < lumen.data.size(); ++n) lumen.data[n] = r.labels.data[n] == kAirwayLumen;
  EXPECT_DOUBLE_EQ(dice(lumen, lumen), 1.0);
  const AirwayScore whole = score_airways(lumen, truth, lumen);
  EXPECT_DOUBLE_EQ(whole.td, 1.0);
  EXPECT_DOUBLE_EQ(whole.bd, 1.0);
  EXPECT_DOUBLE_EQ(whole.precision, 1.0);

  const int lobe = 5;  // LLL
  Mask damaged = lumen.clone();
  for (std::size_t n = 0; n < damaged.data.size(); ++n)
    if (r.lobes.data[n] == lobe) damaged.data[n] = 0;
  // What it should be: each centreline point weighs half of each segment next to it.
  double total = 0, kept = 0;
  int branches = 0, kept_branches = 0;
  for (const auto& e : truth.edges) {
    double t = 0, k = 0;
    for (std::size_t i = 0; i < e.centreline.size(); ++i) {
      double w = 0;
      if (i > 0) w += 0.5 * (e.centreline[i] - e.centreline[i - 1]).norm();
      if (i + 1 < e.centreline.size()) w += 0.5 * (e.centreline[i + 1] - e.centreline[i]).norm();
      t += w;
      if (r.lobes.at_world(e.centreline[i], 0) != lobe) k += w;
    }
    total += t, kept += k, ++branches;
    kept_branches += t > 0 && k >= 0.8 * t;
  }
  ASSERT_LT(kept / total, 0.95) << "the lobe holds too little of the tree for a meaningful test";
  const AirwayScore cut = score_airways(damaged, truth, lumen);
  EXPECT_NEAR(cut.td, kept / total, 1e-9);
  EXPECT_DOUBLE_EQ(cut.bd, double(kept_branches) / branches);
  EXPECT_DOUBLE_EQ(cut.precision, 1.0);
  EXPECT_LT(dice(damaged, lumen), 1.0);
}
