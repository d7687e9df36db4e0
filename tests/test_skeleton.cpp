// Thinning against scikit-image, the default mode's fix, the tree against the phantom's truth,
// reach (B and P), and bad input.
#include <cstdio>
#include <random>

#include <gtest/gtest.h>

#include "core/filters.hpp"
#include "core/io.hpp"
#include "core/morphology.hpp"
#include "draw/draw.hpp"
#include "phantom/eval.hpp"
#include "phantom/phantom.hpp"
#include "skeleton/bronchi.hpp"
#include "skeleton/reach.hpp"
#include "skeleton/thinning.hpp"
#include "skeleton/tree_builder.hpp"
#include "tests/helpers.hpp"

using namespace lungplan;
using namespace lungplan::skeleton;
using lungplan::test::TempDir;

namespace {

// Smooth random blobs: noise, blurred, thresholded.
Mask blobs(const Grid& g, unsigned seed, double threshold) {
  std::vector<float> v(g.voxel_count());
  std::mt19937 rng(seed);
  std::normal_distribution<float> n(0, 1);
  for (auto& x : v) x = n(rng);
  gaussian_blur(v, g, 1.6);
  Mask m(g, 0);
  for (std::size_t i = 0; i < v.size(); ++i) m.data[i] = v[i] > threshold ? 1 : 0;
  return m;
}

Mask bar(const Grid& g, int width) {
  Mask m(g, 0);
  for (std::int64_t k = 2; k < g.size[2] - 2; ++k)
    for (int j = 0; j < width; ++j)
      for (int i = 0; i < width; ++i) m(4 + i, 4 + j, k) = 1;
  return m;
}

std::vector<std::pair<std::string, Mask>> lee_cases() {
  std::vector<std::pair<std::string, Mask>> cases;
  Grid g;
  g.size = {24, 22, 20};
  for (unsigned s = 1; s <= 6; ++s) cases.push_back({"blobs" + std::to_string(s), blobs(g, s, 0.05f * float(s % 3))});
  // Objects touching the volume's faces.
  Mask full(g, 1);
  cases.push_back({"full_volume", full.clone()});
  Mask slab(g, 0);
  for (std::int64_t k = 0; k < 20; ++k)
    for (std::int64_t j = 0; j < 22; ++j)
      for (std::int64_t i = 0; i < 6; ++i) slab(i, j, k) = 1;
  cases.push_back({"slab_on_border", std::move(slab)});
  Grid one = g;
  one.size[2] = 1;
  cases.push_back({"single_slice", blobs(one, 9, 0.0f)});
  Grid tall;
  tall.size = {14, 14, 30};
  for (int w = 1; w <= 5; ++w) cases.push_back({"bar" + std::to_string(w), bar(tall, w)});
  return cases;
}

void expect_same_as_skimage(const TempDir& dir, const std::vector<std::pair<std::string, Mask>>& cases) {
  std::string args;
  for (const auto& [name, m] : cases) {
    io::write(dir / (name + ".nii.gz"), m);
    args += " " + (dir / (name + ".nii.gz")).string() + " " + (dir / (name + "_ref.nii.gz")).string();
  }
  const std::string cmd = test::python() + " " + (test::source_dir() / "tests/oracles/skeletonize.py").string() + args;
  ASSERT_EQ(std::system(cmd.c_str()), 0) << cmd;
  for (const auto& [name, m] : cases) {
    const Mask ref = io::read_mask(dir / (name + "_ref.nii.gz"));
    const Mask ours = thin(m, ThinningMode::lee);
    std::size_t diff = 0;
    for (std::size_t n = 0; n < ours.data.size(); ++n) diff += ours.data[n] != ref.data[n];
    EXPECT_EQ(diff, 0u) << name << ": " << count_nonzero(ours) << " voxels, scikit-image " << count_nonzero(ref);
  }
}

}  // namespace

TEST(Thinning, LeeMatchesScikitImageVoxelForVoxel) {
  TempDir dir("lee");
  expect_same_as_skimage(dir, lee_cases());
}

TEST(Thinning, LeeErasesEvenWidthsAndTheDefaultKeepsThem) {
  Grid g;
  g.size = {14, 14, 30};
  bool lee_erased_something = false;
  for (int w : {2, 4}) {
    const Mask m = bar(g, w);
    const Mask lee = thin(m, ThinningMode::lee);
    const Mask fixed = thin(m, ThinningMode::preserve);
    lee_erased_something |= count_nonzero(lee) == 0;
    EXPECT_GT(count_nonzero(fixed), 10u) << "width " << w;
    // The kept skeleton runs most of the bar's length.
    const Box b = bounding_box(fixed);
    EXPECT_GE(b.hi[2] - b.lo[2], 20) << "width " << w;
  }
  EXPECT_TRUE(lee_erased_something) << "the flaw the default mode fixes did not show";
  // A 2x2x2 cube and a tree of even-width branches: no component vanishes.
  Mask cubes(g, 0);
  for (int q = 0; q < 8; ++q) cubes(2 + (q & 1), 2 + ((q >> 1) & 1), 2 + (q >> 2)) = 1;
  for (std::int64_t k = 10; k < 26; ++k)
    for (int d = 0; d < 2; ++d)
      for (int e = 0; e < 2; ++e) cubes(8 + d, 8 + e, k) = 1;  // a 2x2 bar
  for (std::int64_t i = 8; i < 13; ++i)
    for (int d = 0; d < 2; ++d)
      for (int e = 0; e < 2; ++e) cubes(i, 8 + d, 18 + e) = 1;  // a 2x2 side branch
  const Mask fixed = thin(cubes, ThinningMode::preserve);
  EXPECT_EQ(connected_components(fixed).count(), connected_components(cubes).count());
  EXPECT_GT(fixed(2, 2, 2) + fixed(3, 2, 2) + fixed(2, 3, 2) + fixed(3, 3, 2) + fixed(2, 2, 3) + fixed(3, 2, 3) +
                fixed(2, 3, 3) + fixed(3, 3, 3),
            0);
  // The side branch keeps its tip.
  bool tip = false;
  for (std::int64_t i = 11; i < 13; ++i)
    for (int d = 0; d < 2; ++d)
      for (int e = 0; e < 2; ++e) tip |= fixed(i, 8 + d, 18 + e) != 0;
  EXPECT_TRUE(tip);
}

TEST(ThinningData, LeeMatchesScikitImageOnRealAirwayMasks) {
  LUNGPLAN_REQUIRE_DATA(p1, "med-mpd/Patient1/bronchialTree.nii.gz");
  LUNGPLAN_REQUIRE_DATA(p5, "med-mpd/Patient5/bronchialTree.nii.gz");
  TempDir dir("lee_real");
  std::vector<std::pair<std::string, Mask>> cases;
  cases.emplace_back("p1", io::read_mask(p1));
  cases.emplace_back("p5", io::read_mask(p5));
  expect_same_as_skimage(dir, cases);
}

// Long because the tree built from the truth lumen is compared with the truth tree on each measure.
TEST(Tree, PhantomTruthLumenGivesTheTruthTree) {
  const auto anatomy = phantom::build_anatomy(phantom::Settings{});
  const auto r = phantom::render(anatomy);
  Mask lumen(r.labels.grid, 0);
  for (std::size_t n = 0; n < lumen.data.size(); ++n) lumen.data[n] = r.labels.data[n] == phantom::kAirwayLumen;
  json report;
  const Tree tree = build_tree(thin(lumen, ThinningMode::preserve), lumen, Settings{}, report);
  const auto s = phantom::score_tree(tree, phantom::airway_truth_tree(anatomy), r.labels, 1.0);
  EXPECT_GE(double(s.matched) / s.truth_branches, 0.95);
  EXPECT_LE(s.centreline_mean_mm, 0.5);
  EXPECT_LE(s.radius_error_voxels, 0.5);
  EXPECT_TRUE(s.root_in_trachea);
  // Generations right for 95 % of the matched branches: without splitting the junctions where
  // thinning joins two close bifurcations this was 94.8 %.
  const double right = double(s.generations_right) / s.generations_checked;
  std::printf(
      "matched %d of %d, centreline mean %.3f mm, radius error %.3f voxel, generations right %d of %d (%.1f %%)\n",
      s.matched, s.truth_branches, s.centreline_mean_mm, s.radius_error_voxels, s.generations_right,
      s.generations_checked, 100 * right);
  EXPECT_GE(right, 0.95);
  EXPECT_GT(report.value("junctions_split", 0), 0);
  // The lobes the tree names are the truth's on its matched branches.
  std::printf("lobes named right %d of %d\n", s.lobes_right, s.lobes_checked);
  EXPECT_GE(s.lobes_checked, int(0.9 * s.matched));
  EXPECT_GE(s.lobes_right, int(0.98 * s.lobes_checked));
  // The anatomical depth is the truth's, though spurs may deepen the edges' numbering.
  const int truth_generations = phantom::airway_truth_tree(anatomy).max_generation() + 1;
  std::printf("anatomical generations %d (truth %d), edge generations %d\n",
              report["anatomical_generations"].get<int>(), truth_generations, report["generations"].get<int>());
  EXPECT_NEAR(report["anatomical_generations"].get<int>(), truth_generations, 1);
  EXPECT_LE(report["anatomical_generations"].get<int>(), report["generations"].get<int>());
  // The five lobar bronchi are named, and every airway named lies in its lobe (a point or two
  // at its start may still be in the parent's).
  EXPECT_EQ(report["lobar_bronchi_found"].get<int>(), 5) << report["bronchi"].dump();
  EXPECT_GE(report["segmental_bronchi_found"].get<int>(), 16) << report["bronchi"]["segmental"].dump();
  int named = 0, points = 0, inside = 0;
  for (const auto& e : tree.edges) {
    if (e.lobe.empty()) continue;
    ++named;
    for (const auto& p : e.centreline) {
      const int lobe = anatomy.lobe_of(p);
      if (lobe == phantom::kNoLobe) continue;
      ++points;
      inside += e.lobe == phantom::lobe_name(lobe);
    }
  }
  std::printf("named %d of %zu edges, %d of %d of their points in the lobe named\n", named, tree.edges.size(), inside,
              points);
  EXPECT_GE(named, int(0.9 * double(tree.edges.size())));
  EXPECT_GE(inside, 0.98 * points);
  // Edges are directed away from the root and numbered breadth first.
  for (const auto& e : tree.edges) {
    if (e.parent < 0)
      EXPECT_EQ(e.start, tree.root);
    else
      EXPECT_EQ(tree.edges[std::size_t(e.parent)].end, e.start);
  }
  // B: non-empty and inside the lumen.
  const Reach reach = compute_reach(tree, lumen, RobotSettings{}, ReachSettings{});
  ASSERT_FALSE(reach.b.empty());
  for (const auto& c : reach.b)
    for (double t = 0; t <= c.length; t += 0.5) EXPECT_TRUE(lumen.at_world(c.start + t * c.direction)) << c.edge;
  EXPECT_EQ(reach.b.front().edge, 0);  // the trachea
}

namespace {
// A straight edge of the given length along x from `from`, below `parent`.
TreeEdge straight(Tree& t, int parent, const Vec3& from, const Vec3& dir, double length, double radius) {
  TreeEdge e;
  e.id = int(t.edges.size());
  e.parent = parent;
  e.radius_mm = radius;
  for (double s = 0; s <= length + 1e-9; s += length / 4) e.centreline.push_back(from + s * dir.normalized());
  t.edges.push_back(e);
  return e;
}
}  // namespace

TEST(Tree, AnatomicalGenerationsSkipSpursAndTheirJunctions) {
  // Trachea; two main bronchi; the left one has a 2 mm side spur, then divides in two; the right
  // divides in two, and one of those in two again. Edge generations reach 3 down the left (the
  // spur's junction counts); anatomically the left's pair is generation 2, the right's deepest 3.
  Tree t;
  const Vec3 o = Vec3::Zero(), x = Vec3::UnitX(), y = Vec3::UnitY(), z = Vec3::UnitZ();
  straight(t, -1, o, -z, 100, 8);           // 0 trachea
  straight(t, 0, -100 * z, x - z, 40, 6);   // 1 left main
  straight(t, 0, -100 * z, -x - z, 40, 6);  // 2 right main
  straight(t, 1, o, y, 2, 1);               // 3 spur off the left main
  straight(t, 1, o, x, 20, 5);              // 4 the left main's continuation
  straight(t, 4, o, x + y, 15, 3);          // 5, 6 the left pair
  straight(t, 4, o, x - y, 15, 3);
  straight(t, 2, o, -x + y, 20, 4);  // 7, 8 the right pair
  straight(t, 2, o, -x - y, 20, 4);
  straight(t, 7, o, y, 10, 2);  // 9, 10 below 7
  straight(t, 7, o, -y, 10, 2);
  std::vector<int> gen;
  const json j = anatomical_generations(t, &gen);
  EXPECT_EQ(gen, (std::vector<int>{0, 1, 1, -1, 1, 2, 2, 2, 2, 3, 3}));
  EXPECT_EQ(j["anatomical_generations"].get<int>(), 4);
  EXPECT_EQ(j["side_spurs"].get<int>(), 1);
  EXPECT_EQ(j["branches_per_anatomical_generation"], json({1, 2, 4, 2}));
  // A side branch longer than twice its parent's radius is real: the left main then divides in three (the continuation
  // and the branch), so its continuation is one generation deeper.
  t.edges[3].centreline = {o, 15.0 * y};
  anatomical_generations(t, &gen);
  EXPECT_EQ(gen[3], 2);
  EXPECT_EQ(gen[4], 2);
  EXPECT_EQ(gen[5], 3);
}

namespace {
// An edge from its parent's end (the origin for a root) along dir.
int grow(Tree& t, int parent, const Vec3& dir, double length, double radius) {
  const Vec3 from = parent < 0 ? Vec3::Zero() : t.edges[std::size_t(parent)].centreline.back();
  return straight(t, parent, from, dir, length, radius).id;
}
}  // namespace

// Long because the one synthetic tree's lobar and segmental names are checked branch by branch.
TEST(Tree, LobarAndSegmentalBronchiAreNamedByTopologyAndDirection) {
  // LPS: +x left, +y back, +z up. The right lower lobe's superior segment leaves the bronchus
  // intermedius backward before the middle lobe's bronchus runs forward.
  Tree t;
  const int trachea = grow(t, -1, {0, 0, -1}, 100, 8);
  const int right = grow(t, trachea, {-1, 0, -1}, 30, 6);
  const int left = grow(t, trachea, {1, 0, -1}, 45, 5);
  const int rul = grow(t, right, {-1, 0, 1}, 25, 4);
  const int intermedius = grow(t, right, {0, 0, -1}, 25, 5);
  const int superior = grow(t, intermedius, {0, 1, 0}, 20, 3);
  const int trunk = grow(t, intermedius, {0, -0.3, -1}, 15, 4);
  const int rml = grow(t, trunk, {-0.5, -1, -0.3}, 25, 3);
  const int basal = grow(t, trunk, {0, 0.2, -1}, 40, 4);
  const int lul = grow(t, left, {1, -0.3, 1}, 30, 4);
  const int lll = grow(t, left, {0.3, 0.2, -1}, 50, 4);
  // The left upper lobe divides in four, and a 2 mm spur leaves one of its segments.
  const int upper = grow(t, lul, {0, 0, 1}, 20, 3);
  const int lingula = grow(t, lul, {0.5, -1, -0.5}, 20, 3);
  for (int parent : {upper, lingula}) {
    grow(t, parent, {1, 0, 1}, 12, 2);
    grow(t, parent, {0, -1, 1}, 12, 2);
  }
  const int spur = grow(t, upper, {0, 1, 0}, 2, 1);
  // The right upper lobe's bronchus gives off a 9 mm branch, too short to be a segment, and runs
  // on to divide in two: those two are its segments, the short branch passed by.
  const int short_branch = grow(t, rul, {-1, 1, 0}, 9, 2);
  const int rul_trunk = grow(t, rul, {-1, 0, 1}, 30, 3);
  const int apical = grow(t, rul_trunk, {0, 0, 1}, 15, 2);
  const int posterior = grow(t, rul_trunk, {-1, 1, 0}, 15, 2);
  const json j = name_bronchi(t);
  const json& b = j["bronchi"];
  EXPECT_EQ(j["lobar_bronchi_found"].get<int>(), 5) << b.dump();
  EXPECT_EQ(b["lobar"]["RUL"]["edge"].get<int>(), rul);
  EXPECT_EQ(b["lobar"]["RML"]["edge"].get<int>(), rml);
  EXPECT_EQ(b["lobar"]["LUL"]["edge"].get<int>(), lul);
  EXPECT_EQ(b["lobar"]["LLL"]["edge"].get<int>(), lll);
  EXPECT_EQ(b["lobar"]["RLL"]["branches"].get<int>(), 2);  // its superior segment and the basal trunk
  for (int e : {trachea, right, left, intermedius, trunk}) EXPECT_EQ(t.edges[std::size_t(e)].lobe, "") << e;
  EXPECT_EQ(t.edges[std::size_t(superior)].lobe, "RLL");
  EXPECT_EQ(t.edges[std::size_t(basal)].lobe, "RLL");
  EXPECT_EQ(t.edges[std::size_t(spur)].lobe, "LUL");
  // The left upper lobe's four segments (the spur is none), the right lower lobe's two branches,
  // the right upper lobe's two; the others do not divide.
  EXPECT_EQ(b["segmental"]["LUL"]["found"].get<int>(), 4);
  EXPECT_EQ(b["segmental"]["RLL"]["found"].get<int>(), 2);
  EXPECT_EQ(b["segmental"]["RUL"]["found"].get<int>(), 2);
  EXPECT_EQ(b["segmental"]["RUL"]["edges"], json({apical, posterior}));
  EXPECT_EQ(t.edges[std::size_t(short_branch)].lobe, "RUL");
  EXPECT_EQ(b["segmental"]["RML"]["found"].get<int>(), 0);
  EXPECT_EQ(j["segmental_bronchi_found"].get<int>(), 8);
  // The QC image draws each lobe in its colour (BGR) and the central airways grey.
  Grid g;
  g.size = {200, 200, 300};
  g.origin = Vec3(-100, -100, -250);
  const cv::Mat img = draw::tree_by_lobe(t, g, "test");
  for (const auto& [lobe, bgr] : std::vector<std::pair<std::string, cv::Vec3b>>{{"RUL", {60, 60, 230}},
                                                                                {"RML", {0, 165, 255}},
                                                                                {"RLL", {0, 220, 220}},
                                                                                {"LUL", {80, 200, 80}},
                                                                                {"LLL", {230, 140, 40}},
                                                                                {"central", {190, 190, 190}}}) {
    int pixels = 0;
    for (int r = 0; r < img.rows; ++r)
      for (int c = 0; c < img.cols; ++c) pixels += img.at<cv::Vec3b>(r, c) == bgr;
    EXPECT_GT(pixels, 20) << lobe;
  }
  // With no middle lobe's branch running forward the middle lobe is missing, and the reason said.
  t.edges[std::size_t(rml)].centreline = {t.edges[std::size_t(rml)].centreline.front(),
                                          t.edges[std::size_t(rml)].centreline.front() + Vec3(-25, 5, 0)};
  const json k = name_bronchi(t);
  EXPECT_EQ(k["lobar_bronchi_found"].get<int>(), 4);
  EXPECT_EQ(k["bronchi"]["missing"], json::array({"RML"}));
  EXPECT_NE(k["bronchi"].value("reason", "").find("forward"), std::string::npos);
  EXPECT_EQ(t.edges[std::size_t(rml)].lobe, "RLL");
  // A trachea alone names nothing, and says why.
  Tree alone;
  grow(alone, -1, {0, 0, -1}, 100, 8);
  const json a = name_bronchi(alone);
  EXPECT_EQ(a["lobar_bronchi_found"].get<int>(), 0);
  EXPECT_NE(a["bronchi"].value("reason", "").find("trachea"), std::string::npos);
}

TEST(Tree, CyclesAreBrokenAndReported) {
  Grid g;
  g.size = {40, 40, 60};
  Mask m(g, 0);
  auto tube = [&](Vec3 a, Vec3 b, double r) {
    for (std::int64_t k = 0; k < 60; ++k)
      for (std::int64_t j = 0; j < 40; ++j)
        for (std::int64_t i = 0; i < 40; ++i) {
          const Vec3 p{double(i), double(j), double(k)};
          const Vec3 ab = b - a;
          const double t = std::clamp((p - a).dot(ab) / ab.squaredNorm(), 0.0, 1.0);
          if ((p - (a + t * ab)).norm() <= r) m(i, j, k) = 1;
        }
  };
  tube({20, 20, 58}, {20, 20, 40}, 3.5);  // trachea
  tube({20, 20, 40}, {10, 20, 20}, 2.5);
  tube({20, 20, 40}, {30, 20, 20}, 2.5);
  tube({10, 20, 20}, {30, 20, 20}, 1.5);  // closes a loop
  tube({10, 20, 20}, {8, 20, 5}, 2.0);
  tube({30, 20, 20}, {32, 20, 5}, 2.0);
  json report;
  const Tree t = build_tree(thin(m, ThinningMode::preserve), m, Settings{}, report);
  EXPECT_EQ(report["cycles_broken"].size(), 1u) << report.dump();
  EXPECT_GT(t.node(t.root).position.z(), 50);
  EXPECT_EQ(t.edges.size() + 1, t.nodes.size());  // a tree
}

TEST(SkeletonCli, EmptyMaskNoTubeAndDisjointBlobs) {
  TempDir dir("skcli");
  Grid g;
  g.size = {30, 30, 30};
  io::write(dir / "empty.nii.gz", Mask(g, 0));
  auto r = test::run_tool("lungplan-skeleton",
                          "--airways " + (dir / "empty.nii.gz").string() + " --out " + (dir / "a").string());
  EXPECT_EQ(r.exit_code, 3) << r.err;
  EXPECT_NE(r.err.find("empty"), std::string::npos) << r.err;
  Mask cube(g, 0);
  for (std::int64_t k = 10; k < 18; ++k)
    for (std::int64_t j = 10; j < 18; ++j)
      for (std::int64_t i = 10; i < 18; ++i) cube(i, j, k) = 1;
  io::write(dir / "cube.nii.gz", cube);
  r = test::run_tool("lungplan-skeleton",
                     "--airways " + (dir / "cube.nii.gz").string() + " --out " + (dir / "b").string());
  EXPECT_EQ(r.exit_code, 3) << r.err;
  EXPECT_NE(r.err.find("tube-like"), std::string::npos) << r.err;
  Mask two(g, 0);
  for (std::int64_t k = 2; k < 28; ++k) two(6, 6, k) = two(7, 6, k) = two(20, 20, k) = 1;
  for (std::int64_t k = 2; k < 12; ++k) two(22, 22, k) = 1;
  io::write(dir / "two.nii.gz", two);
  r = test::run_tool("lungplan-skeleton",
                     "--airways " + (dir / "two.nii.gz").string() + " --out " + (dir / "c").string());
  EXPECT_EQ(r.exit_code, 0) << r.err;
  const Tree t = Tree::read(dir / "c/airway_tree.json");
  EXPECT_EQ(t.extra["stats"]["components"], 3);
  EXPECT_TRUE(t.extra["stats"].contains("warning"));
}

// Three separate parts, each an even number of voxels wide (a 2 x 2 bar, a 4 x 4 bar, a 6-voxel
// cube: 816 voxels in a 40^3 grid). Lee et al.'s thinning, as scikit-image runs it, erases them
// all: --thinning lee is refused saying so (it said the mask held no object voxels), and the
// default thinning keeps a skeleton in every part.
TEST(SkeletonCli, SeveralEvenWidthPartsUnderLeeAreRefusedTruthfully) {
  TempDir dir("skcli-parts");
  Grid g;
  g.size = {40, 40, 40};
  Mask m(g, 0);
  const auto box = [&](std::array<std::int64_t, 3> lo, std::array<std::int64_t, 3> hi) {
    for (std::int64_t k = lo[2]; k < hi[2]; ++k)
      for (std::int64_t j = lo[1]; j < hi[1]; ++j)
        for (std::int64_t i = lo[0]; i < hi[0]; ++i) m(i, j, k) = 1;
  };
  box({5, 5, 5}, {7, 7, 35});
  box({15, 15, 5}, {19, 19, 35});
  box({28, 28, 10}, {34, 34, 16});
  ASSERT_EQ(count_nonzero(m), 816u);
  io::write(dir / "parts.nii.gz", m);
  const std::string in = "--airways " + (dir / "parts.nii.gz").string();
  auto r = test::run_tool("lungplan-skeleton", in + " --out " + (dir / "lee").string() + " --thinning lee");
  EXPECT_EQ(r.exit_code, 3) << r.err;
  EXPECT_EQ(r.err.find("holds no object voxels"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("816 voxels in 3 part(s)"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("even number of voxels wide"), std::string::npos) << r.err;
  EXPECT_FALSE(std::filesystem::exists(dir / "lee/airway_tree.json"));
  r = test::run_tool("lungplan-skeleton", in + " --out " + (dir / "default").string());
  EXPECT_EQ(r.exit_code, 0) << r.err;
  const Mask skel = io::read_mask(dir / "default/skeleton.nii.gz");
  for (const std::array<std::int64_t, 3> at : {std::array<std::int64_t, 3>{6, 6, 20}, {17, 17, 20}, {31, 31, 13}}) {
    bool near = false;
    for (std::int64_t k = at[2] - 12; k <= at[2] + 12 && !near; ++k)
      for (std::int64_t j = at[1] - 3; j <= at[1] + 3 && !near; ++j)
        for (std::int64_t i = at[0] - 3; i <= at[0] + 3 && !near; ++i) near = g.contains(i, j, k) && skel(i, j, k);
    EXPECT_TRUE(near) << "no skeleton in the part at " << at[0] << "," << at[1] << "," << at[2];
  }
}

TEST(TreeData, MedMpdAndRicordTreesAreRootedWithoutCycles) {
  LUNGPLAN_REQUIRE_DATA(p1, "med-mpd/Patient1/bronchialTree.nii.gz");
  LUNGPLAN_REQUIRE_DATA(p5, "med-mpd/Patient5/bronchialTree.nii.gz");
  for (const auto& path : {p1, p5}) {
    const Mask m = io::read_mask(path);
    json report;
    const Tree t = build_tree(thin(m, ThinningMode::preserve), m, Settings{}, report);
    EXPECT_EQ(t.edges.size() + 1, t.nodes.size()) << path;
    EXPECT_GE(report["generations"].get<int>(), 5) << path;
    // The experts' trees show every lobar bronchus and most segmental ones (P1 16, P5 17 of 18).
    EXPECT_EQ(report["lobar_bronchi_found"].get<int>(), 5) << path << report["bronchi"].dump();
    EXPECT_GE(report["segmental_bronchi_found"].get<int>(), 15) << path << report["bronchi"]["segmental"].dump();
    const json& lobar = report["bronchi"]["lobar"];
    if (lobar.contains("RUL") && lobar.contains("RLL")) {
      EXPECT_GT(lobar["RUL"]["direction"][2].get<double>(), lobar["RLL"]["direction"][2].get<double>()) << path;
    }
    const Reach reach = compute_reach(t, m, RobotSettings{}, ReachSettings{});
    EXPECT_FALSE(reach.b.empty()) << path;
    for (const auto& c : reach.b) EXPECT_TRUE(m.at_world(c.start + 0.5 * c.length * c.direction)) << path;
  }
}
