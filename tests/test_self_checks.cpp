// The segmentation's and the skeleton's self-checks on purpose-made failures: a chest wall open in
// a band of slices (the lungs there were lost: mended), a band of slices with no lung (refused),
// one lung over both sides (refused), and a narrow stub above a wide trachea at the tree's top
// (the root moved to the trachea, so that the scope fits: mended). With the mends, the plans
// pass lungplan-verify --truth against the masks of the unbroken case.
#include <sstream>

#include <gtest/gtest.h>

#include "core/io.hpp"
#include "core/json.hpp"
#include "core/morphology.hpp"
#include "segmentation/internal.hpp"
#include "tests/helpers.hpp"

using namespace lungplan;
namespace stdfs = std::filesystem;

namespace {

// The workspace's masks in the Med-MPD layout, for lungplan-verify --truth.
void write_truth(const stdfs::path& ws, const stdfs::path& truth) {
  stdfs::create_directories(truth);
  const Mask lungs = io::read_mask(ws / "segmentation/lungs.nii.gz");
  Mask inside(lungs.grid, 0);
  for (std::size_t n = 0; n < lungs.data.size(); ++n) inside.data[n] = lungs.data[n] != 0;
  io::write(truth / "pleuralBoundary.nii.gz", inside);
  io::write(truth / "lobes.nii.gz", lungs);
  io::write(truth / "vessels.nii.gz", io::read_mask(ws / "segmentation/vessels.nii.gz"));
  io::write(truth / "bronchialTree.nii.gz", io::read_mask(ws / "segmentation/airways.nii.gz"));
}

std::string nodule1_point(const stdfs::path& ws) {
  for (const auto& line : [&] {
         std::vector<std::string> out;
         std::istringstream in(test::read_text(ws / "phantom/targets.csv"));
         for (std::string l; std::getline(in, l);) out.push_back(l);
         return out;
       }())
    if (line.rfind("nodule1,", 0) == 0) return "[" + line.substr(8) + "]";
  return "";
}

}  // namespace

TEST(SelfChecks, ABandWithoutLungAndOneLungOverBothSidesAreRefused) {
  Grid g;
  g.size = {40, 20, 40};
  Mask body(g, 1), lungs(g, 0);
  for (std::int64_t k = 5; k < 35; ++k)
    for (std::int64_t j = 5; j < 15; ++j) {
      for (std::int64_t i = 4; i < 16; ++i) lungs(i, j, k) = 1;
      for (std::int64_t i = 24; i < 36; ++i) lungs(i, j, k) = 2;
    }
  json checks;
  EXPECT_EQ(segmentation::detail::check_lungs(lungs, body, checks), "");
  EXPECT_EQ(checks["lung_band"], "none");
  for (std::int64_t k = 14; k < 20; ++k)
    for (std::int64_t j = 0; j < 20; ++j)
      for (std::int64_t i = 0; i < 40; ++i) lungs(i, j, k) = 0;
  const std::string band = segmentation::detail::check_lungs(lungs, body, checks);
  EXPECT_NE(band.find("no lung in axial slices 14 to 19"), std::string::npos) << band;
  EXPECT_NE(band.find("6 slices"), std::string::npos) << band;
  Mask one(g, 0);
  for (std::int64_t k = 5; k < 35; ++k)
    for (std::int64_t j = 5; j < 15; ++j)
      for (std::int64_t i = 4; i < 36; ++i) one(i, j, k) = 1;
  const std::string both = segmentation::detail::check_lungs(one, body, checks);
  EXPECT_NE(both.find("one lung was found"), std::string::npos) << both;
}

// The small phantom's CT with its chest wall cut through (air from the right lung to the outside)
// in ten slices: the torso's outline does not close there and would leave the lungs out of the
// body. The segmentation closes the ring, keeps those slices' lungs, and nodule1's plan passes
// --truth against the unbroken case's masks.
TEST(SelfChecks, AChestWallOpenInABandOfSlicesKeepsItsLungs) {
  test::TempDir dir("self-check-wall");
  test::copy_small_workspace(dir);
  const stdfs::path ws = dir / "ws";
  ASSERT_TRUE(stdfs::exists(ws / "reach/reach.json")) << "the small workspace fixture is missing";
  CtVolume ct = io::read_ct(ws / "phantom/ct.nii.gz");
  const Mask lungs = io::read_mask(ws / "segmentation/lungs.nii.gz");
  const Grid& g = ct.grid;
  // The right lung's middle slice and row, and its edge toward the volume's i = 0.
  std::int64_t k_lo = g.size[2], k_hi = -1;
  for (std::int64_t k = 0; k < g.size[2]; ++k)
    for (std::int64_t j = 0; j < g.size[1]; ++j)
      for (std::int64_t i = 0; i < g.size[0]; ++i)
        if (lungs(i, j, k) == 1) k_lo = std::min(k_lo, k), k_hi = std::max(k_hi, k);
  ASSERT_GT(k_hi, k_lo + 20);
  const std::int64_t k0 = (k_lo + k_hi) / 2 - 5;
  for (std::int64_t k = k0; k < k0 + 10; ++k) {
    std::int64_t jc = -1, edge = -1;
    for (std::int64_t j = 0; j < g.size[1] && jc < 0; ++j)
      for (std::int64_t i = 0; i < g.size[0]; ++i)
        if (lungs(i, j, k) == 1 && lungs(i, j + 3 < g.size[1] ? j + 3 : j, k) == 1) {
          jc = j + 3;
          break;
        }
    ASSERT_GE(jc, 0);
    for (std::int64_t i = 0; i < g.size[0]; ++i)
      if (lungs(i, jc, k) == 1) edge = edge < 0 ? i : edge;
    for (std::int64_t j = jc - 1; j <= jc + 1; ++j)
      for (std::int64_t i = 0; i <= edge; ++i) ct(i, j, k) = -1000;
  }
  io::write(dir / "open-wall.nii.gz", ct);
  write_truth(ws, dir / "truth");
  test::write_text(dir / "run.yaml",
                   "workspace: ws-open\nthreads: 1\ninput:\n  ct: " + (dir / "open-wall.nii.gz").string() +
                       "\nplanner:\n  time_limit: 5\n  first_only: true\ntargets:\n  points: [" + nodule1_point(ws) +
                       "]\n");
  auto r = test::run_tool("lungplan", "run " + (dir / "run.yaml").string() + " --until plan -q");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const json report = read_json_file(dir / "ws-open/segmentation/manifest.json").at("report");
  EXPECT_GT(report.at("body").at("torso_mended_ml").get<double>(), 5.0) << report.at("body").dump();
  EXPECT_EQ(report.at("self_checks").at("lung_band"), "none");
  const Mask found = io::read_mask(dir / "ws-open/segmentation/lungs.nii.gz");
  for (std::int64_t k = k0; k < k0 + 10; ++k) {
    std::uint64_t right = 0;
    for (std::int64_t j = 0; j < g.size[1]; ++j)
      for (std::int64_t i = 0; i < g.size[0]; ++i) right += found(i, j, k) != 0;
    EXPECT_GT(right, 100u) << "slice " << k << " lost its lungs";
  }
  r = test::run_tool("lungplan-verify", "--workspace " + (dir / "ws-open").string() + " --no-ct-check --truth " +
                                            (dir / "truth").string());
  EXPECT_EQ(r.exit_code, 0) << r.out << r.err;
  EXPECT_NE(r.out.find("1 plan file(s) checked, 0 invalid, 0 without a plan"), std::string::npos) << r.out;
}

// The small phantom's airways with their top 20 slices taken away and two stubs one voxel wide
// rising 12 and 10 voxels (18 and 15 mm, longer than spurs) above the trachea's new top: the
// top-most end is a stub's, where no scope fits. The
// skeleton drops it and roots the tree in the trachea; B is there, and nodule1's plan passes
// --truth against the masks before the edit.
TEST(SelfChecks, ANarrowStubAboveTheTracheaIsNotTheRoot) {
  test::TempDir dir("self-check-stub");
  test::copy_small_workspace(dir);
  const stdfs::path ws = dir / "ws";
  ASSERT_TRUE(stdfs::exists(ws / "reach/reach.json")) << "the small workspace fixture is missing";
  write_truth(ws, dir / "truth");
  Mask air = io::read_mask(ws / "segmentation/airways.nii.gz");
  const Grid& g = air.grid;
  std::int64_t top = -1;
  for (std::int64_t k = 0; k < g.size[2]; ++k)
    for (std::size_t n = std::size_t(k * g.size[0] * g.size[1]); n < std::size_t((k + 1) * g.size[0] * g.size[1]); ++n)
      if (air.data[n]) top = k;
  ASSERT_GT(top, 20);
  const std::int64_t cut = top - 20;
  double si = 0, sj = 0, c = 0;
  for (std::int64_t k = cut + 1; k <= top; ++k)
    for (std::int64_t j = 0; j < g.size[1]; ++j)
      for (std::int64_t i = 0; i < g.size[0]; ++i)
        if (air(i, j, k)) {
          if (k == cut + 1) si += double(i), sj += double(j), c += 1;
          air(i, j, k) = 0;
        }
  ASSERT_GT(c, 0);
  const std::int64_t ci = std::llround(si / c), cj = std::llround(sj / c);
  // Two stubs from the trachea's new top, one straight up and one up and aside, so that the
  // junction they meet at is no bend in one tube (which the tree's root edge would just run on
  // through).
  for (std::int64_t d = 1; d <= 12; ++d) air(ci, cj, cut + d) = 1;
  for (std::int64_t d = 1; d <= 10; ++d) air(ci + d, cj, cut + d) = 1;
  io::write(ws / "segmentation/airways.nii.gz", air);
  auto r = test::run_tool("lungplan", "adopt " + (ws / "segmentation/airways.nii.gz").string());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  test::write_text(dir / "run.yaml",
                   "workspace: ws\nthreads: 1\ninput:\n  phantom: {seed: 3, preset: small}\n"
                   "planner:\n  time_limit: 5\n  first_only: true\n");
  r = test::run_tool("lungplan", "run " + (dir / "run.yaml").string() + " --until plan -q");
  ASSERT_TRUE(r.exit_code == 0 || r.exit_code == 4) << r.err;
  const json tree = read_json_file(ws / "skeleton/airway_tree.json");
  ASSERT_TRUE(tree.at("stats").contains("root_stubs_dropped")) << tree.at("stats").dump().substr(0, 800);
  EXPECT_LT(tree.at("stats").at("root_stubs_dropped").at(0).at("radius_mm").get<double>(), 2.0);
  EXPECT_TRUE(tree.at("stats").at("self_checks").at("ok").get<bool>());
  EXPECT_GT(read_json_file(ws / "reach/reach.json").at("B").size(), 0u);
  const json plan = read_json_file(ws / "plans/nodule1.json");
  ASSERT_EQ(plan.at("status"), "found") << plan.dump().substr(0, 400);
  r = test::run_tool("lungplan-verify", "--workspace " + ws.string() + " --no-ct-check --truth " +
                                            (dir / "truth").string() + " " + (ws / "plans/nodule1.json").string());
  EXPECT_EQ(r.exit_code, 0) << r.out << r.err;
}
