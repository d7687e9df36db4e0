// The plan stage on the small phantom's workspace (the ctest fixture Fixture.SmallPhantomWorkspace,
// test::small_run): the plan tool's inputs and exits, each planner's problem, the margin, the
// local optimisation, the tube sweep, the strategies, and the real-data plans.
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstdlib>
#include <filesystem>
#include <functional>
#include <iostream>
#include <map>
#include <random>
#include <sstream>
#include <thread>

#include <gtest/gtest.h>

#include "core/artifacts.hpp"
#include "core/error.hpp"
#include "core/fs.hpp"
#include "core/io.hpp"
#include "core/json.hpp"
#include "planner/kinematics.hpp"
#include "planner/margin.hpp"
#include "planner/needle.hpp"
#include "planner/plan.hpp"
#include "planner/planner.hpp"
#include "planner/sweep.hpp"
#include "planner/targets.hpp"
#include "planner/verify.hpp"
#include "skeleton/tree_builder.hpp"
#include "tests/helpers.hpp"

using namespace lungplan;
using lungplan::test::small_run;
using lungplan::test::TempDir;

// The stored distance fields are a cache of what the masks give: a broken one is built again from
// the masks, not taken for a fault of the target or of the run.
TEST(PlanCli, BrokenStoredFieldsAreBuiltAgain) {
  TempDir dir("fields");
  const std::string cfg = small_run(dir);
  ASSERT_EQ(test::run_tool("lungplan", "run " + cfg + " --until reach").exit_code, 0);
  // Iterations, not seconds, bound the two runs, so that what they find does not hang on the
  // machine's speed (under TSan a search runs ten times slower; at 0.5 s one run found 1 target of 2).
  const std::string args =
      "--config " + cfg + " --workspace " + (dir / "ws").string() + " --time-limit 60 --iteration-limit 3000";
  const auto sound = test::run_tool("lungplan-plan", args);
  const json sound_report = read_json_file(dir / "ws/plans/manifest.json")["report"];
  EXPECT_GE(sound_report["distance_fields_mapped"].get<int>(), 3) << sound_report.dump();
  std::filesystem::resize_file(dir / "ws/reach/fields/airways.nii", 1000);
  for (const char* f : {"tube_vessels.nii", "tube_vessels_fissures.nii", "needle_1.nii", "needle_2.nii"})
    test::write_text(dir / "ws/reach/fields" / f, "not a volume");
  const auto broken = test::run_tool("lungplan-plan", args);
  EXPECT_EQ(broken.exit_code, sound.exit_code) << broken.err;
  const json broken_report = read_json_file(dir / "ws/plans/manifest.json")["report"];
  EXPECT_EQ(broken_report["distance_fields_mapped"].get<int>(), 0) << broken_report.dump();
  EXPECT_EQ(broken_report["invalid_targets"], sound_report["invalid_targets"]) << broken_report.dump();
  EXPECT_EQ(broken_report["targets_found"], sound_report["targets_found"]) << broken_report.dump();
}

TEST(PlanCli, BadTargetsAreExitThreeAndNoPlanIsExitFour) {
  TempDir dir("plancli");
  ASSERT_EQ(test::run_tool("lungplan", "run " + small_run(dir) + " --until reach").exit_code, 0);
  const std::string ws = "--workspace " + (dir / "ws").string();
  auto r = test::run_tool("lungplan-plan", ws + " --target 0,0,400");
  EXPECT_EQ(r.exit_code, 3) << r.err;
  EXPECT_NE(r.err.find("outside the volume"), std::string::npos) << r.err;
  r = test::run_tool("lungplan-plan", ws + " --target 0,0,140");  // in the trachea, above the lungs
  EXPECT_EQ(r.exit_code, 3) << r.err;
  EXPECT_NE(r.err.find("outside the lungs"), std::string::npos) << r.err;
  // RAS flips x and y: the same point as LPS (55, 0, -40) in the left lung. Aimed tubes can find a
  // plan in the first millisecond, so the paper's tube along the tangent alone is given that long.
  const auto paper = dir / "paper.yaml";
  test::write_text(paper, "workspace: " + (dir / "ws").string() + "\nplanner:\n  aim_tubes: false\n");
  r = test::run_tool("lungplan-plan",
                     "--config " + paper.string() + " --target -55,0,-40 --frame RAS --time-limit 0.001");
  EXPECT_EQ(r.exit_code, 4) << r.err;
  const json plan = read_json_file(dir / "ws/plans/point1.json");
  EXPECT_EQ(plan["status"], "not_found");
  EXPECT_NEAR(plan["target"][0].get<double>(), 55.0, 1e-9);
  EXPECT_FALSE(plan.contains("stages"));
  r = test::run_tool("lungplan-plan", ws + " --target 1,2");
  EXPECT_EQ(r.exit_code, 2) << r.err;
}

TEST(PlanCli, OneThreadAndASeedReplayTheSamePlans) {
  TempDir dir("replay");
  const std::string cfg = small_run(dir);
  ASSERT_EQ(test::run_tool("lungplan", "run " + cfg + " --until reach").exit_code, 0);
  const auto plans = [&](int seed) {
    const auto r = test::run_tool("lungplan-plan", "--config " + cfg + " --threads 1 --seed " + std::to_string(seed));
    // 3: some of the small phantom's nodules are too small for the lesion detector and read as
    // vessel (a known limitation); the others are planned.
    EXPECT_TRUE(r.exit_code == 0 || r.exit_code == 3 || r.exit_code == 4) << r.err;
    std::map<std::string, json> out;
    for (const auto& e : std::filesystem::directory_iterator(dir / "ws/plans")) {
      if (e.path().extension() != ".json" || e.path().filename() == "manifest.json") continue;
      const json p = read_json_file(e.path());
      if (p["status"] == "found") out[p["id"].get<std::string>()] = p["stages"];
    }
    return out;
  };
  const auto first = plans(7);
  ASSERT_FALSE(first.empty()) << "no target of the small phantom was planned";
  EXPECT_EQ(plans(7), first);
  const auto other = plans(8);
  bool differs = other.size() != first.size();
  for (const auto& [id, stages] : other) differs = differs || !first.count(id) || first.at(id) != stages;
  EXPECT_TRUE(differs) << "another seed gave the very same plans";
}

// A plan request is a problem: a target and, for the needle-only problem, a given start. Each
// planner says which it solves; a planner handed the other, or a start the environment's needle
// fields were not made for, is an internal error before anything runs.
TEST(Problem, EachPlannerSolvesTheProblemItSaysAndNoOther) {
  TempDir dir("problem");
  ASSERT_EQ(test::run_tool("lungplan", "run " + small_run(dir) + " --until reach").exit_code, 0);
  const auto targets = planner::read_targets_csv(dir / "ws/phantom/targets.csv", Frame::LPS);
  ASSERT_FALSE(targets.empty());
  const planner::PlanRequest from_trachea{targets.front().id, targets.front().lps, {}, 1};
  const auto internal = [](const auto& call, const std::string& words) {
    try {
      call();
      ADD_FAILURE() << "no error; expected one saying '" << words << "'";
    } catch (const Error& e) {
      EXPECT_EQ(e.code(), ExitCode::internal) << e.what();
      EXPECT_NE(std::string(e.what()).find(words), std::string::npos) << e.what();
    }
  };
  const auto env = planner::Environment::load(Workspace(dir / "ws"), RobotSettings{});
  const planner::Pose start{targets.front().lps - 30 * Vec3::UnitZ(), Vec3::UnitZ()};
  planner::PlanRequest given = from_trachea;
  given.start = start;
  internal([&] { planner::make_planner(planner::PlannerKind::backward, env)->set_problem(given); },
           "not the one the environment's needle fields were made for");
  internal([&] { planner::make_planner(planner::PlannerKind::needle_only, env); },
           "needs the environment's needle start");
  const auto with_start = planner::Environment::load(Workspace(dir / "ws"), RobotSettings{}, {}, nullptr,
                                                     planner::NeedleStart{start, planner::kStartClearanceWaivedMm});
  for (const auto kind : {planner::PlannerKind::backward, planner::PlannerKind::forward})
    internal([&] { planner::make_planner(kind, with_start)->set_problem(from_trachea); }, "from a given start pose");
  // The needle-only planner takes the environment's start as the problem's.
  auto alone = planner::make_planner(planner::PlannerKind::needle_only, with_start);
  try {
    alone->set_problem(from_trachea);
  } catch (const Error& e) {
    EXPECT_NE(e.code(), ExitCode::internal) << e.what();  // the target may be out of its reach: an input error
  }
}

// The needle's collision test is the verifier's: on the small phantom, at points round every
// target's region, Environment::needle_free says free exactly when no needle obstacle voxel
// centre (outside the region, or an obstacle in it) lies within r_voxel, counted here voxel by
// voxel; some of the points fall where the distance field's bounds alone cannot tell, and there
// the field's lower bound would have called free points blocked.
TEST(NeedleFree, IsTheVerifiersVoxelTestWhereTheFieldCannotTell) {
  TempDir dir("needlefree");
  ASSERT_EQ(test::run_tool("lungplan", "run " + small_run(dir) + " --until reach").exit_code, 0);
  const auto env = planner::Environment::load(Workspace(dir / "ws"), RobotSettings{});
  const Mask& lungs = env.lungs();
  const Mask& obstacles = env.obstacles();
  const Grid& g = lungs.grid;
  const double r = env.r_voxel();
  const auto brute_free = [&](int region, const Vec3& p) {
    const Vec3 c = g.to_index(p);
    for (std::int64_t k = std::int64_t(c.z()) - 4; k <= std::int64_t(c.z()) + 5; ++k)
      for (std::int64_t j = std::int64_t(c.y()) - 4; j <= std::int64_t(c.y()) + 5; ++j)
        for (std::int64_t i = std::int64_t(c.x()) - 4; i <= std::int64_t(c.x()) + 5; ++i) {
          if ((g.to_world(i, j, k) - p).norm() > r) continue;
          if (!g.contains(i, j, k)) return false;
          if (lungs(i, j, k) != region || obstacles(i, j, k) != obstacle::free) return false;
        }
    return true;
  };
  ASSERT_LT(r, 4 * g.spacing.minCoeff());
  std::mt19937 rng(5);
  std::uniform_real_distribution<double> jitter(-0.5, 0.5);
  int compared = 0, undecided = 0, freed = 0;
  const auto targets = planner::read_targets_csv(dir / "ws/phantom/targets.csv", Frame::LPS);
  for (const auto& t : targets) {
    const int region = env.region_at(t.lps);
    if (region == 0) continue;
    const auto& field = env.needle_field(region);
    for (int n = 0; n < 20000; ++n) {
      // Voxels of the region next to an obstacle, and a point anywhere in them.
      const Index3 at = g.nearest_index(t.lps + Vec3(40 * jitter(rng), 40 * jitter(rng), 40 * jitter(rng)));
      if (!g.contains(at[0], at[1], at[2]) || lungs(at[0], at[1], at[2]) != region) continue;
      const Vec3 p =
          g.to_world(Vec3(double(at[0]) + jitter(rng), double(at[1]) + jitter(rng), double(at[2]) + jitter(rng)));
      const bool lower = field.lower_bound(p) > r, upper = field.upper_bound(p) > r;
      if (lower == upper && n % 8 != 0) continue;  // decided by the field: check one in eight
      ++compared;
      const bool exact = brute_free(region, p);
      EXPECT_EQ(env.needle_free(region, p), exact) << t.id << " at (" << p.transpose() << ")";
      if (lower != upper) {
        ++undecided;
        freed += exact;
      }
    }
  }
  EXPECT_GT(undecided, 50) << "too few points where the field's bounds differ";
  EXPECT_GT(freed, 0) << "no point the lower bound alone would have blocked is free";
  std::cerr << compared << " points compared, " << undecided << " undecided by the field, " << freed << " free\n";
}

// The tube sweep on the small phantom: for a nodule it finds needles (of one arc, of two and of many 5 mm pieces) whose
// plans the verifier accepts, its counts nest (every tube end within reach is a tube end), it gives the same counts
// twice, and a point the needle cannot reach from any tube end is explained as such.
// The robustness margin (planner/margin.hpp) of the small phantom's plans: what the plan file
// says is what robustness_margin finds again; every moved start it counts as surviving has a
// needle that the independent verifier passes as a needle-only plan from there, and at the next
// level some direction has none.
TEST(Margin, MovedStartsItCountsHaveNeedlesTheVerifierPasses) {
  TempDir dir("margin");
  // One thread and a seed: the same first plans each time (on two threads, which plan came first
  // depended on the machine's load, and on a loaded CI run none had a margin).
  ASSERT_EQ(test::run_tool("lungplan", "run " + small_run(dir, "  seed: 3\nthreads: 1\n") + " --until plan").exit_code,
            0);
  // The environment the plan stage planned in: its CT checked, its clearance margin kept.
  planner::EnvironmentInputs inputs = planner::Environment::read(Workspace(dir / "ws"));
  inputs.ct = std::make_shared<const CtVolume>(io::read_ct(dir / "ws/phantom/ct.nii.gz"));
  inputs.clearance_margin_mm = planner::Settings{}.clearance_margin_mm;
  const planner::Environment env(std::move(inputs), RobotSettings{});
  int checked = 0, with_margin = 0;
  for (const auto& e : std::filesystem::directory_iterator(dir / "ws/plans")) {
    if (e.path().extension() != ".json" || e.path().filename() == "manifest.json") continue;
    const json j = read_json_file(e.path());
    if (j["status"] != "found") continue;
    const planner::Plan plan = planner::Plan::from_json(j, e.path().string());
    const int region = env.region_at(plan.target);
    const planner::Margin m = planner::robustness_margin(env, region, plan, 60);
    ASSERT_TRUE(m.complete);
    EXPECT_EQ(j["details"]["margin"]["base_mm"].get<double>(), m.base_mm) << e.path();
    EXPECT_EQ(j["details"]["margin"]["direction_deg"].get<double>(), m.direction_deg) << e.path();
    const auto survives = [&](const planner::Pose& start, bool must) {
      const auto pieces = planner::needle_to(env, region, start, plan.target);
      if (!must) return pieces.has_value();
      if (!pieces) return false;
      planner::Plan alone;
      alone.id = "moved", alone.status = planner::PlanStatus::found, alone.given_start = planner::GivenStart{};
      alone.target = plan.target;
      for (const auto& piece : *pieces)
        if (piece.length > 0) planner::append_arc(alone.needle, piece);
      alone.needle.insert(alone.needle.begin(), start);
      alone.needle.back().p = plan.target;
      const planner::Verdict v = planner::verify_in_env(env, alone);
      EXPECT_TRUE(v.ok) << e.path() << ": " << (v.violations.empty() ? "" : v.violations.front());
      return v.ok;
    };
    const auto check = [&](const auto& levels, double margin, auto start) {
      for (std::size_t i = 0; i < std::size(levels); ++i) {
        bool all = true;
        for (int k = 0; k < planner::kMarginDirections; ++k)
          all = all && survives(start(levels[i], k), levels[i] <= margin);
        if (levels[i] <= margin) {
          EXPECT_TRUE(all) << e.path() << " level " << levels[i];
        } else {
          EXPECT_FALSE(all) << e.path() << " level " << levels[i] << " survives but the margin is " << margin;
          break;
        }
      }
    };
    check(planner::kLevelsMm, m.base_mm, [&](double mm, int k) { return planner::moved_start(plan, mm, k); });
    check(planner::kLevelsDeg, m.direction_deg, [&](double deg, int k) { return planner::turned_start(plan, deg, k); });
    ++checked;
    with_margin += m.base_mm > 0 || m.direction_deg > 0;
  }
  EXPECT_GT(checked, 0);
  EXPECT_GT(with_margin, 0);
}

// planner.cost margin: on the small phantom, one thread and an iteration limit (so the same
// search each time), the plans weighted by their margins have margins at least as large in all as
// the plans of the risk alone, and a larger one somewhere; without time for the margin the cost is
// refused, naming both keys.
TEST(Margin, TheMarginCostFindsPlansWithLargerMargins) {
  TempDir dir("margincost");
  test::copy_small_workspace(dir);
  const auto run = [&](const std::string& cost) {
    const auto cfg = dir / ("cost-" + cost + ".yaml");
    test::write_text(cfg,
                     "workspace: ws\nthreads: 1\ninput:\n  phantom: {seed: 3, preset: small}\nplanner:\n"
                     "  iteration_limit: 8000\n  time_limit: 900\n  seed: 3\n  cost: " +
                         cost + "\n");
    const auto r = test::run_tool("lungplan", "run " + cfg.string() + " --until plan");
    EXPECT_EQ(r.exit_code, 0) << r.err;
    double sum = 0;
    int found = 0;
    for (const auto& e : std::filesystem::directory_iterator(dir / "ws/plans")) {
      if (e.path().extension() != ".json" || e.path().filename() == "manifest.json") continue;
      const json j = read_json_file(e.path());
      if (j["status"] != "found") continue;
      ++found;
      sum +=
          j["details"]["margin"]["base_mm"].get<double>() + 0.5 * j["details"]["margin"]["direction_deg"].get<double>();
    }
    EXPECT_GT(found, 0) << cost;
    return sum;
  };
  const double risk = run("risk"), margin = run("margin");
  std::printf("margins in all: risk %.2f, margin %.2f\n", risk, margin);
  EXPECT_GT(margin, risk);
  const auto bad =
      test::run_tool("lungplan", "run " + small_run(dir, "  cost: margin\n  margin_time_limit: 0\n", true));
  EXPECT_EQ(bad.exit_code, 2);
  EXPECT_NE(bad.err.find("planner.margin_time_limit"), std::string::npos) << bad.err;
}

// planner.local_optimisation on the small phantom (one thread, an iteration limit: the same search
// each time): every polished plan kept is cheaper or clearer than the plan it came from and no
// worse in the other, passes lungplan-verify, and the plans cost less in all than the anytime
// search's alone; with first_only nothing is polished.
TEST(Polish, PolishedPlansAreCheaperAndPassTheVerifier) {
  TempDir dir("polish");
  const auto run = [&](const std::string& name, const std::string& extra) {
    test::copy_small_workspace(dir, name);
    const auto cfg = dir / (name + ".yaml");
    test::write_text(cfg, "workspace: " + name +
                              "\nthreads: 1\ninput:\n  phantom: {seed: 3, preset: small}\nplanner:\n"
                              "  iteration_limit: 20000\n  time_limit: 900\n  seed: 3\n" +
                              extra);
    const auto r = test::run_tool("lungplan", "run " + cfg.string() + " --until plan");
    EXPECT_EQ(r.exit_code, 0) << r.err;
    double sum = 0;
    int polished = 0;
    for (const auto& e : std::filesystem::directory_iterator(dir / name / "plans")) {
      if (e.path().extension() != ".json" || e.path().filename() == "manifest.json") continue;
      const json j = read_json_file(e.path());
      if (j["status"] != "found") continue;
      sum += j["cost"].get<double>();
      if (!j["details"].contains("local_optimisation")) continue;
      ++polished;
      const json& lo = j["details"]["local_optimisation"];
      const double c0 = lo["cost_before"], c1 = lo["cost"];
      const double k0 = lo["needle_clearance_before_mm"], k1 = lo["needle_clearance_mm"];
      EXPECT_TRUE((c1 < c0 && k1 >= k0 - 1e-9) || (c1 <= c0 && k1 > k0)) << e.path() << lo.dump();
      EXPECT_NEAR(j["cost"].get<double>(), c1, 1e-9) << e.path();
    }
    const auto v = test::run_tool("lungplan-verify", "--workspace " + (dir / name).string());
    EXPECT_EQ(v.exit_code, 0) << v.out;
    EXPECT_NE(v.out.find("0 invalid"), std::string::npos) << v.out;
    return std::pair{sum, polished};
  };
  const auto [anytime, none] = run("anytime", "");
  const auto [local, polished] = run("local", "  local_optimisation: true\n");
  std::printf("plans' cost in all: anytime %.3f, with the local optimisation %.3f (%d polished)\n", anytime, local,
              polished);
  EXPECT_EQ(none, 0);
  EXPECT_GT(polished, 0);
  EXPECT_LT(local, anytime);
  const auto [first, first_polished] = run("first", "  local_optimisation: true\n  first_only: true\n");
  EXPECT_EQ(first_polished, 0);
  EXPECT_GT(first, 0);
}

// Long because the sweep's plans, its counts and its account of a miss are checked on one run.
TEST(PlanSweep, FindsVerifiedPlansAndExplainsWhatItCannotReach) {
  TempDir dir("sweep");
  ASSERT_EQ(test::run_tool("lungplan", "run " + small_run(dir) + " --until reach").exit_code, 0);
  const auto env = planner::Environment::load(Workspace(dir / "ws"), RobotSettings{});
  const auto targets = planner::read_targets_csv(dir / "ws/phantom/targets.csv", Frame::LPS);
  int planned = 0;
  std::array<int, 4> parts_verified{};
  for (const auto& t : targets) {
    if (!env.target_problem(t.lps, 0).empty()) continue;
    const int region = env.region_at(t.lps);
    int candidates = 0, valid = 0;
    std::array<int, 4> passed{};
    // The first five needles of each part of the sweep are verified and the rest passed over, until
    // the search over pieces (its last part) gives one or the sweep ends.
    const auto run = [&] {
      return planner::sweep_tubes(
          env, region, planner::CostKind::risk, t.lps, 3.0,
          [&](const planner::SweepCandidate& c) {
            if (++passed[std::size_t(c.part)] > 5) return false;
            ++candidates;
            const auto plan = planner::assemble(env, t.id, t.lps, c.needle, c.tube);
            const auto verdict = planner::verify_in_env(env, plan);
            valid += verdict.ok;
            if (!verdict.ok) ADD_FAILURE() << t.id << " (part " << c.part << "): " << verdict.violations.front();
            if (verdict.ok) ++parts_verified[std::size_t(c.part)];
            return c.part == 3;
          },
          [] { return false; });
    };
    const auto res = run();
    EXPECT_LE(res.within_reach, res.tube_ends);
    EXPECT_LE(res.tube_ends, res.tubes * 100);
    if (candidates > 0) {
      ++planned;
      EXPECT_EQ(valid, candidates) << t.id << ": every needle the sweep passes on makes a valid plan";
    } else {
      EXPECT_TRUE(res.complete);
      EXPECT_TRUE(res.two_arcs_complete);
      EXPECT_TRUE(res.lattice_complete);
      EXPECT_FALSE(res.explain(env).empty());
    }
    candidates = valid = 0;
    passed = {};
    const auto again = run();
    EXPECT_EQ(again.tubes, res.tubes);
    EXPECT_EQ(again.tube_ends, res.tube_ends);
    EXPECT_EQ(again.needles_checked, res.needles_checked);
    EXPECT_EQ(again.two_arc_needles_checked, res.two_arc_needles_checked);
    EXPECT_EQ(again.lattice_needles_checked, res.lattice_needles_checked);
  }
  EXPECT_GT(planned, 0) << "the sweep planned none of the phantom's nodules";
  EXPECT_GT(parts_verified[2], 0) << "no needle of two arcs from the sweep made a valid plan";
  EXPECT_GT(parts_verified[3], 0) << "no needle of the search over pieces made a valid plan";
  // With a needle of 5 mm the tube ends lie beyond its reach, or only a needle turning away and
  // back could serve the few close by, and the explanation says so.
  RobotSettings stiff;
  stiff.needle_max_length_mm = 5.0;
  const auto env2 = planner::Environment::load(Workspace(dir / "ws"), stiff);
  int explained = 0;
  for (const auto& t : targets) {
    if (!env2.target_problem(t.lps, 0).empty()) continue;
    const auto res = planner::sweep_tubes(
        env2, env2.region_at(t.lps), planner::CostKind::risk, t.lps, 3.0,
        [](const planner::SweepCandidate&) { return true; }, [] { return false; });
    EXPECT_TRUE(res.complete);
    if (res.tips == 0) {
      EXPECT_NE(res.explain(env2).find("no cylinder of B"), std::string::npos) << res.explain(env2);
    } else if (res.tube_ends > 0 && res.within_reach == 0) {
      ++explained;
      EXPECT_NE(res.explain(env2).find("within the needle's reach even with no obstacles"), std::string::npos)
          << res.explain(env2);
    } else if (res.within_reach > 0 && res.within_reach == res.two_arcs_only) {
      // A tube passing close by, with the target inside the needle's turning circle.
      ++explained;
      EXPECT_NE(res.explain(env2).find("two or more arcs"), std::string::npos) << res.explain(env2);
    }
    EXPECT_LE(res.two_arcs_only, res.within_reach);
  }
  EXPECT_GT(explained, 0);
}

// The "the Med-MPD nodule targets are planned too": Patient1's nodule lies 92 mm from B,
// behind the fissure, and only a narrow family of plans reaches it (docs/planner.md, one-arc shots).
TEST(PlanData, MedMpdNodulesArePlannedAndVerified) {
  LUNGPLAN_REQUIRE_DATA(p1, "med-mpd/Patient1/bronchialTree.nii.gz");
  LUNGPLAN_REQUIRE_DATA(p5, "med-mpd/Patient5/bronchialTree.nii.gz");
  for (const auto& tree : {p1, p5}) {
    const auto patient = tree.parent_path();
    TempDir dir("nodules");
    const auto cfg = dir / "run.yaml";
    std::string masks;
    for (const auto& [key, file] : std::map<std::string, std::string>{{"airways", "bronchialTree"},
                                                                      {"vessels", "vessels"},
                                                                      {"lung", "pleuralBoundary"},
                                                                      {"fissures", "fissures"},
                                                                      {"nodules", "nodule"}})
      masks += "    " + key + ": " + (patient / (file + ".nii.gz")).string() + "\n";
    // First under the paper's tube rule (vessels), then under the default (lobe).
    test::write_text(cfg, "workspace: ws\nthreads: 2\ninput:\n  masks:\n" + masks +
                              "planner:\n  time_limit: 10\n  first_only: true\n  tube_region: vessels\n");
    const auto r = test::run_tool("lungplan", "run " + cfg.string() + " --until plan");
    EXPECT_EQ(r.exit_code, 0) << patient << "\n" << r.err;
    const json plan = read_json_file(dir / "ws/plans/nodule1.json");
    ASSERT_EQ(plan["status"], "found") << patient << ": " << plan["details"].value("reason", "");
    EXPECT_LT(plan["time_to_first_plan_s"].get<double>(), 10.0);
    const std::string ws = (dir / "ws").string(), file = (dir / "ws/plans/nodule1.json").string();
    const auto v = test::run_tool("lungplan-verify", "--workspace " + ws + " --tube-region vessels " + file);
    EXPECT_EQ(v.exit_code, 0) << patient << "\n" << v.out << v.err;
    // P1's only tubes cross the fissure (the paper checks tubes against vessels only); under the
    // lobe rule a plan has none and no tube outside the lobe beyond the airway wall, or there is no
    // plan and the reason says why.
    const int crossings = plan["details"]["verification"]["tube_fissure_crossings"].get<int>();
    const bool is_p1 = patient.filename() == "Patient1";
    if (is_p1) {
      EXPECT_GE(crossings, 1);
      EXPECT_NE(test::run_tool("lungplan-verify", "--workspace " + ws + " " + file).exit_code, 0)
          << "a tube across the fissure passes the verifier's default (lobe) rule";
    }
    const auto again = test::run_tool(
        "lungplan-plan", "--config " + cfg.string() + " --workspace " + ws + " --tube-region lobe --time-limit 3");
    const json strict = read_json_file(dir / "ws/plans/nodule1.json");
    EXPECT_EQ(strict["constraints"]["tube_region"], "lobe");
    EXPECT_TRUE(strict["constraints"]["tube_avoids_fissures"].get<bool>());
    if (strict["status"] == "found") {
      EXPECT_EQ(again.exit_code, 0);
      EXPECT_EQ(strict["details"]["verification"]["tube_fissure_crossings"].get<int>(), 0);
      EXPECT_EQ(strict["details"]["verification"]["tube_outside_region_mm"].get<double>(), 0.0);
      EXPECT_LE(strict["details"]["verification"]["tube_outside_lung_mm"].get<double>(), 1.5 + 0.5);
      EXPECT_EQ(test::run_tool("lungplan-verify", "--workspace " + ws).exit_code, 0);
    } else {
      EXPECT_EQ(again.exit_code, 4);
      const std::string reason = strict["details"].value("reason", "");
      EXPECT_TRUE(reason.find("fissure") != std::string::npos || reason.find("lung") != std::string::npos) << reason;
    }
    if (!is_p1) {
      EXPECT_EQ(strict["status"], "found") << "P5 nodule: planned with the tube in its lobe";
    }
  }
}

// One exit-code rule for planning, the same from `lungplan run` and `lungplan-plan`: every target
// unusable is 3 from both.
TEST(PlanCli, EveryTargetInvalidIsExitThreeFromRunAndFromThePlanTool) {
  TempDir dir("allinvalid");
  const std::string cfg = small_run(dir, "targets:\n  points: [[0, 0, 400]]\n");
  const auto run = test::run_tool("lungplan", "run " + cfg + " --until plan");
  EXPECT_EQ(run.exit_code, 3) << run.err;
  const auto plan = test::run_tool("lungplan-plan", "--config " + cfg);
  EXPECT_EQ(plan.exit_code, 3) << plan.err;
  EXPECT_NE(plan.err.find("outside the volume"), std::string::npos) << plan.err;
  // Ruled out by the masks alone, before the distance fields were built; the file says why as the
  // planner would.
  const json m = read_json_file(dir / "ws/plans/manifest.json");
  EXPECT_TRUE(m["report"]["rejected_before_loading"].get<bool>()) << m["report"].dump();
  const json p = read_json_file(dir / "ws/plans/point1.json");
  EXPECT_EQ(p["status"], "invalid_target");
  EXPECT_EQ(p["details"]["miss"], "invalid_target");
  EXPECT_NE(
      p["details"]["reason"].get<std::string>().find("target point1 (0.000000, 0.000000, 400.000000) LPS: the target "
                                                     "lies outside the volume"),
      std::string::npos)
      << p.dump();
}

namespace {

// A start pose file (LPS) at p whose third rotation column is t.
void write_start_pose(const std::filesystem::path& file, const Vec3& p, const Vec3& t) {
  const Vec3 z = t.normalized(), x = planner::perpendicular(z), y = z.cross(x);
  std::ostringstream os;
  os.precision(17);
  for (int r = 0; r < 3; ++r) os << x[r] << " " << y[r] << " " << z[r] << " " << p[r] << "\n";
  os << "0 0 0 1\n";
  test::write_text(file, os.str());
}

}  // namespace

// The needle alone from a given pose: from a full plan's needle start to its target a needle-only
// plan is found, holds only the needle stage and passes lungplan-verify; a pose behind the target
// gets the reach bound's certificate; bad poses and a target beyond the needle are exit 3.
// Long because the good pose and each bad input run on one prepared workspace.
TEST(PlanCli, NeedleOnlyFromAGivenPoseAndItsBadInputs) {
  TempDir dir("needle");
  const std::string cfg = small_run(dir);
  ASSERT_EQ(test::run_tool("lungplan", "run " + cfg + " --until plan").exit_code % 4, 0);
  planner::Plan full;
  for (const auto& e : std::filesystem::directory_iterator(dir / "ws/plans")) {
    if (e.path().extension() != ".json" || e.path().filename() == "manifest.json") continue;
    const auto p = planner::Plan::read(e.path());
    if (p.found()) full = p;
  }
  ASSERT_TRUE(full.found()) << "no plan on the small phantom to start from";
  const planner::Pose start = full.needle.front();
  const auto pose = dir / "start.txt";
  write_start_pose(pose, start.p, start.t);
  const Vec3& x = full.target;
  const std::string target = std::to_string(x.x()) + "," + std::to_string(x.y()) + "," + std::to_string(x.z());
  const std::string base = "--config " + cfg + " --needle-only --time-limit 1 --target=" + target;
  auto r = test::run_tool("lungplan-plan", base + " --start-pose " + pose.string());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const json plan = read_json_file(dir / "ws/plans/point1.json");
  EXPECT_EQ(plan["status"], "found");
  EXPECT_EQ(plan["stages"].size(), 1u) << plan["stages"].dump().substr(0, 200);
  EXPECT_EQ(plan["details"]["planner"], "needle_only");
  EXPECT_EQ(plan["constraints"]["start_clearance_waived_mm"], 3.0);
  EXPECT_GT(plan["time_to_first_plan_s"].get<double>(), 0.0);
  const auto v = test::run_tool("lungplan-verify",
                                "--workspace " + (dir / "ws").string() + " " + (dir / "ws/plans/point1.json").string());
  EXPECT_EQ(v.exit_code, 0) << v.out << v.err;
  // The export shows it: the needle and its markup, no bronchoscope or tube.
  const auto ex = test::run_tool("lungplan-export", "--workspace " + (dir / "ws").string());
  EXPECT_EQ(ex.exit_code, 0) << ex.err;
  EXPECT_TRUE(std::filesystem::exists(dir / "ws/meshes/plan_point1_needle.mrk.json"));
  EXPECT_FALSE(std::filesystem::exists(dir / "ws/meshes/plan_point1_tube.mrk.json"));
  // A needle 0.5 mm shorter than the shortest to the target cannot end there (the target is
  // out of reach, or farther than the needle's length), but with a goal tolerance of 1 mm it ends
  // within 1 mm of it, verified as such.
  const double radius = plan["robot"]["needle_min_radius_mm"].get<double>();
  const double shortest = planner::shortest_needle(start, x, radius);
  const auto shorter = dir / "shorter.yaml";
  test::write_text(shorter,
                   test::read_text(cfg) + "robot:\n  needle_max_length_mm: " + std::to_string(shortest - 0.5) + "\n");
  const std::string short_base = "--config " + shorter.string() + " --needle-only --time-limit 1 --target=" + target +
                                 " --start-pose " + pose.string();
  r = test::run_tool("lungplan-plan", short_base);
  EXPECT_NE(r.exit_code, 0) << r.err;
  EXPECT_NE(read_json_file(dir / "ws/plans/point1.json")["status"], "found");
  r = test::run_tool("lungplan-plan", short_base + " --goal-tolerance 1");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const json near = read_json_file(dir / "ws/plans/point1.json");
  EXPECT_EQ(near["constraints"]["goal_tolerance_mm"], 1.0);
  const double off = near["details"]["goal"]["needle_end_from_target_mm"].get<double>();
  EXPECT_GT(off, 0.0);
  EXPECT_LE(off, 1.0);
  EXPECT_LE(near["lengths_mm"]["needle"].get<double>(), shortest - 0.5 + 1e-6);
  const auto vn = test::run_tool(
      "lungplan-verify", "--workspace " + (dir / "ws").string() + " " + (dir / "ws/plans/point1.json").string());
  EXPECT_EQ(vn.exit_code, 0) << vn.out << vn.err;
  // The tolerance is the needle-only planner's alone.
  EXPECT_EQ(test::run_tool("lungplan-plan", "--config " + cfg + " --goal-tolerance 1 --target=" + target).exit_code, 2);
  // Turned round, the target is behind the start: no radius reaches it, said before any search.
  const auto back = dir / "back.txt";
  write_start_pose(back, start.p, -start.t);
  r = test::run_tool("lungplan-plan", base + " --start-pose " + back.string());
  EXPECT_EQ(r.exit_code, 4) << r.err;
  const json missed = read_json_file(dir / "ws/plans/point1.json");
  EXPECT_EQ(missed["details"]["miss"], "out_of_reach");
  EXPECT_NE(missed["details"]["reason"].get<std::string>().find("outside the needle's reachable set"),
            std::string::npos);
  // Bad input: not a rigid transform, outside the volume, a target beyond the needle's length.
  test::write_text(dir / "scaled.txt", "2 0 0 0\n0 2 0 0\n0 0 2 0\n0 0 0 1\n");
  r = test::run_tool("lungplan-plan", base + " --start-pose " + (dir / "scaled.txt").string());
  EXPECT_EQ(r.exit_code, 3) << r.err;
  EXPECT_NE(r.err.find("scaled.txt"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("not a rigid transform"), std::string::npos) << r.err;
  write_start_pose(dir / "away.txt", Vec3(0, 0, 9999), start.t);
  r = test::run_tool("lungplan-plan", base + " --start-pose " + (dir / "away.txt").string());
  EXPECT_EQ(r.exit_code, 3) << r.err;
  EXPECT_NE(r.err.find("outside the volume"), std::string::npos) << r.err;
  r = test::run_tool("lungplan-plan", base + " --start-pose " + dir.path().string());  // a folder
  EXPECT_EQ(r.exit_code, 3) << r.err;
  EXPECT_NE(r.err.find("it is a folder"), std::string::npos) << r.err;
  const auto short_needle = dir / "short.yaml";
  test::write_text(short_needle, test::read_text(cfg) + "robot:\n  needle_max_length_mm: 5\n");
  r = test::run_tool("lungplan-plan", "--config " + short_needle.string() + " --needle-only --time-limit 1 --target=" +
                                          target + " --start-pose " + pose.string());
  EXPECT_EQ(r.exit_code, 3) << r.err;
  EXPECT_NE(r.err.find("farther than the needle's 5 mm"), std::string::npos) << r.err;
  // A start pose is what needle-only needs, and only needle-only takes one.
  EXPECT_EQ(test::run_tool("lungplan-plan", base).exit_code, 2);
  EXPECT_EQ(
      test::run_tool("lungplan-plan", "--config " + cfg + " --target=" + target + " --start-pose " + pose.string())
          .exit_code,
      2);
}

namespace {

// One target of the small phantom planned in this process with one thread, 3000 iterations and
// the given settings; the plan (its counters in details) and whether the verifier passes it.
planner::Plan plan_small(const planner::Environment& env, const planner::Target& t, const planner::Settings& s) {
  planner::PlanRequest req{t.id, t.lps, s, 1};
  return planner::plan(env, req);
}

long counted(const planner::Plan& p, const std::string& name) {
  return p.details.value("counters", json::object()).value(name, 0L);
}

}  // namespace

// The backward search's strategies beyond the paper are each switched by their own parameter,
// and each does its work only when on: aimed tubes (aim points of B from new nodes, straight
// needles from aimed roots), the one-arc shots and the tube sweep.
// Each plan found either way is verified (BestPlan keeps only those).
TEST(Strategies, EachIsSwitchedByItsParameterAndWorksOnlyWhenOn) {
  const char* shared = std::getenv("LUNGPLAN_SMALL_WORKSPACE");
  if (!shared) GTEST_SKIP() << "run through ctest (needs the small workspace)";
  const Workspace ws{std::filesystem::path(shared)};
  const auto env = planner::Environment::load(ws, RobotSettings{});
  std::vector<planner::Target> targets;
  for (const auto& t : planner::read_targets_csv(ws(artifacts::phantom_targets), Frame::LPS))
    if (env.target_problem(t.lps, 0).empty()) targets.push_back(t);
  ASSERT_FALSE(targets.empty());
  planner::Settings base;
  base.seed = 5, base.iteration_limit = 3000, base.time_limit = 900, base.tube_sweep = false;
  struct Case {
    std::string name;
    std::function<void(planner::Settings&, bool)> set;
    std::vector<std::string> counters;  // counted when on, never when off
  };
  const std::vector<Case> cases = {
      {"aim_tubes", [](planner::Settings& s, bool on) { s.aim_tubes = on; }, {"aims", "aim_straight", "shots"}},
      {"pr_shot", [](planner::Settings& s, bool on) { s.pr_shot = on ? 0.5 : 0.0; }, {"shots"}},
      {"tube_sweep",
       [](planner::Settings& s, bool on) {
         s.tube_sweep = on;
         s.sweep_after_iterations = 1;  // before any plan: the sweep runs at once
         s.aim_tubes = true;
       },
       {"sweeps"}},
  };
  for (const auto& c : cases) {
    std::map<std::string, long> when_on;
    for (const bool on : {true, false}) {
      planner::Settings s = base;
      c.set(s, on);
      for (const auto& t : targets) {
        const planner::Plan p = plan_small(env, t, s);
        if (p.found()) {
          EXPECT_TRUE(p.details.contains("verification")) << c.name << " " << on << " " << t.id;
        }
        for (const auto& name : c.counters) {
          if (on) {
            when_on[name] += counted(p, name);
          } else {
            EXPECT_EQ(counted(p, name), 0) << c.name << " off, " << t.id << ": " << name;
          }
        }
      }
    }
    for (const auto& name : c.counters) EXPECT_GT(when_on[name], 0) << c.name << " on: " << name << " never counted";
  }
}
