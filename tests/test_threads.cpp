// What threads share: the search threads' sphere index and needle fields, and the planners, the
// export and the parallel loops run with two threads beside one. scripts/tsan runs these (and
// every other test labelled `threads`) under ThreadSanitizer, where a race fails the test.
#include <atomic>
#include <filesystem>
#include <map>
#include <random>
#include <set>
#include <thread>

#include <gtest/gtest.h>

#include "core/artifacts.hpp"
#include "core/json.hpp"
#include "core/parallel.hpp"
#include "planner/environment.hpp"
#include "planner/sphere_index.hpp"
#include "planner/targets.hpp"
#include "tests/helpers.hpp"

using namespace lungplan;
using lungplan::test::TempDir;

namespace {

// Radius queries from two threads at once against the brute-force answer: each thread asks its
// own 2000 queries (a point and a radius of its own) while the other asks its, and every answer
// must be exactly the spheres within the radius. The GNAT this index replaced kept the query
// point in a member that both threads wrote, and so answered some queries with the other
// thread's neighbours.
TEST(Threads, SphereIndexAnswersTwoThreadsAtOnceAsBruteForceDoes) {
  skeleton::Reach reach;
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> u(-100, 100), radius(0.5, 4);
  for (int i = 0; i < 3000; ++i) reach.spheres.push_back({i % 7, Vec3(u(rng), u(rng), u(rng)), radius(rng)});
  const planner::SphereIndex index(reach);
  EXPECT_GT(index.max_radius(), 3.9);
  constexpr int kQueries = 2000;
  std::atomic<int> wrong{0}, answered{0};
  std::atomic<long> found{0};
  std::atomic<bool> go{false};
  const auto worker = [&](std::uint32_t seed) {
    std::mt19937 r(seed);
    std::uniform_real_distribution<double> at(-110, 110), reach_mm(1, 40);
    std::vector<int> out;
    while (!go.load()) std::this_thread::yield();
    for (int q = 0; q < kQueries; ++q) {
      const Vec3 p(at(r), at(r), at(r));
      const double rad = reach_mm(r);
      index.near(p, rad, out);
      std::set<int> got(out.begin(), out.end()), want;
      for (int i = 0; i < int(reach.spheres.size()); ++i)
        if ((reach.spheres[std::size_t(i)].centre - p).norm() <= rad) want.insert(i);
      if (got != want || got.size() != out.size()) ++wrong;
      found += long(want.size());
      ++answered;
    }
  };
  std::thread a(worker, 1), b(worker, 2);
  go = true;
  a.join();
  b.join();
  EXPECT_EQ(answered.load(), 2 * kQueries);
  EXPECT_EQ(wrong.load(), 0);
  EXPECT_GT(found.load(), 2 * kQueries) << "the queries found too few spheres to test anything";
}

// Parallel loops give every index exactly once, on two threads.
TEST(Threads, ParallelLoopCoversEveryIndexOnceOnTwoThreads) {
  const ThreadLimit two(2);
  EXPECT_EQ(threads(), 2);
  std::vector<int> hits(100000, 0);
  std::atomic<int> calls{0};
  parallel_for(
      0, std::int64_t(hits.size()),
      [&](std::int64_t b, std::int64_t e) {
        ++calls;
        for (std::int64_t i = b; i < e; ++i) ++hits[std::size_t(i)];
      },
      1000);
  EXPECT_GT(calls.load(), 1);
  for (std::size_t i = 0; i < hits.size(); ++i) ASSERT_EQ(hits[i], 1) << i;
}

// The config of a small-phantom workspace copied from the fixture, with `threads` and planner
// settings.
std::string small_config(const TempDir& dir, const std::string& name, int threads, const std::string& planner) {
  test::copy_small_workspace(dir, name);
  const auto cfg = dir / (name + ".yaml");
  test::write_text(cfg, "workspace: " + name + "\nthreads: " + std::to_string(threads) +
                            "\ninput:\n  phantom: {seed: 3, preset: small}\nexport:\n  page_screenshot: false\n"
                            "planner:\n" +
                            planner);
  return cfg.string();
}

// What a workspace's plans say: the targets found, how many plan files there are, and the search
// threads each planned target's file records.
struct Planned {
  std::set<std::string> found;
  int files = 0;
  std::set<int> threads;
};

Planned planned(const std::filesystem::path& ws) {
  Planned out;
  for (const auto& e : std::filesystem::directory_iterator(ws / "plans")) {
    if (e.path().extension() != ".json" || e.path().filename() == "manifest.json") continue;
    ++out.files;
    const json j = read_json_file(e.path());
    if (j["status"] == "found") out.found.insert(j["id"].get<std::string>());
    if (j["status"] != "invalid_target") out.threads.insert(j["details"].value("threads", 0));
  }
  return out;
}

void expect_verified(const std::filesystem::path& ws) {
  const auto v = test::run_tool("lungplan-verify", "--workspace " + ws.string());
  EXPECT_EQ(v.exit_code, 0) << v.out << v.err;
  EXPECT_NE(v.out.find("0 invalid"), std::string::npos) << v.out;
}

// The planners with two search threads beside one on the small phantom's four nodules: the
// backward planner (anytime, with the local optimisation, under the margin cost, and with the tube
// sweep on a target the trees do not reach) and the forward baseline. Threads change which plan is found first, not
// whether: the backward planner solves the same targets, every plan passes the independent verifier, and each planned
// target's file says how many threads it had. (The forward baseline, as in the paper, solves none of these within its
// iterations; its two threads run and their misses are verified plan files.)
TEST(Threads, TwoThreadPlannersSolveWhatOneSolvesAndEveryPlanIsVerified) {
  if (!std::getenv("LUNGPLAN_SMALL_WORKSPACE")) GTEST_SKIP() << "run through ctest (needs the small workspace)";
  TempDir dir("threads-plan");
  const std::map<std::string, std::string> variants = {
      {"backward", "  seed: 3\n  iteration_limit: 6000\n  time_limit: 900\n"},
      {"polish", "  seed: 3\n  iteration_limit: 6000\n  time_limit: 900\n  local_optimisation: true\n"},
      {"margin", "  seed: 3\n  iteration_limit: 6000\n  time_limit: 900\n  cost: margin\n"},
      {"forward",
       "  seed: 3\n  planner: forward\n  iteration_limit: 20000\n  time_limit: 900\n  forward_start_timeout: 3600\n"},
      // The golden run's target low in the left lung, which the trees do not reach in 50
      // iterations: the first search sweeps the tubes while the second grows its trees.
      {"sweep",
       "  seed: 7\n  first_only: true\n  iteration_limit: 6000\n  time_limit: 900\n  sweep_after_iterations: 50\n"
       "targets:\n  points: [[50, 45, -85]]\n"},
  };
  for (const auto& [name, planner] : variants) {
    std::set<std::string> solved[2];
    for (int threads : {1, 2}) {
      const std::string ws = name + "-" + std::to_string(threads);
      const auto r = test::run_tool("lungplan", "run " + small_config(dir, ws, threads, planner) + " --until plan");
      EXPECT_TRUE(r.exit_code == 0 || r.exit_code == 4) << name << " " << threads << ": " << r.err;
      const Planned p = planned(dir / ws);
      EXPECT_EQ(p.files, name == "sweep" ? 1 : 4) << ws;
      EXPECT_EQ(p.threads, std::set<int>{threads}) << ws;
      solved[threads - 1] = p.found;
      expect_verified(dir / ws);
    }
    if (name == "forward") continue;
    EXPECT_FALSE(solved[0].empty()) << name;
    EXPECT_EQ(solved[0], solved[1]) << name << ": one and two threads solved different targets";
  }
}

// The export's parallel parts (the surfaces two at a time, smoothing and decimation in parallel
// loops) give byte-identical meshes on two threads and on one (a PLY's header aside: its
// provenance names the plan stage's fingerprint, which holds the thread count).
TEST(Threads, ExportOnTwoThreadsWritesTheMeshesOneThreadWrites) {
  if (!std::getenv("LUNGPLAN_SMALL_WORKSPACE")) GTEST_SKIP() << "run through ctest (needs the small workspace)";
  TempDir dir("threads-export");
  const std::string planner = "  seed: 3\n  first_only: true\n  time_limit: 900\n  iteration_limit: 6000\n";
  std::map<std::string, std::string> meshes[2];  // a PLY's after its header (which carries the provenance)
  for (int threads : {1, 2}) {
    const std::string ws = "export-" + std::to_string(threads);
    const auto r = test::run_tool("lungplan", "run " + small_config(dir, ws, threads, planner));
    ASSERT_EQ(r.exit_code, 0) << r.err;
    for (const auto& e : std::filesystem::directory_iterator(dir / ws / "meshes")) {
      const auto ext = e.path().extension();
      // The anatomy's meshes (the plans' differ: which plan two threads find first is not fixed).
      if ((ext != ".stl" && ext != ".ply") || e.path().filename().string().rfind("plan_", 0) == 0) continue;
      std::string bytes = test::read_text(e.path());
      if (ext == ".ply") bytes = bytes.substr(bytes.find("end_header"));
      meshes[threads - 1][e.path().filename().string()] = bytes;
    }
  }
  EXPECT_GE(meshes[0].size(), 6u);
  ASSERT_EQ(meshes[0].size(), meshes[1].size());
  for (const auto& [name, bytes] : meshes[0]) EXPECT_TRUE(bytes == meshes[1][name]) << name << " differs";
}

// The needle fields: asked for by two threads at once for each region, each is made once and
// both threads get the same field, which then answers as a field made alone does.
TEST(Threads, NeedleFieldsAskedForByTwoThreadsAreMadeOnce) {
  const char* shared = std::getenv("LUNGPLAN_SMALL_WORKSPACE");
  if (!shared) GTEST_SKIP() << "run through ctest (needs the small workspace)";
  const Workspace ws{std::filesystem::path(shared)};
  auto env = planner::Environment::load(ws, RobotSettings{});
  const auto alone = planner::Environment::load(ws, RobotSettings{});
  const auto targets = planner::read_targets_csv(ws(artifacts::phantom_targets), Frame::LPS);
  std::set<int> regions;
  for (const auto& t : targets)
    if (env.region_at(t.lps) != 0) regions.insert(env.region_at(t.lps));
  ASSERT_FALSE(regions.empty());
  for (int region : regions) {
    const planner::DistanceField* got[2] = {nullptr, nullptr};
    std::atomic<bool> go{false};
    std::thread a([&] {
      while (!go.load()) std::this_thread::yield();
      got[0] = &env.needle_field(region);
    });
    std::thread b([&] {
      while (!go.load()) std::this_thread::yield();
      got[1] = &env.needle_field(region);
    });
    go = true;
    a.join();
    b.join();
    EXPECT_EQ(got[0], got[1]) << region;
    const auto& mine = alone.needle_field(region);
    ASSERT_EQ(got[0]->grid.voxel_count(), mine.grid.voxel_count());
    for (std::size_t n = 0; n < mine.grid.voxel_count(); n += 97) ASSERT_EQ(got[0]->dist[n], mine.dist[n]) << n;
  }
}

}  // namespace
