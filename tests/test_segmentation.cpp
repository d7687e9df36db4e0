// Segmentation: scored on the phantom, run on the real CTs, and refusing bad input clearly.
#include <algorithm>
#include <random>

#include <gtest/gtest.h>

#include "core/filters.hpp"
#include "core/io.hpp"
#include "core/morphology.hpp"
#include "phantom/eval.hpp"
#include "phantom/phantom.hpp"
#include "segmentation/internal.hpp"
#include "segmentation/segment.hpp"
#include "skeleton/thinning.hpp"
#include "skeleton/tree_builder.hpp"
#include "tests/helpers.hpp"

using namespace lungplan;
using lungplan::test::TempDir;

namespace {

Mask labels_of(const Mask& labels, int value) {
  Mask m(labels.grid, 0);
  for (std::size_t n = 0; n < m.data.size(); ++n) m.data[n] = labels.data[n] == value;
  return m;
}

double total_litres(const Mask& lungs) { return double(count_nonzero(lungs)) * lungs.grid.voxel_volume_mm3() / 1e6; }

}  // namespace

TEST(Segmentation, FullPhantomMeetsTheTargets) {
  const auto anatomy = phantom::build_anatomy(phantom::Settings{});
  const auto truth = phantom::render(anatomy);
  const auto r = segmentation::segment_ct(truth.ct, segmentation::Settings{}, {});
  EXPECT_GE(phantom::dice(r.lungs, truth.lobes), 0.97);
  EXPECT_GE(phantom::dice(r.vessels, labels_of(truth.labels, phantom::kLargeVessel)), 0.85);
  const auto a = phantom::score_airways(r.airways, phantom::airway_truth_tree(anatomy),
                                        labels_of(truth.labels, phantom::kAirwayLumen));
  EXPECT_GE(a.td, 0.95);
  EXPECT_GE(a.bd, 0.90);
  EXPECT_GE(a.precision, 0.95);
  // One connected airway tree; left and right lungs; nodules are not obstacles.
  Mask air = r.airways.clone();
  EXPECT_EQ(keep_largest_component(air, Connectivity::face6), count_nonzero(r.airways));
  for (const auto& n : anatomy.nodules) EXPECT_EQ(r.vessels.at_world(n.centre), 0) << n.id;
  for (float v : r.risk.data) ASSERT_TRUE(v >= 0.0f && v <= 1.0f);
  // The lobes, from the fissures found in the CT: the five, each within 0.95 Dice of the truth's
  // (numbered alike, RUL to LLL), every boundary mostly seen.
  EXPECT_EQ(r.planning_regions, "lobes");
  ASSERT_EQ(r.lung_labels, (std::vector<std::string>{"RUL", "RML", "RLL", "LUL", "LLL"}));
  for (int q = 1; q <= 5; ++q)
    EXPECT_GE(phantom::dice(labels_of(r.lungs, q), labels_of(truth.lobes, q)), 0.95) << r.lung_labels[q - 1u];
  for (const auto& [pair, seen] : r.report["lobes_from_ct"]["boundary_confidence"].items())
    EXPECT_GT(seen.get<double>(), 0.5) << pair;
  EXPECT_GT(count_nonzero(r.fissures), 0u);
}

// A CT in which no fissure shows (the phantom's fissures painted over with parenchyma, as on thick
// slices or low dose): whole lungs as the planning regions, the reason in the report, no crash;
// and with the setting off, lobes are not looked for.
TEST(Segmentation, NoFissureInTheCtFallsBackToLungsWithTheReason) {
  phantom::Settings ps;
  ps.preset = phantom::Preset::small;
  const auto anatomy = phantom::build_anatomy(ps);
  auto truth = phantom::render(anatomy);
  for (std::size_t n = 0; n < truth.ct.data.size(); ++n)
    if (truth.labels.data[n] == phantom::kFissure) truth.ct.data[n] = -850;
  const auto r = segmentation::segment_ct(truth.ct, segmentation::Settings{}, {});
  EXPECT_EQ(r.planning_regions, "lungs");
  EXPECT_EQ(r.lung_labels.size(), 2u);
  ASSERT_TRUE(r.report.contains("lobes_from_ct"));
  EXPECT_FALSE(r.report["lobes_from_ct"]["found"].get<bool>());
  EXPECT_FALSE(r.report["lobes_from_ct"]["reason"].get<std::string>().empty());
  EXPECT_NE(r.report["planning_regions"].get<std::string>().find("not found"), std::string::npos);
  segmentation::Settings off;
  off.lobes_from_ct = false;
  const auto r2 = segmentation::segment_ct(phantom::render(anatomy).ct, off, {});
  EXPECT_EQ(r2.planning_regions, "lungs");
  EXPECT_FALSE(r2.report.contains("lobes_from_ct"));
}

TEST(Segmentation, EigenvaluesOfSymmetricMatrices) {
  const auto e = segmentation::detail::symmetric_eigenvalues(2, 3, -7, 0, 0, 0);
  EXPECT_NEAR(e[0], 2, 1e-9);
  EXPECT_NEAR(e[1], 3, 1e-9);
  EXPECT_NEAR(e[2], -7, 1e-9);
  // [[4,1,0],[1,4,0],[0,0,1]] has eigenvalues 1, 3, 5.
  const auto f = segmentation::detail::symmetric_eigenvalues(4, 4, 1, 1, 0, 0);
  EXPECT_NEAR(f[0], 1, 1e-9);
  EXPECT_NEAR(f[1], 3, 1e-9);
  EXPECT_NEAR(f[2], 5, 1e-9);
}

TEST(SegmentationCli, MaskGivenAsCtIsExitThreeWithQcImage) {
  TempDir dir("seg");
  Grid g;
  g.size = {40, 40, 40};
  Mask m(g, 0);
  for (std::size_t n = 0; n < m.data.size(); n += 3) m.data[n] = 1;
  io::write(dir / "mask.nii.gz", m);
  const auto r =
      test::run_tool("lungplan-segment", "--ct " + (dir / "mask.nii.gz").string() + " --out " + (dir / "out").string());
  EXPECT_EQ(r.exit_code, 3) << r.err;
  EXPECT_NE(r.err.find("not a CT"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("mask"), std::string::npos) << r.err;
  EXPECT_TRUE(std::filesystem::exists(dir / "out/qc/centre_slices.png"));
  EXPECT_FALSE(std::filesystem::exists(dir / "out/lungs.nii.gz"));
}

TEST(SegmentationCli, SeedOutsideTheBodyAndNoTracheaAreExitThree) {
  TempDir dir("seg");
  phantom::Settings ps;
  ps.preset = phantom::Preset::small;
  const auto rendered = phantom::render(phantom::build_anatomy(ps));
  io::write(dir / "ct.nii.gz", rendered.ct);
  auto r = test::run_tool("lungplan-segment", "--ct " + (dir / "ct.nii.gz").string() +
                                                  " --seed-point 140,140,0 --out " + (dir / "a").string());
  EXPECT_EQ(r.exit_code, 3) << r.err;
  EXPECT_NE(r.err.find("outside the body"), std::string::npos) << r.err;
  EXPECT_TRUE(std::filesystem::exists(dir / "a/qc/seed_slices.png"));
  // Fill the airways with tissue: no trachea to find.
  CtVolume ct = rendered.ct.clone();
  for (std::size_t n = 0; n < ct.data.size(); ++n)
    if (rendered.labels.data[n] == phantom::kAirwayLumen) ct.data[n] = 40;
  io::write(dir / "no_trachea.nii.gz", ct);
  r = test::run_tool("lungplan-segment",
                     "--ct " + (dir / "no_trachea.nii.gz").string() + " --out " + (dir / "b").string());
  EXPECT_EQ(r.exit_code, 3) << r.err;
  EXPECT_NE(r.err.find("no trachea found"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("top_slices.png"), std::string::npos) << r.err;
}

TEST(SegmentationData, RicordChestCt) {
  LUNGPLAN_REQUIRE_DATA(dicom, "ricord-chest-ct/dicom");
  TempDir dir("ricord");
  const CtVolume ct = io::read_ct(dicom);
  const auto r = segmentation::segment_ct(ct, segmentation::Settings{}, dir / "qc");
  EXPECT_TRUE(r.report["trachea"]["found"].get<bool>());
  // Lobes from the CT: the left oblique fissure is found whole enough to divide the left lung; of
  // the right lung's two fissures the horizontal one and the oblique one above it are, so the
  // right lung is the upper lobe and the middle and lower lobes as one, seen along most of their
  // boundary.
  EXPECT_EQ(r.lung_labels, (std::vector<std::string>{"RUL", "RML+RLL", "LUL", "LLL"}));
  EXPECT_EQ(r.planning_regions, "lobes");
  const json& lobes = r.report["lobes_from_ct"];
  for (const char* lobe : {"RUL", "RML+RLL", "LUL", "LLL"}) {
    EXPECT_GE(lobes["lobe_fractions"][lobe].get<double>(), 0.04) << lobe;
    EXPECT_LE(lobes["lobe_fractions"][lobe].get<double>(), 0.45) << lobe;
  }
  EXPECT_GT(lobes["boundary_confidence"]["LUL|LLL"].get<double>(), 0.5);
  EXPECT_GT(lobes["boundary_confidence"]["RUL|RML+RLL"].get<double>(), 0.7);
  const double litres = total_litres(r.lungs);
  EXPECT_GE(litres, 3.0);
  EXPECT_LE(litres, 7.0);
  // One tree and no leak into the parenchyma (a leak would be hundreds of ml).
  Mask air = r.airways.clone();
  EXPECT_EQ(keep_largest_component(air, Connectivity::face6), count_nonzero(r.airways));
  const double airway_ml = double(count_nonzero(r.airways)) * ct.grid.voxel_volume_mm3() / 1000.0;
  EXPECT_GT(airway_ml, 25.0);
  EXPECT_LT(airway_ml, 150.0);
  EXPECT_TRUE(std::filesystem::exists(dir / "qc/airway_projection.png"));
  // The tree names all five lobar bronchi (the right upper lobe's only as the stump this CT
  // shows) and the segmental bronchi of the lower lobes and the left upper lobe: 12 of 18.
  json report;
  const Tree tree = skeleton::build_tree(skeleton::thin(r.airways, skeleton::ThinningMode::preserve), r.airways,
                                         skeleton::Settings{}, report);
  EXPECT_EQ(report["lobar_bronchi_found"].get<int>(), 5) << report["bronchi"].dump();
  EXPECT_GE(report["segmental_bronchi_found"].get<int>(), 12) << report["bronchi"]["segmental"].dump();
  for (const char* lobe : {"RLL", "LUL", "LLL"})
    EXPECT_GE(report["bronchi"]["segmental"][lobe]["found"].get<int>(), 4) << lobe;
}

TEST(SegmentationData, TotalSegmentatorCropFindsTracheaAndBronchi) {
  LUNGPLAN_REQUIRE_DATA(crop, "totalseg-pulmonary-crop/ct.nii.gz");
  const CtVolume ct = io::read_ct(crop);
  const auto r = segmentation::segment_ct(ct, segmentation::Settings{}, {});
  EXPECT_TRUE(r.report["trachea"]["found"].get<bool>());
  const double airway_ml = double(count_nonzero(r.airways)) * ct.grid.voxel_volume_mm3() / 1000.0;
  EXPECT_GT(airway_ml, 15.0);
  EXPECT_LT(airway_ml, 80.0);
  // The bronchi reach both sides of the carina.
  const Box b = bounding_box(r.airways);
  EXPECT_GT(double(b.hi[0] - b.lo[0]) * ct.grid.spacing.x(), 80.0);
}

TEST(SegmentationData, MedMpdImportFindsLobesAndNoduleTarget) {
  LUNGPLAN_REQUIRE_DATA(p5, "med-mpd/Patient5");
  segmentation::ImportPaths paths;
  paths.airways = p5 / "bronchialTree.nii.gz";
  paths.lung = p5 / "pleuralBoundary.nii.gz";
  paths.vessels = p5 / "vessels.nii.gz";
  paths.fissures = p5 / "fissures.nii.gz";
  paths.nodules = p5 / "nodule.nii.gz";
  const auto r = segmentation::import_masks(paths, segmentation::Settings{}, {});
  EXPECT_EQ(r.planning_regions, "lobes");
  EXPECT_GE(r.lung_labels.size(), 4u);
  ASSERT_EQ(r.targets.size(), 1u);
  // target.txt holds the nodule point in RAS: (68.45, 110.08, -96.33).
  const Vec3 lps(-68.453, -110.078, -96.328);
  EXPECT_LT((r.targets[0].second - lps).norm(), 6.0);
  EXPECT_GT(total_litres(r.lungs), 4.0);
}

// Two lungs as boxes, each parted by one fissure with a hole in it. In the right lung the middle
// lobe goes with the part that fills the lung's front low corner: a steep fissure (the oblique one)
// parts "RUL+RML" from "RLL", a flat one (the horizontal) "RUL" from "RML+RLL"; the left lung's
// parts are LUL and LLL. The watershed fills the hole, and each part keeps its side of the plane.
TEST(Segmentation, ALungPartedByOneFissureIsALobeAndALobePair) {
  struct Case {
    double height, slope;  // the fissure: z = height + slope (y - 30), in voxels
    std::vector<std::string> names;
  };
  for (const Case& c :
       {Case{40, 1.6, {"RUL+RML", "RLL", "LUL", "LLL"}}, Case{45, 0.1, {"RUL", "RML+RLL", "LUL", "LLL"}}}) {
    Grid g;
    g.size = {100, 60, 80};
    g.spacing = Vec3(1.5, 1.5, 1.5);
    Mask lungs(g, 0), fissures(g, 0), truth(g, 0);
    for (std::int64_t k = 5; k < 75; ++k)
      for (std::int64_t j = 5; j < 55; ++j)
        for (std::int64_t i = 5; i < 95; ++i) {
          if (i >= 45 && i < 55) continue;
          const std::size_t n = g.linear(i, j, k);
          const bool right = i < 45;  // LPS: the patient's right at small x
          const double off = double(k) - (c.height + c.slope * (double(j) - 30.0));
          lungs.data[n] = right ? 1 : 2;
          truth.data[n] = off < 0 ? (right ? 2 : 4) : (right ? 1 : 3);
          const bool hole = std::abs(double(j) - 30.0) < 6 && std::abs(double(i % 50) - 25.0) < 6;
          if (std::abs(off) < 0.6 * std::hypot(1.0, c.slope) && !hole) fissures.data[n] = 1;
        }
    std::vector<std::string> names{"right lung", "left lung"};
    json log;
    ASSERT_TRUE(segmentation::detail::lobes_from_fissures(lungs, fissures, names, log)) << log.dump();
    ASSERT_EQ(names, c.names) << log.dump();
    for (std::uint8_t q = 1; q <= 4; ++q) {
      std::uint64_t both = 0, a = 0, b = 0;
      for (std::size_t n = 0; n < lungs.data.size(); ++n) {
        const bool x = lungs.data[n] == q, y = truth.data[n] == q && !fissures.data[n];
        both += x && y, a += x, b += y;
      }
      EXPECT_GT(2.0 * double(both) / double(a + b), 0.97) << names[q - 1u];
    }
  }
}

// Thick slices (the small phantom's CT averaged over four slices: 6 mm) blur the fissures: each
// lung is divided only into its true lobes, or kept whole with the reason and a warning; no crash.
TEST(Segmentation, ThickSlicesGiveTrueLobesOrLungsWithTheReason) {
  phantom::Settings ps;
  ps.preset = phantom::Preset::small;
  const auto truth = phantom::render(phantom::build_anatomy(ps));
  const Grid& g = truth.ct.grid;
  constexpr std::int64_t kMerge = 4;
  Grid thick = g;
  thick.size[2] = g.size[2] / kMerge;
  thick.spacing.z() *= double(kMerge);
  thick.origin = g.to_world(Vec3(0, 0, 0.5 * double(kMerge - 1)));
  CtVolume ct(thick, 0);
  Mask lobes(thick, 0);  // the truth's lobes at the thick slices' centres
  for (std::int64_t k = 0; k < thick.size[2]; ++k)
    for (std::int64_t j = 0; j < g.size[1]; ++j)
      for (std::int64_t i = 0; i < g.size[0]; ++i) {
        int sum = 0;
        for (std::int64_t q = 0; q < kMerge; ++q) sum += truth.ct(i, j, k * kMerge + q);
        ct(i, j, k) = std::int16_t(sum / kMerge);
        lobes(i, j, k) = truth.lobes(i, j, k * kMerge + kMerge / 2);
      }
  const auto r = segmentation::segment_ct(ct, segmentation::Settings{}, {});
  ASSERT_TRUE(r.report.contains("lobes_from_ct"));
  const json& per_lung = r.report["lobes_from_ct"]["per_lung"];
  static const std::vector<std::string> kLobes{"RUL", "RML", "RLL", "LUL", "LLL"};
  bool whole = false;
  for (std::size_t q = 0; q < r.lung_labels.size(); ++q) {
    const std::string& name = r.lung_labels[q];
    if (name.ends_with(" lung")) {
      whole = true;
      const std::string side = name.substr(0, name.find(' '));
      ASSERT_TRUE(per_lung.contains(side)) << r.report.dump();
      EXPECT_EQ(per_lung[side].get<std::string>().rfind("kept whole: ", 0), 0u) << per_lung.dump();
      continue;
    }
    const auto at = std::find(kLobes.begin(), kLobes.end(), name);
    ASSERT_NE(at, kLobes.end()) << name;
    EXPECT_GE(phantom::dice(labels_of(r.lungs, int(q + 1)), labels_of(lobes, int(at - kLobes.begin()) + 1)), 0.9)
        << name;
  }
  EXPECT_TRUE(whole) << "6 mm slices should hide some fissure of the small phantom";
  EXPECT_NE(r.report.value("warning", "").find("lobes"), std::string::npos) << r.report.dump();
}

namespace tracking {

// The distance from p to the segment from `from` along unit `dir` for `length` mm.
double distance_to(const Vec3& p, const Vec3& from, const Vec3& dir, double length) {
  const double t = std::clamp((p - from).dot(dir), 0.0, length);
  return (p - (from + t * dir)).norm();
}

// A CT and an airway mask over a grid of 0.5 mm voxels, all of it low-density: `voxel(p, n)` gives
// each voxel's HU and whether it is in the mask, in index order (so a random stream is consumed
// the same way each run).
struct Scene {
  Grid g;
  CtVolume ct;
  Mask airways, low;
  template <class F>
  Scene(Index3 size, F voxel) : g(grid_of(size)), ct(g, 0), airways(g, 0), low(g, 1) {
    for (std::int64_t k = 0; k < g.size[2]; ++k)
      for (std::int64_t j = 0; j < g.size[1]; ++j)
        for (std::int64_t i = 0; i < g.size[0]; ++i) {
          const std::size_t n = g.linear(i, j, k);
          const auto [hu, in_mask] = voxel(g.to_world(i, j, k), n);
          ct.data[n] = std::int16_t(std::lround(hu));
          airways.data[n] = in_mask ? 1 : 0;
        }
  }
  static Grid grid_of(Index3 size) {
    Grid g;
    g.size = size;
    g.spacing = Vec3(0.5, 0.5, 0.5);
    return g;
  }
  // The share of points from t0 to t1 mm along the ray (from, dir), every 0.5 mm, now airway.
  double share_on(const Vec3& from, const Vec3& dir, double t0, double t1) const {
    int on = 0, all = 0;
    for (double t = t0; t < t1; t += 0.5, ++all) {
      const Index3 n = g.nearest_index(from + t * dir);
      on += g.contains(n[0], n[1], n[2]) && airways.data[g.linear(n[0], n[1], n[2])];
    }
    return double(on) / all;
  }
  json track(double noise_hu) {
    json log;
    segmentation::detail::track_airway_tips(ct, low, airways, {noise_hu}, segmentation::Settings{}, log);
    return log.value("airway_tracking", json::object());
  }
};

// A scene of white noise (`sd` HU, seeded) over what `lumen_and_mask(p)` gives each point: whether
// the CT shows lumen (-1000 HU) there, else parenchyma (-845 HU), and whether it is in the mask.
template <class F>
Scene noisy_scene(Index3 size, unsigned seed, double sd, F lumen_and_mask) {
  std::mt19937 rng(seed);
  std::normal_distribution<double> noise(0.0, sd);
  return Scene(size, [&](const Vec3& p, std::size_t) {
    const auto [lumen, mask] = lumen_and_mask(p);
    return std::pair{(lumen ? -1000.0 : -845.0) + noise(rng), mask};
  });
}

}  // namespace tracking

// A Y of segmented airway in noisy parenchyma: one branch runs on beyond the mask as a thin lumen
// only 95 HU darker than the parenchyma under 50 HU of voxel noise (too faint for region growing,
// voxel by voxel: refinement asks a top-hat of 120 HU and 4 sigma); the other ends. Tracking
// follows the first and not the second.
TEST(Segmentation, TipTrackingFollowsAFaintLumenAndStopsInParenchyma) {
  using tracking::distance_to;
  const Vec3 fork(15, 7.5, 30);  // mm; the trunk comes down from z = 44
  const Vec3 a = Vec3(-0.6, 0, -1).normalized(), b = Vec3(0.6, 0, -1).normalized();
  std::mt19937 rng(7);
  std::normal_distribution<double> noise(0.0, 50.0);
  tracking::Scene scene({60, 30, 90}, [&](const Vec3& p, std::size_t) {
    const bool mask = distance_to(p, fork, Vec3(0, 0, 1), 14.0) < 2.0 || distance_to(p, fork, a, 8.0) < 1.2 ||
                      distance_to(p, fork, b, 8.0) < 1.2;
    const bool faint = distance_to(p, fork, a, 26.0) < 0.9;
    const double hu = mask ? -1000.0 : (faint ? -940.0 : -845.0);
    return std::pair{hu + noise(rng), mask};
  });
  const json t = scene.track(50.0);
  ASSERT_TRUE(t.contains("tracks")) << t.dump();
  // Along a's faint continuation (8 to 26 mm from the fork), the share of centreline now airway.
  EXPECT_GE(scene.share_on(fork, a, 9.0, 24.0), 0.8) << t.dump();
  // Beyond b's end nothing is added more than 2 mm on.
  EXPECT_EQ(scene.share_on(fork, b, 10.5, 24.0), 0.0) << t.dump();
  EXPECT_LE(t["added_ml"].get<double>(), 0.1);
}

// The same Y under correlated noise (a 1.5 mm grain, 60 HU per voxel), passed the voxel sigma a
// neighbour-difference estimate reads on such a scan (20 HU): the threshold comes from null tracks
// in the parenchyma, well above the 40 HU floor and 1.2 x 20 HU, and yet branch a, running on as a
// 1 mm lumen, is still followed, and nothing grows on from b's end.
TEST(Segmentation, TipTrackingThresholdComesFromNullTracksUnderCorrelatedNoise) {
  using tracking::distance_to;
  const Index3 size{100, 80, 90};
  const Vec3 fork(25, 20, 30);
  const Vec3 a = Vec3(-0.6, 0, -1).normalized(), b = Vec3(0.6, 0, -1).normalized();
  std::mt19937 rng(11);
  std::normal_distribution<double> white(0.0, 1.0);
  FloatVolume grain(tracking::Scene::grid_of(size), 0.0f);
  for (auto& v : grain.data) v = float(white(rng));
  const auto blurred = [&](std::size_t n) {  // a 3-voxel box each way: SD 1/sqrt(27) of the white noise
    const Index3 c = grain.grid.unlinear(n);
    float s = 0;
    for (int dk = -1; dk <= 1; ++dk)
      for (int dj = -1; dj <= 1; ++dj)
        for (int di = -1; di <= 1; ++di)
          if (grain.grid.contains(c[0] + di, c[1] + dj, c[2] + dk)) s += grain(c[0] + di, c[1] + dj, c[2] + dk);
    return double(s) / std::sqrt(27.0);
  };
  tracking::Scene scene(size, [&](const Vec3& p, std::size_t n) {
    const bool mask = distance_to(p, fork, Vec3(0, 0, 1), 14.0) < 2.0 || distance_to(p, fork, a, 8.0) < 1.2 ||
                      distance_to(p, fork, b, 8.0) < 1.2;
    const bool lumen = distance_to(p, fork, a, 26.0) < 1.0;
    return std::pair{(mask || lumen ? -1000.0 : -845.0) + 60.0 * blurred(n), mask};
  });
  const json t = scene.track(20.0);
  ASSERT_TRUE(t.contains("null_contrast_hu")) << t.dump();
  EXPECT_GT(t["null_contrast_hu"].get<double>(), 55.0) << t.dump();
  EXPECT_GE(t["null_tracks"].get<int>(), 300) << t.dump();
  EXPECT_DOUBLE_EQ(t["min_contrast_hu"].get<double>(), t["null_contrast_hu"].get<double>());
  EXPECT_GE(scene.share_on(fork, a, 9.0, 22.0), 0.8) << t.dump();
  EXPECT_EQ(scene.share_on(fork, b, 10.5, 24.0), 0.0) << t.dump();
}

// A trunk forks into a: a bronchus in the mask and in the CT, and b: in the mask only (a branch
// the refinement grew in noise; the CT shows parenchyma there). Tracking erases b (it is not darker
// than its surroundings along its length) and keeps a.
TEST(Segmentation, TrackingPrunesABranchWithNoLumenAndKeepsTheBronchus) {
  using tracking::distance_to;
  const Vec3 fork(25, 25, 40), top(25, 25, 58);
  const Vec3 a = Vec3(-0.5, 0, -1).normalized(), b = Vec3(0.5, 0, -1).normalized();
  tracking::Scene scene = tracking::noisy_scene({100, 100, 120}, 5, 30.0, [&](const Vec3& p) {
    const bool trunk = distance_to(p, fork, (top - fork).normalized(), (top - fork).norm()) < 2.0;
    const bool in_a = distance_to(p, fork, a, 24.0) < 1.4, in_b = distance_to(p, fork, b, 15.0) < 1.0;
    return std::pair{trunk || in_a, trunk || in_a || in_b};
  });
  const json t = scene.track(30.0);
  ASSERT_TRUE(t.contains("pruned_branches")) << t.dump();
  EXPECT_GE(t["pruned_branches"].get<int>(), 1) << t.dump();
  EXPECT_GT(t["pruned_ml"].get<double>(), 0.02) << t.dump();  // b held 0.047 ml
  EXPECT_LE(scene.share_on(fork, b, 4.0, 15.0), 0.1) << t.dump();
  EXPECT_GE(scene.share_on(fork, a, 3.0, 24.0), 0.95) << t.dump();
}

// A trunk forks into a and b, each 6 mm in the mask. a runs on in the CT as a 1 mm lumen that
// narrows out of sight for 3.5 mm (18 to 21.5 mm from the fork) and ends 34 mm from it; b ends
// with the mask. Tracking follows a to its gap, crosses it, and stops where a's lumen ends, not a
// window later; nothing grows on from b.
TEST(Segmentation, TipTrackingCrossesAGapAndEndsWhereTheLumenEnds) {
  using tracking::distance_to;
  const Vec3 fork(22, 10, 50), up(0, 0, 1);
  const Vec3 a = Vec3(-0.5, 0, -1).normalized(), b = Vec3(0.5, 0, -1).normalized();
  tracking::Scene scene = tracking::noisy_scene({60, 40, 120}, 3, 30.0, [&](const Vec3& p) {
    const bool mask =
        distance_to(p, fork, up, 8.0) < 2.0 || distance_to(p, fork, a, 6.0) < 1.2 || distance_to(p, fork, b, 6.0) < 1.2;
    const double along = (p - fork).dot(a);
    const bool lumen = distance_to(p, fork, a, 34.0) < 1.0 && (along < 18.0 || along > 21.5);
    return std::pair{mask || lumen, mask};
  });
  const json t = scene.track(30.0);
  ASSERT_TRUE(t.contains("bridges")) << t.dump();
  EXPECT_GE(t["bridges"].get<int>(), 1) << t.dump();
  EXPECT_GT(t["bridge_contrast_hu"].get<double>(), t["min_contrast_hu"].get<double>() - 1e-9) << t.dump();
  EXPECT_GE(scene.share_on(fork, a, 7.0, 17.5), 0.9) << t.dump();   // before the gap
  EXPECT_GE(scene.share_on(fork, a, 18.0, 21.5), 0.9) << t.dump();  // the gap, bridged
  EXPECT_GE(scene.share_on(fork, a, 22.0, 32.5), 0.9) << t.dump();  // beyond it, to 1.5 mm of the end
  EXPECT_EQ(scene.share_on(fork, a, 35.5, 44.0), 0.0) << t.dump();  // nothing 1.5 mm past the end
  EXPECT_EQ(scene.share_on(fork, b, 8.5, 20.0), 0.0) << t.dump();
}
