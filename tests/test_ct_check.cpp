// The CT as the last word on a plan (planner/ct_check.hpp, core/tissue.hpp): soft tissue on a
// path that no mask holds refuses the plan in lungplan-verify, and the planner routes round it;
// lungplan-verify --truth checks plans against another set of masks.
#include <cmath>
#include <random>

#include <gtest/gtest.h>

#include "core/artifacts.hpp"
#include "core/io.hpp"
#include "core/json.hpp"
#include "core/tissue.hpp"
#include "planner/batch.hpp"
#include "planner/ct_check.hpp"
#include "planner/plan.hpp"
#include "tests/helpers.hpp"

using namespace lungplan;
using namespace lungplan::planner;
namespace stdfs = std::filesystem;

namespace {

// Poses every 0.5 mm on the segment a -> b.
std::vector<Pose> straight(const Vec3& a, const Vec3& b) {
  std::vector<Pose> out;
  const Vec3 t = (b - a).normalized();
  const int n = int(std::ceil((b - a).norm() / 0.5));
  for (int i = 0; i <= n; ++i) out.push_back({a + (b - a) * (double(i) / n), t});
  return out;
}

// A 1 mm grid of parenchyma (-850 HU) holding a cylinder of blood (40 HU) of radius r round the
// line through c along `axis`.
CtVolume parenchyma_with_vessel(const Vec3& c, const Vec3& axis, double r) {
  Grid g;
  g.size = {60, 60, 60};
  CtVolume ct(g, -850);
  for (std::int64_t k = 0; k < 60; ++k)
    for (std::int64_t j = 0; j < 60; ++j)
      for (std::int64_t i = 0; i < 60; ++i) {
        const Vec3 d = g.to_world(i, j, k) - c;
        if ((d - d.dot(axis) * axis).norm() <= r) ct(i, j, k) = 40;
      }
  return ct;
}

TissueStats stats(double threshold) {
  TissueStats s;
  s.parenchyma_hu = -850;
  s.soft_hu = 40;
  s.threshold_hu = threshold;
  return s;
}

bool names(const CtVerdict& v, const std::string& what) {
  for (const auto& m : v.violations)
    if (m.find(what) != std::string::npos) return true;
  return false;
}

}  // namespace

// A needle across a vessel the masks do not hold is refused, naming the needle and the HU; one
// passing 3 mm from its axis (1.5 mm from its wall, beyond the needle's radius) is not; one ending
// inside a nodule (the target's own tissue) is not; the tube is let through the wall it pierces
// beside the lumen but refused across tissue beyond it.
TEST(CtCheck, SoftTissueOnThePathIsRefusedButNotTheTargetsOwn) {
  const CtVolume ct = parenchyma_with_vessel({30, 30, 30}, Vec3::UnitX(), 1.5);
  CtCheckInputs in;
  in.ct = &ct;
  in.tissue = stats(-405);
  in.needle_radius_mm = 0.5;
  Plan across;
  across.needle = straight({30, 30, 10}, {30, 30, 50});
  across.target = across.needle.back().p;
  const CtVerdict hit = check_ct(across, in);
  ASSERT_FALSE(hit.violations.empty());
  EXPECT_TRUE(names(hit, "soft tissue on the needle's path")) << hit.violations.front();
  EXPECT_TRUE(names(hit, "40 HU")) << hit.violations.front();
  Plan beside;
  beside.needle = straight({30, 33, 10}, {30, 33, 50});
  beside.target = beside.needle.back().p;
  EXPECT_TRUE(check_ct(beside, in).violations.empty()) << check_ct(beside, in).violations.front();
  // Into a nodule round the target (no vessel on the way): the nodule is soft tissue, the target's own.
  CtVolume nodule = parenchyma_with_vessel({30, 30, 30}, Vec3::UnitX(), -1);
  for (std::int64_t k = 0; k < 60; ++k)
    for (std::int64_t j = 0; j < 60; ++j)
      for (std::int64_t i = 0; i < 60; ++i)
        if ((nodule.grid.to_world(i, j, k) - Vec3(30, 10, 30)).norm() <= 4) nodule(i, j, k) = 30;
  in.ct = &nodule;
  Plan into;
  into.needle = straight({30, 45, 30.5}, {30, 10, 30.5});
  into.target = into.needle.back().p;
  const CtVerdict inside = check_ct(into, in);
  EXPECT_TRUE(inside.violations.empty()) << inside.violations.front();
  EXPECT_GT(inside.measures["ct"]["needle_target_tissue_mm"].get<double>(), 3.0);
  EXPECT_FALSE(inside.measures["ct"]["needle_hu"].empty());
  // The tube: a lumen along z at x = y = 15 (radius 2 mm) in a wall of 1 mm of 40 HU, and a vessel
  // further out.
  Grid g = ct.grid;
  Mask lumen(g, 0);
  CtVolume walled = ct.clone();
  for (std::int64_t k = 0; k < 60; ++k)
    for (std::int64_t j = 0; j < 60; ++j)
      for (std::int64_t i = 0; i < 60; ++i) {
        const double r = std::hypot(double(i) - 15, double(j) - 15);
        if (r <= 2)
          lumen(i, j, k) = 1, walled(i, j, k) = -1000;
        else if (r <= 3)
          walled(i, j, k) = 40;
      }
  in.ct = &walled;
  in.airways = &lumen;
  in.airway_wall_mm = 1.5;
  in.tube_radius_mm = 0.5;
  Plan pierce;
  pierce.tube = straight({15, 15, 40}, {15, 24, 40});  // out of the lumen, through the wall, into parenchyma
  EXPECT_TRUE(check_ct(pierce, in).violations.empty()) << check_ct(pierce, in).violations.front();
  Plan through;
  through.tube = straight({15, 15, 30}, {15, 40, 30});  // on across the vessel at y = 30
  EXPECT_TRUE(names(check_ct(through, in), "soft tissue on the tube's path"));
}

// A noisy CT (0.8 x 0.8 x 1.25 mm, oblique) with two vessels, a lumen and its wall, and lungs
// that are a box inside the grid (so that the distances' box ends inside it too).
struct ShortcutScene {
  CtVolume ct;
  Mask lumen, lungs;
  explicit ShortcutScene(std::mt19937& rng) {
    Grid g;
    g.size = {50, 50, 36};
    g.spacing = Vec3(0.8, 0.8, 1.25);
    g.direction = Eigen::AngleAxisd(0.2, Vec3(1, 1, 0).normalized()).toRotationMatrix();
    ct = CtVolume(g, -850), lumen = Mask(g, 0), lungs = Mask(g, 0);
    std::normal_distribution<double> noise(0, 25);
    for (std::size_t n = 0; n < ct.data.size(); ++n) {
      const Index3 q = g.unlinear(n);
      const Vec3 x = g.to_world(q[0], q[1], q[2]);
      double hu = -850 + noise(rng);
      if ((x - Vec3(x.x(), 14, 20)).norm() <= 1.2 || (x - Vec3(24, x.y(), 26)).norm() <= 0.7) hu = 40 + noise(rng);
      const double r = std::hypot(x.x() - 30, x.y() - 28);
      if (r <= 2)
        lumen.data[n] = 1, hu = -1000;
      else if (r <= 3)
        hu = 30;
      ct.data[n] = std::int16_t(std::lround(hu));
      lungs.data[n] = q[2] >= 14 && q[2] < 24 && q[0] >= 12 && q[0] < 46;
    }
  }
};

// The distances to the voxels above the threshold: lower bounds within a step of the brute-force
// distance (or the cap) over the lungs' box and 12 mm round it, 0 beyond it, the same computed
// five slices at a time as in one pass.
TEST(CtCheck, TheDistancesToTissueAreLowerBoundsWithinAStep) {
  std::mt19937 rng(11);
  const ShortcutScene scene(rng);
  const CtVolume& ct = scene.ct;
  const Grid& g = ct.grid;
  const auto hot = CtBlocks::build(ct, -405, scene.lungs);
  ASSERT_FALSE(hot->hot.empty());
  EXPECT_EQ(CtBlocks::build(ct, -405, scene.lungs, 5)->hot, hot->hot);
  EXPECT_GT(hot->hot_lo[2], 0);  // the box trusted stops inside the grid
  EXPECT_LT(hot->hot_lo[2] + hot->hot_size[2], 36);
  std::vector<Vec3> above;
  for (std::size_t n = 0; n < ct.data.size(); ++n)
    if (ct.data[n] > -405) {
      const Index3 q = g.unlinear(n);
      above.push_back(g.to_world(q[0], q[1], q[2]));
    }
  std::uniform_int_distribution<std::int64_t> pick_i(0, 49), pick_k(0, 35);
  int inside = 0;
  for (int trial = 0; trial < 300; ++trial) {
    const std::int64_t i = pick_i(rng), j = pick_i(rng), k = pick_k(rng);
    const Vec3 x = g.to_world(i, j, k);
    double truth = INFINITY;
    for (const Vec3& y : above) truth = std::min(truth, (y - x).norm());
    const double d = hot->hot_distance(i, j, k);
    EXPECT_LE(d, truth + 1e-6) << i << " " << j << " " << k;
    if (k < hot->hot_lo[2] || k >= hot->hot_lo[2] + hot->hot_size[2]) {
      EXPECT_EQ(d, 0.0);
    } else {
      ++inside;
      EXPECT_GE(d, std::min(truth, CtBlocks::kHotCapMm) - CtBlocks::kHotStepMm - 1e-6) << i << " " << j << " " << k;
    }
  }
  EXPECT_GT(inside, 100);
}

// The planner's shortcuts give the checker's verdict: on 400 random straight needles and tubes
// through that CT, ct_clear (it stops at the first violation) agrees with check_ct, with and
// without the block bounds and a margin, and in the lungs alone with the distances; neither
// changes check_ct's verdict. About half the paths are refused, so that both answers are asked.
TEST(CtCheck, TheShortcutsGiveTheFullChecksVerdict) {
  std::mt19937 rng(11);
  const ShortcutScene scene(rng);
  const auto blocks = CtBlocks::build(scene.ct);
  const auto hot = CtBlocks::build(scene.ct, -405, scene.lungs);
  std::uniform_real_distribution<double> at(2, 38);
  int refused = 0, refused_in_lungs = 0;
  for (int trial = 0; trial < 400; ++trial) {
    CtCheckInputs in;
    in.ct = &scene.ct;
    in.tissue = stats(-405);
    in.airways = &scene.lumen;
    in.margin_mm = trial % 2 ? 0.25 : 0.0;
    const Vec3 a(at(rng), at(rng), at(rng)), b(at(rng), at(rng), at(rng));
    Plan plan;
    if (trial % 3 == 0) {
      plan.tube = straight(Vec3(30, 28, a.z()), b);
    } else {
      plan.needle = straight(a, b);
      plan.target = b;
    }
    const bool full = check_ct(plan, in).violations.empty();
    EXPECT_EQ(ct_clear(plan, in), full) << "trial " << trial << " without block bounds";
    in.blocks = blocks.get();
    EXPECT_EQ(check_ct(plan, in).violations.empty(), full) << "trial " << trial << " with block bounds";
    EXPECT_EQ(ct_clear(plan, in), full) << "trial " << trial << " with block bounds";
    refused += !full;
    in.lungs = &scene.lungs;
    in.blocks = nullptr;
    const bool in_lungs = check_ct(plan, in).violations.empty();
    in.blocks = hot.get();
    EXPECT_EQ(check_ct(plan, in).violations.empty(), in_lungs) << "trial " << trial << " with distances";
    EXPECT_EQ(ct_clear(plan, in), in_lungs) << "trial " << trial << " with distances";
    refused_in_lungs += !in_lungs;
  }
  EXPECT_GT(refused, 80);
  EXPECT_LT(refused, 320);
  EXPECT_GT(refused_in_lungs, 40);
}

// The scan's threshold follows the scan: halfway from its parenchyma to its vessels, and at least
// six spreads of the parenchyma above it when the noise is high.
TEST(CtCheck, TheThresholdIsTheScansOwn) {
  Grid g;
  g.size = {40, 40, 40};
  CtVolume ct(g, -850);
  Mask lungs(g, 1), vessels(g, 0);
  for (std::int64_t k = 5; k < 35; ++k)
    for (std::int64_t j = 14; j < 26; ++j)
      for (std::int64_t i = 14; i < 26; ++i) ct(i, j, k) = 60, vessels(i, j, k) = 1;
  TissueStats s = tissue_stats(ct, lungs, &vessels, &vessels);
  EXPECT_NEAR(s.parenchyma_hu, -850, 1e-9);
  EXPECT_NEAR(s.soft_hu, 60, 1e-9);
  EXPECT_NEAR(s.threshold_hu, -395, 1e-9);
  // Noisy parenchyma: a spread of about 100 HU puts the threshold near -250.
  unsigned x = 12345;
  for (std::size_t n = 0; n < ct.data.size(); ++n)
    if (!vessels.data[n]) {
      x = x * 1103515245u + 12345u;
      ct.data[n] = std::int16_t(-850 + int((x >> 16) % 270) - 135);
    }
  s = tissue_stats(ct, lungs, &vessels, &vessels);
  EXPECT_GT(s.noise_hu, 80);
  EXPECT_NEAR(s.threshold_hu, s.parenchyma_hu + 6 * s.noise_hu, 1e-6);
}

namespace {

// The small phantom's workspace planned for nodule1 (one thread, first plan): the plan's file.
json plan_nodule1(const stdfs::path& ws, const std::shared_ptr<const CtVolume>& ct, const stdfs::path& out) {
  Settings s;
  s.time_limit = 5;
  s.first_only = true;
  s.seed = 1;
  const auto targets = read_targets_csv(ws / "phantom/targets.csv", Frame::LPS);
  std::vector<Target> one;
  for (const auto& t : targets)
    if (t.id == "nodule1") one.push_back(t);
  stdfs::create_directories(out);
  (void)plan_workspace(Workspace(ws), one, s, RobotSettings{}, Frame::LPS, 1, out, Provenance{}, ct);
  return read_json_file(out / "nodule1.json");
}

// A copy of the CT with a cylinder of `hu` (radius 1.5 mm, 24 mm long) across the needle of `plan`
// at its middle, perpendicular to it.
CtVolume with_vessel_across(const CtVolume& ct, const json& plan, Vec3& centre, double hu) {
  const json& needle = plan.at("stages").at("needle");
  const json& mid = needle.at(needle.size() / 2);
  centre = Vec3(mid[3].get<double>(), mid[7].get<double>(), mid[11].get<double>());
  const Vec3 t(mid[2].get<double>(), mid[6].get<double>(), mid[10].get<double>());
  const Vec3 u = t.cross(Vec3::UnitZ()).normalized();
  CtVolume out = ct.clone();
  const Grid& g = ct.grid;
  for (std::int64_t k = 0; k < g.size[2]; ++k)
    for (std::int64_t j = 0; j < g.size[1]; ++j)
      for (std::int64_t i = 0; i < g.size[0]; ++i) {
        const Vec3 d = g.to_world(i, j, k) - centre;
        if (std::abs(d.dot(u)) <= 12 && (d - d.dot(u) * u).norm() <= 1.5) out(i, j, k) = std::int16_t(hu);
      }
  return out;
}

}  // namespace

// The small phantom's nodule1 planned on its masks; a CT with a vessel across that needle, which
// the masks do not hold: lungplan-verify passes the plan in the workspace's own CT and refuses it
// in that one (--ct); --truth, masks holding the vessel, refuses it too and measures how deep the
// needle runs in it. Segmented from that CT with large vessels taken from 2.5 mm (the vessel, 1.5
// mm, is none of them), it is soft tissue no mask holds: the obstacle map has it, and the plan goes
// round it: every plan made there passes in that CT.
// Long because it is one workspace's story: the plan, the vessel, the three verdicts, the replan.
TEST(CtCheck, AVesselTheMasksMissButTheCtShowsIsRefusedAndAvoided) {
  test::TempDir dir("ct-check");
  test::copy_small_workspace(dir);
  const stdfs::path ws = dir / "ws";
  ASSERT_TRUE(stdfs::exists(ws / "reach/reach.json")) << "the small workspace fixture is missing";
  const auto ct = std::make_shared<const CtVolume>(io::read_ct(ws / "phantom/ct.nii.gz"));
  const json before = plan_nodule1(ws, ct, dir / "before");
  ASSERT_EQ(before.at("status"), "found");
  stdfs::create_directories(ws / "plans");
  stdfs::copy_file(dir / "before/nodule1.json", ws / "plans/nodule1.json");
  Vec3 centre;
  const CtVolume vessel_ct = with_vessel_across(*ct, before, centre, 40);
  io::write(dir / "vessel-ct.nii.gz", vessel_ct);
  const std::string plan = (ws / "plans/nodule1.json").string();
  auto r = test::run_tool("lungplan-verify", "--workspace " + ws.string() + " " + plan);
  EXPECT_EQ(r.exit_code, 0) << r.out << r.err;
  EXPECT_NE(r.out.find("checking in the CT"), std::string::npos) << r.out;
  r = test::run_tool("lungplan-verify",
                     "--workspace " + ws.string() + " --ct " + (dir / "vessel-ct.nii.gz").string() + " " + plan);
  EXPECT_EQ(r.exit_code, 3) << r.out << r.err;
  EXPECT_NE(r.out.find("the CT shows soft tissue on the needle's path"), std::string::npos) << r.out;
  // The truth: the workspace's masks in the Med-MPD layout, the vessel in its vessel mask.
  const stdfs::path truth = dir / "truth";
  stdfs::create_directories(truth);
  const Mask lungs = io::read_mask(ws / "segmentation/lungs.nii.gz");
  Mask inside(lungs.grid, 0), vessels = io::read_mask(ws / "segmentation/vessels.nii.gz");
  for (std::size_t n = 0; n < lungs.data.size(); ++n) {
    inside.data[n] = lungs.data[n] != 0;
    if (vessel_ct.data[n] != ct->data[n]) vessels.data[n] = 1;
  }
  io::write(truth / "pleuralBoundary.nii.gz", inside);
  io::write(truth / "lobes.nii.gz", lungs);
  io::write(truth / "vessels.nii.gz", vessels);
  io::write(truth / "bronchialTree.nii.gz", io::read_mask(ws / "segmentation/airways.nii.gz"));
  r = test::run_tool("lungplan-verify", "--workspace " + ws.string() + " --no-ct-check --truth " + truth.string() +
                                            " --json " + (dir / "truth.json").string() + " " + plan);
  EXPECT_EQ(r.exit_code, 3) << r.out << r.err;
  const json verdict = read_json_file(dir / "truth.json").at("plans").at(0);
  EXPECT_GT(verdict.at("measures").at("needle_in").at("vessel_mm").get<double>(), 1.0) << verdict.dump();
  // The pipeline on that CT, the vessel too thin to be a large one: soft tissue no mask holds. Every
  // plan it makes (to the phantom's nodules) passes in that CT.
  test::write_text(dir / "ct.yaml",
                   "workspace: ws-ct\nthreads: 1\ninput:\n  ct: " + (dir / "vessel-ct.nii.gz").string() +
                       "\nsegmentation:\n  vessels:\n    large_radius_mm: 2.5\nplanner:\n"
                       "  time_limit: 3\n  first_only: true\ntargets:\n  file: " +
                       (ws / "phantom/targets.csv").string() + "\n");
  r = test::run_tool("lungplan", "run " + (dir / "ct.yaml").string() + " --until plan -q");
  ASSERT_TRUE(r.exit_code == 0 || r.exit_code == 4) << r.err;
  const Mask obstacles = io::read_mask(dir / "ws-ct/segmentation/obstacles.nii.gz");
  EXPECT_EQ(obstacles.at_world(centre, 0), obstacle::unmasked_tissue);
  int found = 0;
  for (const auto& e : stdfs::directory_iterator(dir / "ws-ct/plans"))
    if (e.path().extension() == ".json" && e.path().filename() != "manifest.json")
      found += read_json_file(e.path()).at("status") == "found";
  EXPECT_GT(found, 0);
  r = test::run_tool("lungplan-verify", "--workspace " + (dir / "ws-ct").string());
  EXPECT_EQ(r.exit_code, 0) << r.out << r.err;
  EXPECT_NE(r.out.find("checking in the CT"), std::string::npos) << r.out;
}
