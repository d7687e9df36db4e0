// The driver: freshness, reruns of exactly what changed, interrupted stages, bad input.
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

namespace {

std::string demo_config(const TempDir& dir, const std::string& extra = "") {
  const auto path = dir / "run.yaml";
  test::write_text(path, "workspace: ws\ninput:\n  phantom: {seed: 3, preset: small}\n" + extra);
  return path.string();
}

// `lungplan run ARGS --json`: its summary on stdout says which stages ran.
test::CommandResult run_json(const std::string& args) { return test::run_tool("lungplan", "run " + args + " --json"); }

// What a `run_json` did, from the summary on its last line (`lungplan run --json`): the stages it
// ran (`what` "ran") or found fresh ("skipped"); empty when it printed none (it failed).
std::vector<std::string> run_summary(const test::CommandResult& r, const std::string& what) {
  std::istringstream lines(r.out);
  std::string line, last;
  while (std::getline(lines, line))
    if (!line.empty()) last = line;
  if (last.empty() || last.front() != '{') return {};
  return json::parse(last)[what].get<std::vector<std::string>>();
}

std::vector<std::string> ran_stages(const test::CommandResult& r) { return run_summary(r, "ran"); }
std::vector<std::string> skipped_stages(const test::CommandResult& r) { return run_summary(r, "skipped"); }

}  // namespace

TEST(Pipeline, SecondRunDoesNoStageWork) {
  TempDir dir("pipe");
  const std::string cfg = demo_config(dir);
  const auto first = run_json(cfg + " --until phantom");
  ASSERT_EQ(first.exit_code, 0) << first.err;
  EXPECT_EQ(ran_stages(first), std::vector<std::string>{"phantom"}) << first.err;
  const auto second = run_json(cfg + " --until phantom");
  ASSERT_EQ(second.exit_code, 0) << second.err;
  EXPECT_TRUE(ran_stages(second).empty()) << second.err;
  EXPECT_EQ(skipped_stages(second), std::vector<std::string>{"phantom"}) << second.out;
  const auto status = test::run_tool("lungplan", "status " + cfg);
  EXPECT_EQ(status.exit_code, 0);
  EXPECT_NE(status.out.find("phantom: fresh"), std::string::npos) << status.out;
  // The same as JSON: the phantom stage and each of its artifacts fresh, the next stage missing.
  const auto machine = test::run_tool("lungplan", "status --json " + cfg);
  ASSERT_EQ(machine.exit_code, 0) << machine.err;
  const json report = json::parse(machine.out);
  ASSERT_GE(report["stages"].size(), 2u) << machine.out;
  EXPECT_EQ(report["stages"][0]["name"], "phantom");
  EXPECT_EQ(report["stages"][0]["state"], "fresh");
  EXPECT_FALSE(report["stages"][0]["artifacts"].empty());
  for (const auto& a : report["stages"][0]["artifacts"]) EXPECT_EQ(a["state"], "fresh") << a.dump();
  EXPECT_EQ(report["stages"][1]["name"], "segmentation");
  EXPECT_EQ(report["stages"][1]["state"], "missing");
  const json manifest = read_json_file(dir / "ws/phantom/manifest.json");
  EXPECT_EQ(manifest["stage"], "phantom");
  EXPECT_GT(manifest["peak_memory_bytes"].get<double>(), 0);
  EXPECT_EQ(manifest["settings"]["input.phantom.seed"], 3);
}

TEST(Pipeline, ChangedSettingMakesItsStageStale) {
  TempDir dir("pipe");
  ASSERT_EQ(test::run_tool("lungplan", "run " + demo_config(dir) + " --until phantom").exit_code, 0);
  const std::string changed = demo_config(dir, "");
  test::write_text(changed, "workspace: ws\ninput:\n  phantom: {seed: 4, preset: small}\n");
  const auto status = test::run_tool("lungplan", "status " + changed);
  EXPECT_NE(status.out.find("phantom: stale"), std::string::npos) << status.out;
  EXPECT_NE(status.out.find("setting input.phantom.seed changed from 3 to 4"), std::string::npos) << status.out;
  const auto rerun = run_json(changed + " --until phantom");
  EXPECT_EQ(ran_stages(rerun), std::vector<std::string>{"phantom"}) << rerun.err;
}

// An artifact edited since its stage wrote it is never overwritten by a run: the run stops with
// exit 2 naming it and the two ways on, the file as the user left it; --force recomputes it.
TEST(Pipeline, ModifiedArtifactIsKeptUntilForced) {
  TempDir dir("pipe");
  const std::string cfg = demo_config(dir);
  ASSERT_EQ(test::run_tool("lungplan", "run " + cfg + " --until phantom").exit_code, 0);
  test::write_text(dir / "ws/phantom/targets.csv", "id,x,y,z\n");
  const auto status = test::run_tool("lungplan", "status " + cfg);
  EXPECT_NE(status.out.find("output phantom/targets.csv was modified"), std::string::npos) << status.out;
  EXPECT_NE(status.out.find("edited by hand, not adopted"), std::string::npos) << status.out;
  const json report = json::parse(test::run_tool("lungplan", "status --json " + cfg).out);
  std::map<std::string, std::string> states;
  for (const auto& a : report["stages"][0]["artifacts"]) states[a["path"]] = a["state"];
  EXPECT_EQ(states["phantom/targets.csv"], "edited") << report.dump();
  EXPECT_EQ(states["phantom/ct.nii.gz"], "stale") << report.dump();
  const auto run = test::run_tool("lungplan", "run " + cfg + " --until phantom");
  EXPECT_EQ(run.exit_code, 2) << run.err;
  EXPECT_NE(run.err.find("phantom/targets.csv"), std::string::npos) << run.err;
  EXPECT_NE(run.err.find("lungplan adopt"), std::string::npos) << run.err;
  EXPECT_NE(run.err.find("--force phantom"), std::string::npos) << run.err;
  EXPECT_EQ(test::read_text(dir / "ws/phantom/targets.csv"), "id,x,y,z\n");
  const auto forced = test::run_tool("lungplan", "run " + cfg + " --until phantom --force phantom");
  ASSERT_EQ(forced.exit_code, 0) << forced.err;
  EXPECT_NE(test::read_text(dir / "ws/phantom/targets.csv"), "id,x,y,z\n");
}

TEST(Pipeline, KilledStageIsRedoneAndNoPartialFileRemains) {
  TempDir dir("pipe");
  // The full-size phantom takes long enough to be killed in the middle.
  const auto cfg = dir / "big.yaml";
  test::write_text(cfg, "workspace: ws\ninput:\n  phantom: {seed: 3}\n");
  const pid_t pid = fork();
  if (pid == 0) {
    const std::string bin = (test::bin_dir() / "lungplan").string();
    freopen("/dev/null", "w", stderr);
    execl(bin.c_str(), bin.c_str(), "run", cfg.c_str(), "--until", "phantom", static_cast<char*>(nullptr));
    _exit(127);
  }
  std::this_thread::sleep_for(std::chrono::milliseconds(2500));
  kill(pid, SIGKILL);
  int status = 0;
  waitpid(pid, &status, 0);
  ASSERT_TRUE(WIFSIGNALED(status)) << "the stage finished before it could be killed";
  EXPECT_FALSE(std::filesystem::exists(dir / "ws/phantom/manifest.json"));
  const auto st = test::run_tool("lungplan", "status " + cfg.string());
  EXPECT_NE(st.out.find("phantom: missing"), std::string::npos) << st.out;
  const auto rerun = run_json(cfg.string() + " --until phantom");
  ASSERT_EQ(rerun.exit_code, 0) << rerun.err;
  EXPECT_EQ(ran_stages(rerun), std::vector<std::string>{"phantom"});
  for (const auto& e : std::filesystem::recursive_directory_iterator(dir / "ws"))
    EXPECT_EQ(e.path().filename().string().rfind(".tmp-", 0), std::string::npos) << e.path();
}

TEST(Pipeline, BadConfigsExitTwoNamingTheKey) {
  TempDir dir("pipe");
  auto r = test::run_tool("lungplan", "run " + demo_config(dir, "planner:\n  time_limt: 3\n"));
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("did you mean 'planner.time_limit'"), std::string::npos) << r.err;
  r = test::run_tool("lungplan", "run " + demo_config(dir, "planner:\n  time_limit: soon\n"));
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("planner.time_limit"), std::string::npos) << r.err;
  r = test::run_tool("lungplan", "run " + demo_config(dir, "robot:\n  needle_min_radius_mm: -5\n"));
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("robot.needle_min_radius_mm"), std::string::npos) << r.err;
  r = test::run_tool("lungplan", "run " + (dir / "nope.yaml").string());
  EXPECT_EQ(r.exit_code, 2);
  r = test::run_tool("lungplan", "run " + demo_config(dir) + " --until nonsense");
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("unknown stage 'nonsense'"), std::string::npos) << r.err;
  r = test::run_tool("lungplan", "frobnicate");
  EXPECT_EQ(r.exit_code, 2);
}

TEST(Pipeline, HelpListsTypesDefaultsAndUnits) {
  const auto r = test::run_tool("lungplan", "run --help");
  EXPECT_TRUE(r.err.empty()) << r.err;
  EXPECT_EQ(r.exit_code, 0);
  EXPECT_NE(r.out.find("--time-limit"), std::string::npos);
  EXPECT_NE(r.out.find("real, s, default 10"), std::string::npos) << r.out;
}

// What a stage records of its code and of its upstream stages' results: a workspace whose stage
// was made by another algorithm version has that stage and those after it stale, saying so; an
// upstream stage with other results under the same settings (another build's, its folder
// replaced) makes the stages after it stale, although every fingerprint is the same.
TEST(Pipeline, AnotherAlgorithmVersionOrOtherUpstreamResultsMakeStagesStale) {
  TempDir dir("algo");
  const std::string cfg = small_run(dir);
  ASSERT_EQ(test::run_tool("lungplan", "run " + cfg + " --until reach").exit_code, 0);
  const auto manifest = dir / "ws/skeleton/manifest.json";
  json m = read_json_file(manifest);
  ASSERT_EQ(m["algorithm"], skeleton::kSkeletonAlgorithmVersion);
  m["algorithm"] = 9;  // made by a lungplan whose skeleton was at version 9
  write_json_atomic(manifest, m);
  auto status = test::run_tool("lungplan", "status " + cfg);
  EXPECT_NE(status.out.find("skeleton: stale\n  because algorithm " +
                            std::to_string(skeleton::kSkeletonAlgorithmVersion) + ", the workspace has 9"),
            std::string::npos)
      << status.out;
  EXPECT_NE(status.out.find("segmentation: fresh"), std::string::npos) << status.out;
  EXPECT_NE(status.out.find("reach: stale"), std::string::npos) << status.out;
  auto rerun = run_json(cfg + " --until reach");
  ASSERT_EQ(rerun.exit_code, 0) << rerun.err;
  EXPECT_EQ(ran_stages(rerun), (std::vector<std::string>{"skeleton", "reach"})) << rerun.err;
  // Same settings and code, other results: the segmentation's lungs replaced as another build might
  // have made them, its manifest recording them.
  const auto lungs = dir / "ws/segmentation/lungs.nii.gz";
  Mask l = io::read_mask(lungs);
  for (std::size_t n = 0; n < l.data.size(); n += 5) l.data[n] = 0;
  io::write(lungs, l);
  // Recorded as the stage's own, as a run of that build leaves it: outputs and hashes agree.
  json seg = read_json_file(dir / "ws/segmentation/manifest.json");
  seg["outputs"]["segmentation/lungs.nii.gz"] = fs::hex64(fs::hash_path(lungs));
  write_json_atomic(dir / "ws/segmentation/manifest.json", seg);
  status = test::run_tool("lungplan", "status " + cfg);
  EXPECT_NE(status.out.find("segmentation: fresh"), std::string::npos) << status.out;
  EXPECT_NE(status.out.find("upstream stage 'segmentation' has other results than this stage was made from"),
            std::string::npos)
      << status.out;
  rerun = run_json(cfg + " --until reach");
  ASSERT_EQ(rerun.exit_code, 0) << rerun.err;
  EXPECT_EQ(ran_stages(rerun), (std::vector<std::string>{"skeleton", "reach"})) << rerun.err;
}

// Files of the user's in a stage folder (notes in segmentation/, a liver mesh from another tool in
// meshes/) are never deleted: the run stops before any stage with exit 2 naming them and the two
// ways on, and every file stays; a workspace folder that holds a user's segmentation/ before
// lungplan ever ran there is refused too.
TEST(Pipeline, UserFilesInStageFoldersAreNeverDeleted) {
  TempDir dir("userfiles");
  const std::string cfg = small_run(dir);
  ASSERT_EQ(test::run_tool("lungplan", "run " + cfg + " --until reach").exit_code, 0);
  test::write_text(dir / "ws/segmentation/notes.txt", "leak at the left B6, fixed by hand");
  std::filesystem::create_directories(dir / "ws/meshes/other");
  test::write_text(dir / "ws/meshes/other/liver.stl", "solid liver\nendsolid liver\n");
  // Only the stages that would run matter: the segmentation is fresh unless forced.
  for (const std::string force : {"", " --force segmentation", " --force all"}) {
    const auto r = run_json(cfg + force);
    EXPECT_EQ(r.exit_code, 2) << force << ": " << r.err;
    EXPECT_EQ(r.err.find("segmentation/notes.txt") != std::string::npos, !force.empty()) << r.err;
    EXPECT_NE(r.err.find("meshes/other/liver.stl"), std::string::npos) << r.err;
    EXPECT_NE(r.err.find("move them out of the workspace, or choose another workspace"), std::string::npos) << r.err;
    EXPECT_TRUE(ran_stages(r).empty()) << r.err;
  }
  EXPECT_EQ(test::read_text(dir / "ws/segmentation/notes.txt"), "leak at the left B6, fixed by hand");
  EXPECT_EQ(test::read_text(dir / "ws/meshes/other/liver.stl"), "solid liver\nendsolid liver\n");
  EXPECT_TRUE(std::filesystem::exists(dir / "ws/segmentation/airways.nii.gz"));
  std::filesystem::remove(dir / "ws/segmentation/notes.txt");
  std::filesystem::remove_all(dir / "ws/meshes");
  const auto ok = test::run_tool("lungplan", "run " + cfg);
  EXPECT_EQ(ok.exit_code, 0) << ok.err;
  // A new workspace over a folder of the user's.
  TempDir fresh("userfolder");
  std::filesystem::create_directories(fresh / "ws/segmentation");
  test::write_text(fresh / "ws/segmentation/mine.nii.gz", "not lungplan's");
  const auto r = test::run_tool("lungplan", "run " + demo_config(fresh));
  EXPECT_EQ(r.exit_code, 2) << r.err;
  EXPECT_NE(r.err.find("segmentation/mine.nii.gz"), std::string::npos) << r.err;
  EXPECT_FALSE(std::filesystem::exists(fresh / "ws/phantom")) << "a stage ran before the refusal";
  EXPECT_EQ(test::read_text(fresh / "ws/segmentation/mine.nii.gz"), "not lungplan's");
}

// The clinical loop: an airway mask corrected by hand (a branch removed, as in 3D Slicer) is not
// overwritten by a run (exit 2 naming it); `lungplan adopt` records it, rebuilds the obstacle map
// from it, and the next run replans on it without redoing the segmentation; the plan's provenance
// and the review page say the anatomy was corrected by hand; a later change that would redo the
// segmentation stops again, and --force segmentation recomputes it.
// Long because it is one user's session on one workspace, step after step.
TEST(Pipeline, AHandEditedAirwayMaskIsKeptAdoptedAndPlannedOn) {
  TempDir dir("handedit");
  const std::string cfg = small_run(dir, "export:\n  page_screenshot: false\n");
  ASSERT_EQ(test::run_tool("lungplan", "run " + cfg).exit_code % 4, 0);
  const auto airways = dir / "ws/segmentation/airways.nii.gz";
  Mask a = io::read_mask(airways);
  const Grid& g = a.grid;
  std::int64_t removed = 0;
  for (std::int64_t k = 0; k < g.size[2] / 3; ++k)  // the lowest third of the tree, gone
    for (std::int64_t j = 0; j < g.size[1]; ++j)
      for (std::int64_t i = 0; i < g.size[0]; ++i)
        if (a(i, j, k)) a(i, j, k) = 0, ++removed;
  ASSERT_GT(removed, 100);
  io::write(airways, a);
  const std::string edited = test::read_text(airways);
  auto r = test::run_tool("lungplan", "run " + cfg);
  EXPECT_EQ(r.exit_code, 2) << r.err;
  EXPECT_NE(r.err.find(airways.string()), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("edited by hand"), std::string::npos) << r.err;
  EXPECT_EQ(test::read_text(airways), edited);
  // Adopted: recorded, the obstacle map rebuilt from it, the stages after stale.
  r = test::run_tool("lungplan", "adopt " + airways.string());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.err.find("skeleton reach plan export"), std::string::npos) << r.err;
  const json seg = read_json_file(dir / "ws/segmentation/manifest.json");
  ASSERT_TRUE(seg.contains("edited_by_hand")) << seg.dump().substr(0, 400);
  EXPECT_TRUE(seg["edited_by_hand"].contains("segmentation/airways.nii.gz"));
  EXPECT_FALSE(seg["edited_by_hand"]["segmentation/airways.nii.gz"]["adopted_at"].get<std::string>().empty());
  const Mask obstacles = io::read_mask(dir / "ws/segmentation/obstacles.nii.gz");
  std::size_t wrong = 0;
  for (std::size_t n = 0; n < a.data.size(); ++n) wrong += a.data[n] && obstacles.data[n] != obstacle::airway;
  EXPECT_EQ(wrong, 0u) << "airway voxels of the edit not coded as airway in the rebuilt obstacle map";
  auto status = test::run_tool("lungplan", "status " + cfg);
  EXPECT_NE(status.out.find("segmentation: fresh"), std::string::npos) << status.out;
  EXPECT_NE(status.out.find("edited by hand, adopted"), std::string::npos) << status.out;
  EXPECT_NE(status.out.find("skeleton: stale"), std::string::npos) << status.out;
  r = run_json(cfg);
  EXPECT_EQ(r.exit_code % 4, 0) << r.err;
  EXPECT_EQ(ran_stages(r), (std::vector<std::string>{"skeleton", "reach", "plan", "export"})) << r.err;
  EXPECT_EQ(test::read_text(airways), edited);
  const auto provenance = io::read_provenance(dir / "ws/skeleton/airway_tree.json");
  ASSERT_TRUE(provenance);
  EXPECT_NE(provenance->dump().find("segmentation/airways.nii.gz"), std::string::npos) << provenance->dump();
  bool any_plan = false;
  for (const auto& e : std::filesystem::directory_iterator(dir / "ws/plans")) {
    if (e.path().extension() != ".json" || e.path().filename() == "manifest.json") continue;
    any_plan = true;
    const json p = read_json_file(e.path());
    EXPECT_EQ(p["provenance"]["built_on_hand_edits"][0]["file"], "segmentation/airways.nii.gz") << e.path();
  }
  EXPECT_TRUE(any_plan);
  EXPECT_NE(test::read_text(dir / "ws/qc/review/index.html").find("airways corrected by hand"), std::string::npos);
  // A change that would redo the segmentation stops at the adopted edit; --force redoes it.
  const auto changed = (dir / "changed.yaml").string();
  test::write_text(changed, test::read_text(cfg) + "segmentation:\n  airway:\n    track: false\n");
  r = test::run_tool("lungplan", "run " + changed);
  EXPECT_EQ(r.exit_code, 2) << r.err;
  EXPECT_NE(r.err.find("adopted"), std::string::npos) << r.err;
  EXPECT_EQ(test::read_text(airways), edited);
  r = test::run_tool("lungplan", "run " + changed + " --force segmentation --until skeleton");
  EXPECT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(test::read_text(airways), edited);
  EXPECT_FALSE(read_json_file(dir / "ws/segmentation/manifest.json").contains("edited_by_hand"));
  // Bad adoptions: a file no stage wrote, a file that is not a volume any more.
  test::write_text(dir / "elsewhere.nii.gz", "x");
  r = test::run_tool("lungplan", "adopt " + (dir / "elsewhere.nii.gz").string());
  EXPECT_EQ(r.exit_code, 2) << r.err;
  EXPECT_NE(r.err.find("not an artifact of a lungplan workspace"), std::string::npos) << r.err;
  test::write_text(airways, "not a volume");
  r = test::run_tool("lungplan", "adopt " + airways.string());
  EXPECT_EQ(r.exit_code, 3) << r.err;
  EXPECT_NE(r.err.find("airways.nii.gz"), std::string::npos) << r.err;
  EXPECT_FALSE(read_json_file(dir / "ws/segmentation/manifest.json").contains("edited_by_hand"));
}

// Long because it is one workspace run, changed and rerun, step after step.
TEST(Pipeline, EveryStageOnTheSmallPhantomAndOnlyWhatChangedReruns) {
  TempDir dir("full");
  const std::string cfg = small_run(dir, "", true);
  const auto first = run_json(cfg);
  ASSERT_EQ(first.exit_code, 0) << first.err;
  EXPECT_EQ(ran_stages(first),
            (std::vector<std::string>{"phantom", "segmentation", "skeleton", "reach", "plan", "export"}))
      << first.err;
  const auto verify = test::run_tool("lungplan-verify", "--workspace " + (dir / "ws").string());
  EXPECT_EQ(verify.exit_code, 0) << verify.out;
  EXPECT_NE(verify.out.find("0 invalid"), std::string::npos) << verify.out;
  // The reach stage stored the planner's distance fields, and the plan stage mapped them (the tube's
  // and the airways' fields, and one needle field per region it planned in) instead of building them.
  const json reach = read_json_file(dir / "ws/reach/manifest.json");
  for (const char* f : {"reach/fields/tube_vessels.nii", "reach/fields/tube_vessels_fissures.nii",
                        "reach/fields/airways.nii", "reach/fields/needle_1.nii"})
    EXPECT_TRUE(reach["outputs"].contains(f)) << f << " " << reach["outputs"].dump();
  const json planned = read_json_file(dir / "ws/plans/manifest.json");
  EXPECT_GE(planned["report"]["distance_fields_mapped"].get<int>(), 3) << planned["report"].dump();
  // The default tube rule (lobe): every found plan says so and has no tube outside its lobe
  // beyond the airway wall, nor across a fissure.
  int found = 0;
  for (const auto& e : std::filesystem::directory_iterator(dir / "ws/plans")) {
    if (e.path().extension() != ".json" || e.path().filename() == "manifest.json") continue;
    const json plan = read_json_file(e.path());
    EXPECT_EQ(plan["constraints"]["tube_region"], "lobe") << e.path();
    if (plan["status"] != "found") continue;
    ++found;
    const json& m = plan["details"]["verification"];
    EXPECT_EQ(m["tube_outside_region_mm"].get<double>(), 0.0) << e.path();
    EXPECT_LE(m["tube_outside_lung_mm"].get<double>(), plan["constraints"]["airway_wall_mm"].get<double>() + 0.5)
        << e.path();
    EXPECT_EQ(m["tube_fissure_crossings"].get<int>(), 0) << e.path();
    // The bronchoscope: no bend under its limit, the room for its radius at every pose, poses at
    // most 2 mm apart (skeleton/scope.hpp).
    EXPECT_GE(m["bronchoscope_min_bend_radius_mm"].get<double>(),
              plan["robot"]["bronchoscope_min_radius_mm"].get<double>())
        << e.path();
    EXPECT_GE(m["bronchoscope_min_clearance_mm"].get<double>(),
              0.5 * plan["robot"]["bronchoscope_diameter_mm"].get<double>() - 0.5)
        << e.path();
    EXPECT_GT(plan["stages"]["bronchoscope"].size(), 10u) << e.path();
  }
  EXPECT_GT(found, 0);
  EXPECT_TRUE(std::filesystem::exists(dir / "ws/meshes/scene.glb"));
  EXPECT_TRUE(std::filesystem::exists(dir / "ws/meshes/airways.stl"));
  EXPECT_TRUE(std::filesystem::exists(dir / "ws/qc/segmentation/airway_projection.png"));
  EXPECT_TRUE(std::filesystem::exists(dir / "ws/qc/skeleton/airway_lobes.png"));
  // A planner setting: the plan and what comes after it.
  test::write_text(cfg, test::read_text(cfg) + "  seed: 9\n");
  auto again = run_json(cfg);
  ASSERT_EQ(again.exit_code, 0) << again.err;
  EXPECT_EQ(ran_stages(again), (std::vector<std::string>{"plan", "export"})) << again.err;
  // A skeleton setting: the skeleton and everything after it; phantom and segmentation stay.
  test::write_text(cfg, test::read_text(cfg) + "skeleton:\n  min_spur_length_mm: 2.5\n");
  again = run_json(cfg);
  EXPECT_EQ(ran_stages(again), (std::vector<std::string>{"skeleton", "reach", "plan", "export"})) << again.err;
  again = run_json(cfg);
  EXPECT_TRUE(ran_stages(again).empty()) << again.err;
  // --force reruns a stage and those after it.
  again = run_json(cfg + " --force reach");
  EXPECT_EQ(ran_stages(again), (std::vector<std::string>{"reach", "plan", "export"})) << again.err;
}

// lungplan-eval on a phantom workspace scores the lobes found in the CT (Dice per lobe by name)
// and the fissures (mean distance each way), and says so in its table.
TEST(Eval, ScoresTheLobesAndFissuresFoundInTheCt) {
  TempDir dir("evallobes");
  // The full phantom: the small one's voxels are too coarse for its fissures (its lungs stay whole).
  test::write_text(dir / "full.yaml", "workspace: ws\ninput:\n  phantom: {seed: 1}\n");
  ASSERT_EQ(test::run_tool("lungplan", "run " + (dir / "full.yaml").string() + " --until segmentation").exit_code, 0);
  const auto out = dir / "eval.json";
  const auto r = test::run_tool("lungplan-eval", "--workspace " + (dir / "ws").string() + " --json " + out.string());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.out.find("dice lobes, mean"), std::string::npos) << r.out;
  const json j = read_json_file(out);
  ASSERT_TRUE(j.contains("lobes")) << j.dump();
  EXPECT_GE(j["lobes"]["dice_mean"].get<double>(), 0.9);
  for (const char* lobe : {"RUL", "RML", "RLL", "LUL", "LLL"}) EXPECT_GT(j["lobes"]["dice"][lobe].get<double>(), 0.8);
  EXPECT_LT(j["lobes"]["fissure_found_to_truth_mm"].get<double>(), 2.0);
  EXPECT_LT(j["lobes"]["fissure_truth_to_found_mm"].get<double>(), 3.0);
}

TEST(Docs, ReadmeTestCommandIsWhatCiRuns) {
  const std::string readme = test::read_text(test::source_dir() / "README.md");
  const std::string ci = test::read_text(test::source_dir() / ".ci/run");
  const std::string command = "scripts/setup && ctest --test-dir build --output-on-failure -j2";
  EXPECT_NE(readme.find(command), std::string::npos);
  EXPECT_NE(ci.find(command), std::string::npos);
  EXPECT_NE(readme.find("scripts/setup && build/bin/lungplan run configs/demo.yaml"), std::string::npos);
}

// One run per stage: a stage tool run alone runs the same stage body as `lungplan run`, so its
// artifacts hold what the workspace's hold (their provenance names their own run), and it leaves a manifest beside them
// naming the file it was given.
TEST(StageTools, AloneRunsTheStageItselfAndWritesAManifest) {
  TempDir dir("alone");
  ASSERT_EQ(test::run_tool("lungplan", "run " + small_run(dir) + " --until skeleton").exit_code, 0);
  const auto airways = dir / "ws/segmentation/airways.nii.gz";
  const auto r =
      test::run_tool("lungplan-skeleton", "--airways " + airways.string() + " --out " + (dir / "alone").string());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  // The same content; each file's provenance names its own run (the fingerprint covers the inputs).
  EXPECT_EQ(io::read_mask(dir / "alone/skeleton.nii.gz").data, io::read_mask(dir / "ws/skeleton/skeleton.nii.gz").data);
  json alone_tree = read_json_file(dir / "alone/airway_tree.json"),
       ws_tree = read_json_file(dir / "ws/skeleton/airway_tree.json");
  const json alone_origin = alone_tree["provenance"], ws_origin = ws_tree["provenance"];
  alone_tree.erase("provenance"), ws_tree.erase("provenance");
  EXPECT_EQ(alone_tree, ws_tree);
  EXPECT_EQ(alone_origin["settings"], ws_origin["settings"]);
  const json m = read_json_file(dir / "alone/manifest.json");
  EXPECT_EQ(alone_origin["fingerprint"], m["fingerprint"]);
  EXPECT_EQ((*io::read_provenance(dir / "alone/skeleton.nii.gz"))["fingerprint"], m["fingerprint"]);
  EXPECT_EQ(m["stage"], "skeleton");
  EXPECT_TRUE(m["outputs"].contains("skeleton.nii.gz")) << m.dump();
  EXPECT_TRUE(m["outputs"].contains("airway_tree.json")) << m.dump();
  EXPECT_TRUE(m["external_inputs"].contains(airways.string())) << m.dump();
  EXPECT_EQ(m["fingerprint"].get<std::string>().empty(), false);
  // `lungplan provenance` prints what the files carry; a file that carries none exits 3 naming it.
  const auto shown = test::run_tool("lungplan", "provenance " + (dir / "alone/skeleton.nii.gz").string() + " " +
                                                    (dir / "ws/segmentation/labels.json").string());
  ASSERT_EQ(shown.exit_code, 0) << shown.err;
  const json printed = json::parse(shown.out);
  EXPECT_EQ(printed.at((dir / "alone/skeleton.nii.gz").string()).at("stage"), "skeleton");
  EXPECT_EQ(printed.at((dir / "ws/segmentation/labels.json").string()).at("stage"), "segmentation");
  const auto none = test::run_tool("lungplan", "provenance " + (dir / "alone/manifest.json").string());
  EXPECT_EQ(none.exit_code, 3);
  EXPECT_NE(none.err.find("manifest.json' carries no provenance"), std::string::npos) << none.err;
}
