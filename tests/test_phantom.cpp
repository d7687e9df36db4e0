// The phantom: determinism, realistic HU per tissue, and a truth tree with the promised shape.
#include <algorithm>
#include <cmath>
#include <map>

#include <gtest/gtest.h>

#include "core/edt.hpp"
#include "core/error.hpp"
#include "core/io.hpp"
#include "core/morphology.hpp"
#include "core/parallel.hpp"
#include "core/stats.hpp"
#include "helpers.hpp"
#include "phantom/eval.hpp"
#include "phantom/from_masks.hpp"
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

double median(std::vector<double> v) { return upper_median(v); }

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
  std::vector<double> bin_total(std::size(kRadiusBinsMm) - 1, 0.0), bin_kept(bin_total.size(), 0.0);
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
    std::size_t b = 0;
    while (e.radius_mm >= kRadiusBinsMm[b + 1]) ++b;
    bin_total[b] += t, bin_kept[b] += k;
  }
  ASSERT_LT(kept / total, 0.95) << "the lobe holds too little of the tree for a meaningful test";
  const AirwayScore cut = score_airways(damaged, truth, lumen);
  EXPECT_NEAR(cut.td, kept / total, 1e-9);
  EXPECT_DOUBLE_EQ(cut.bd, double(kept_branches) / branches);
  EXPECT_DOUBLE_EQ(cut.precision, 1.0);
  EXPECT_LT(dice(damaged, lumen), 1.0);
  // By radius: each bin's share is what the lobe left of that bin's branches.
  ASSERT_EQ(cut.by_radius.size(), bin_total.size());
  int cut_bins = 0;
  for (std::size_t b = 0; b < bin_total.size(); ++b) {
    EXPECT_NEAR(cut.by_radius[b].length_mm, bin_total[b], 1e-9) << b;
    EXPECT_NEAR(cut.by_radius[b].length_detected_mm, bin_kept[b], 1e-9) << b;
    EXPECT_NEAR(whole.by_radius[b].length_detected_mm, bin_total[b], 1e-9) << b;
    cut_bins += bin_kept[b] < bin_total[b] - 1e-9;
  }
  EXPECT_GE(cut_bins, 2) << "the lobe's bronchi should span more than one radius bin";
}

namespace {

// The small phantom's truth in the Med-MPD layout, as an expert's masks would give it.
void write_masks_layout(const Rendered& r, const std::filesystem::path& dir) {
  const auto put = [&](const std::string& name, const std::function<bool(std::size_t)>& in) {
    Mask m(r.labels.grid, 0);
    for (std::size_t n = 0; n < m.data.size(); ++n) m.data[n] = in(n) ? 1 : 0;
    io::write(dir / (name + ".nii.gz"), m);
  };
  put("bronchialTree", [&](std::size_t n) { return r.labels.data[n] == kAirwayLumen; });
  put("pleuralBoundary", [&](std::size_t n) { return r.lobes.data[n] != 0; });
  put("fissures", [&](std::size_t n) { return r.labels.data[n] == kFissure; });
  put("vessels", [&](std::size_t n) { return r.labels.data[n] == kLargeVessel; });
  put("nodule", [&](std::size_t n) { return r.labels.data[n] == kNodule; });
}

double median_where(const MasksPhantom& p, const std::function<bool(std::size_t)>& in) {
  std::vector<double> v;
  for (std::size_t n = 0; n < p.rendered.ct.data.size(); ++n)
    if (in(n)) v.push_back(p.rendered.ct.data[n]);
  return v.empty() ? NAN : median(v);
}

}  // namespace

// A CT rendered from masks: the masks' tissues at their HU on a grid widened for the chest wall,
// walls that thin with the airway and cover the share of a voxel they would, the scanner's noise
// as set, the truth on the same grid, one result for one seed.
// Long because one rendering is checked for each thing it must get right, in turn.
TEST(FromMasks, RendersTheMasksTissuesWallsAndNoiseWithTheTruthOnOneGrid) {
  test::TempDir dir("from-masks");
  const Rendered& source = small_rendered();
  write_masks_layout(source, dir.path());
  Settings clean = small(3);
  clean.noise_hu = 0, clean.blur_mm = 0;
  const MasksPhantom p = render_from_masks(dir.path(), clean);
  const Grid& g = p.rendered.ct.grid;
  EXPECT_GT(g.size[0], source.labels.grid.size[0]);
  EXPECT_GT(g.size[1], source.labels.grid.size[1]);
  EXPECT_EQ(g.size[2], source.labels.grid.size[2]);
  EXPECT_EQ(p.report["lobes"].size(), 5u) << p.report["lobes"].dump();
  // The same world points hold the same anatomy.
  std::uint64_t lumen = 0, moved = 0;
  for (std::size_t n = 0; n < source.labels.data.size(); ++n)
    if (source.labels.data[n] == kAirwayLumen) {
      const Index3 q = source.labels.grid.unlinear(n);
      ++lumen;
      moved += p.rendered.labels.at_world(source.labels.grid.to_world(q[0], q[1], q[2]), 0) != kAirwayLumen;
    }
  EXPECT_GT(lumen, 1000u);
  EXPECT_EQ(moved, 0u);
  const auto labelled = [&](std::uint8_t l) {
    return [&, l](std::size_t n) { return p.rendered.labels.data[n] == l; };
  };
  EXPECT_LT(median_where(p, labelled(kAirwayLumen)), -990);
  std::uint64_t lumen_not_air = 0;  // no wall, junction or other tissue drawn over the lumen
  for (std::size_t n = 0; n < g.voxel_count(); ++n)
    lumen_not_air += p.rendered.labels.data[n] == kAirwayLumen && p.rendered.ct.data[n] > -1000;
  EXPECT_EQ(lumen_not_air, 0u);
  EXPECT_NEAR(median_where(p, labelled(kParenchymaRUL + 2)), -850, 15);
  EXPECT_NEAR(median_where(p, labelled(kLargeVessel)), 40, 1);
  EXPECT_NEAR(median_where(p, labelled(kFissure)), -620, 1);
  EXPECT_LT(median_where(p, labelled(kAir)), -999);
  // Walls: thicker round wider airways, drawn only near the lumen, a voxel labelled wall when the
  // wall covers at least half of it.
  EXPECT_LT(airway_wall_mm(0.5), airway_wall_mm(2.0));
  EXPECT_LT(airway_wall_mm(2.0), airway_wall_mm(5.0));
  EXPECT_DOUBLE_EQ(airway_wall_mm(20.0), 2.0);
  Mask lumen_mask(g, 0);
  for (std::size_t n = 0; n < g.voxel_count(); ++n) lumen_mask.data[n] = p.rendered.labels.data[n] == kAirwayLumen;
  const FloatVolume d = distance_transform(lumen_mask);
  std::uint64_t walls = 0, far = 0, dark = 0;
  for (std::size_t n = 0; n < g.voxel_count(); ++n)
    if (p.rendered.labels.data[n] == kAirwayWall) {
      ++walls;
      far += d.data[n] > 2.0 + g.spacing.minCoeff();
      dark += p.rendered.ct.data[n] < -450;  // half of 30 HU over parenchyma at its darkest (-930)
    }
  EXPECT_GT(walls, 500u);
  EXPECT_EQ(far, 0u);
  EXPECT_EQ(dark, 0u);
  EXPECT_GT(p.airway_truth.edges.size(), 20u);
  EXPECT_FALSE(p.nodules.empty());

  // The scanner: noise of the standard deviation asked for, in the deep chest wall; the same seed
  // gives the same CT, another seed another.
  Settings noisy = small(3);
  noisy.noise_hu = 25;
  const MasksPhantom a = render_from_masks(dir.path(), noisy), b = render_from_masks(dir.path(), noisy);
  EXPECT_EQ(a.rendered.ct.data, b.rendered.ct.data);
  const Mask muscle = [&] {
    Mask m(g, 0);
    for (std::size_t n = 0; n < g.voxel_count(); ++n) m.data[n] = a.rendered.labels.data[n] == kSoftTissue;
    return erode(m, 4.0);
  }();
  double sum = 0, sum2 = 0, count = 0;
  for (std::size_t n = 0; n < g.voxel_count(); ++n)
    if (muscle.data[n])
      sum += a.rendered.ct.data[n], sum2 += double(a.rendered.ct.data[n]) * a.rendered.ct.data[n], ++count;
  ASSERT_GT(count, 1000);
  EXPECT_NEAR(std::sqrt(sum2 / count - (sum / count) * (sum / count)), 25, 2.5);
  noisy.seed = 4;
  EXPECT_NE(render_from_masks(dir.path(), noisy).rendered.ct.data, a.rendered.ct.data);
}

// Statistics of the CT over the voxels `in` selects: the standard deviation, and the correlation
// of each voxel with its neighbour along x (both in `in`).
struct Spread {
  double sd = 0, lag1 = 0;
};
Spread spread_where(const MasksPhantom& p, const std::function<bool(std::size_t)>& in) {
  const auto& ct = p.rendered.ct.data;
  double s = 0, s2 = 0, c = 0;
  for (std::size_t n = 0; n < ct.size(); ++n)
    if (in(n)) s += ct[n], s2 += double(ct[n]) * ct[n], ++c;
  const double mean = s / c, var = s2 / c - mean * mean;
  double cov = 0, pairs = 0;
  for (std::size_t n = 0; n + 1 < ct.size(); ++n)
    if (in(n) && in(n + 1)) cov += (ct[n] - mean) * (ct[n + 1] - mean), ++pairs;
  return {std::sqrt(var), cov / pairs / var};
}

// The harder renders (the --from-masks keys): correlated noise of the same per-voxel deviation,
// an added parenchymal texture, emphysema-like patches over the share asked, and thick slices that
// are the average of the thin ones along z.
// Long because each of the four is checked against the plain render in turn.
TEST(FromMasks, HarderScansCorrelatedNoiseTextureEmphysemaAndThickSlices) {
  test::TempDir dir("from-masks-hard");
  write_masks_layout(small_rendered(), dir.path());
  Settings plain = small(3);
  plain.noise_hu = 0, plain.blur_mm = 0;
  const MasksPhantom base = render_from_masks(dir.path(), plain);
  const Grid& g = base.rendered.ct.grid;
  const auto label_is = [&](std::initializer_list<int> ls, double depth) {
    Mask m(g, 0);
    for (std::size_t n = 0; n < m.data.size(); ++n)
      m.data[n] = std::count(ls.begin(), ls.end(), int(base.rendered.labels.data[n])) > 0;
    return erode(m, depth);
  };
  const Mask muscle = label_is({kSoftTissue}, 4.0);
  const Mask lung =
      label_is({kParenchymaRUL, kParenchymaRUL + 1, kParenchymaRUL + 2, kParenchymaRUL + 3, kParenchymaRUL + 4}, 3.0);
  const auto in_muscle = [&](std::size_t n) { return muscle.data[n] != 0; };
  const auto in_lung = [&](std::size_t n) { return lung.data[n] != 0; };

  // Noise: 40 HU per voxel either way; a soft kernel's grain makes neighbours alike.
  Settings sharp = plain, soft = plain;
  sharp.noise_hu = soft.noise_hu = 40;
  soft.noise_grain_mm = 1.5;
  const Spread a = spread_where(render_from_masks(dir.path(), sharp), in_muscle);
  const Spread b = spread_where(render_from_masks(dir.path(), soft), in_muscle);
  EXPECT_NEAR(a.sd, 40, 4);
  EXPECT_NEAR(b.sd, 40, 4);
  EXPECT_LT(a.lag1, 0.3) << "a sharp kernel's noise at 1.5 mm voxels";
  EXPECT_GT(b.lag1, 0.6) << "a soft kernel's noise";

  // Texture: the parenchyma's spread grows from its own (about 10 HU) to about 30 HU more.
  Settings textured = plain;
  textured.texture_hu = 30;
  const double own = spread_where(base, in_lung).sd,
               with = spread_where(render_from_masks(dir.path(), textured), in_lung).sd;
  EXPECT_LT(own, 16);
  EXPECT_GT(with, 24);
  EXPECT_LT(with, 42);

  // Emphysema: the share of the parenchyma asked for at -950 HU, in patches; the truth unchanged.
  Settings diseased = plain;
  diseased.emphysema = 0.2;
  const MasksPhantom e = render_from_masks(dir.path(), diseased);
  EXPECT_EQ(e.rendered.labels.data, base.rendered.labels.data);
  const double drawn = e.report["parenchyma"]["emphysema"].get<double>();
  EXPECT_NEAR(drawn, 0.2, 0.05);
  double dark = 0, all = 0, dark_before = 0;
  for (std::size_t n = 0; n < g.voxel_count(); ++n)
    if (in_lung(n)) ++all, dark += e.rendered.ct.data[n] < -925, dark_before += base.rendered.ct.data[n] < -925;
  EXPECT_NEAR(dark / all, 0.2, 0.07);
  EXPECT_LT(dark_before / all, 0.01);

  // Thick slices: each the mean of the thin ones it spans along z (4.5 mm over 1.5 mm voxels: three).
  Settings thick = plain;
  thick.slice_thickness_mm = 4.5;
  const MasksPhantom t = render_from_masks(dir.path(), thick);
  int worst = 0;
  for (std::int64_t k = 1; k + 1 < g.size[2]; k += 7)
    for (std::int64_t j = 0; j < g.size[1]; j += 5)
      for (std::int64_t i = 0; i < g.size[0]; i += 5) {
        double mean = 0;
        for (int d = -1; d <= 1; ++d) mean += base.rendered.ct.data[g.linear(i, j, k + d)] / 3.0;
        worst = std::max(worst, int(std::abs(std::lround(mean) - t.rendered.ct.data[g.linear(i, j, k)])));
      }
  EXPECT_LE(worst, 1) << "the thick slice is the thin ones' mean, to the rounding";
  EXPECT_EQ(t.report["scanner"]["slice_thickness_mm"], 4.5);
}

// The folder it writes is scored like a phantom's: its own truth scores 1 everywhere, and a truth
// region that joins two lobes (an expert fissure that does not close) is scored against the union
// of the segmentation's two lobes.
TEST(FromMasks, TheFolderIsScoredByEvalAndJoinedLobesByTheirUnion) {
  test::TempDir dir("from-masks-eval");
  write_masks_layout(small_rendered(), dir / "masks");
  const MasksPhantom p = render_from_masks(dir / "masks", small(2));
  write_masks_phantom(dir / "phantom", p);
  const std::filesystem::path seg = dir / "seg";
  std::filesystem::create_directories(seg);
  const auto put = [&](const std::string& name, std::initializer_list<int> labels) {
    Mask m(p.rendered.labels.grid, 0);
    for (std::size_t n = 0; n < m.data.size(); ++n)
      m.data[n] = std::find(labels.begin(), labels.end(), int(p.rendered.labels.data[n])) != labels.end();
    io::write(seg / name, m);
  };
  put("airways.nii.gz", {kAirwayLumen});
  put("vessels.nii.gz", {kLargeVessel});
  io::write(seg / "lungs.nii.gz", p.rendered.lobes);
  write_json_atomic(seg / "labels.json",
                    {{"planning_regions", "lobes"},
                     {"lungs", {{"1", "RUL"}, {"2", "RML"}, {"3", "RLL"}, {"4", "LUL"}, {"5", "LLL"}}}});
  const json whole = evaluate({dir / "phantom", seg, std::nullopt});
  EXPECT_DOUBLE_EQ(whole["airways"]["tree_length_detected"].get<double>(), 1.0);
  EXPECT_DOUBLE_EQ(whole["airways"]["precision"].get<double>(), 1.0);
  EXPECT_DOUBLE_EQ(whole["dice"]["lungs"].get<double>(), 1.0);
  EXPECT_DOUBLE_EQ(whole["lobes"]["dice_mean"].get<double>(), 1.0);

  Mask joined = io::read_mask(dir / "phantom/truth/lobes.nii.gz");
  for (auto& v : joined.data) v = v == 2 ? 1 : v;
  io::write(dir / "phantom/truth/lobes.nii.gz", joined);
  json names = read_json_file(dir / "phantom/truth/labels.json");
  names["lobes"] = {{"1", "RUL+RML"}, {"3", "RLL"}, {"4", "LUL"}, {"5", "LLL"}};
  write_json_atomic(dir / "phantom/truth/labels.json", names);
  const json score = evaluate({dir / "phantom", seg, std::nullopt});
  EXPECT_EQ(score["lobes"]["dice"].size(), 4u);
  EXPECT_DOUBLE_EQ(score["lobes"]["dice"]["RUL+RML"].get<double>(), 1.0);
  EXPECT_DOUBLE_EQ(score["lobes"]["dice_mean"].get<double>(), 1.0);
}

TEST(FromMasks, AMissingMaskIsAnInputErrorNamingTheFile) {
  test::TempDir dir("from-masks-missing");
  write_masks_layout(small_rendered(), dir.path());
  std::filesystem::remove(dir / "fissures.nii.gz");
  try {
    render_from_masks(dir.path(), small(1));
    FAIL() << "no error";
  } catch (const Error& e) {
    EXPECT_EQ(e.code(), ExitCode::input);
    EXPECT_NE(std::string(e.what()).find("fissures.nii.gz"), std::string::npos) << e.what();
  }
  const auto r =
      test::run_tool("lungplan-phantom", "--from-masks " + dir.path().string() + " --out " + (dir / "out").string());
  EXPECT_EQ(r.exit_code, 3) << r.err;
  EXPECT_NE(r.err.find("fissures.nii.gz"), std::string::npos) << r.err;
  EXPECT_FALSE(std::filesystem::exists(dir / "out/ct.nii.gz"));
}
