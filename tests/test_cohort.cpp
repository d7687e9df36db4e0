// The cohort's expansion (cohort/cohort.hpp) without Snakemake: a cohort config read into its
// scans and robot variants, each pair one job config, and the workflow's files written from them.
#include <gtest/gtest.h>

#include "cohort/cohort.hpp"
#include "core/error.hpp"
#include "core/fs.hpp"
#include "tests/helpers.hpp"

using namespace lungplan;
using lungplan::test::TempDir;

namespace {

// Two phantom scans, the planner shared, and robots as given (YAML text after "robots:").
std::filesystem::path cohort_file(const TempDir& dir, const std::string& extra) {
  const auto path = dir.path() / "cohort.yaml";
  test::write_text(path,
                   "output: out\nthreads_per_job: 2\nplanner:\n  time_limit: 3\n"
                   "scans:\n"
                   "  - id: a\n    input: {phantom: {preset: small, seed: 1}}\n    targets: {atlas: {spacing_mm: 20}}\n"
                   "  - id: b\n    input: {phantom: {preset: small, seed: 2}}\n    targets: {atlas: {}}\n" +
                       extra);
  return path;
}

std::string usage_error(const std::filesystem::path& file) {
  try {
    (void)cohort::load(file);
  } catch (const Error& e) {
    EXPECT_EQ(e.code(), ExitCode::usage) << e.what();
    return e.what();
  }
  ADD_FAILURE() << "the cohort was accepted";
  return "";
}

}  // namespace

TEST(CohortExpansion, EachScanWithEachRobotIsOneJobConfig) {
  TempDir dir("cohort-expand");
  const auto c = cohort::load(cohort_file(dir, "robots:\n  paper: {}\n  thin: {bronchoscope_diameter_mm: 4}\n"));
  ASSERT_EQ(c.scans.size(), 2u);
  ASSERT_EQ(c.robots.size(), 2u);
  EXPECT_EQ(c.output, std::filesystem::absolute(dir.path() / "out").lexically_normal());
  EXPECT_EQ(c.scans[1].targets.spacing_mm, c.settings.atlas_spacing_mm);  // the cohort's spacing when none is given
  for (const auto& s : c.scans)
    for (const auto& r : c.robots) {
      const json j = cohort::run_config(c, s, r);
      EXPECT_EQ(j["workspace"], (c.output / s.id / r.name).string());
      EXPECT_EQ(j["threads"], 2);
      EXPECT_EQ(j["planner"]["time_limit"], 3.0);
      EXPECT_EQ(j["input"]["phantom"]["seed"], s.id == "a" ? 1 : 2);
      // A variant's keys are in its job's config and in no other.
      if (r.name == "thin")
        EXPECT_EQ(j["robot"]["bronchoscope_diameter_mm"], 4.0) << j.dump();
      else
        EXPECT_FALSE(j.contains("robot") && j["robot"].contains("bronchoscope_diameter_mm")) << j.dump();
    }
}

TEST(CohortExpansion, WithoutRobotsThePapersRobotAlone) {
  TempDir dir("cohort-expand");
  const auto c = cohort::load(cohort_file(dir, ""));
  ASSERT_EQ(c.robots.size(), 1u);
  EXPECT_EQ(c.robots[0].name, "paper");
  EXPECT_EQ(c.robots[0].robot.bronchoscope_diameter_mm, RobotSettings{}.bronchoscope_diameter_mm);
}

TEST(CohortExpansion, ARuleAJobWouldBreakIsRefusedBeforeAnyJobNamingScanAndRobot) {
  TempDir dir("cohort-expand");
  const auto file = cohort_file(dir, "robots:\n  paper: {}\n");
  // Both keys in range alone; together the margin cost has no time.
  std::string text = test::read_text(file);
  text.replace(text.find("  time_limit: 3\n"), 15, "  time_limit: 3\n  cost: margin\n  margin_time_limit: 0\n");
  test::write_text(file, text);
  const std::string msg = usage_error(file);
  for (const char* word : {"scans[0]", "id a", "robot paper", "planner.cost margin", "planner.margin_time_limit"})
    EXPECT_NE(msg.find(word), std::string::npos) << word << " in: " << msg;
  EXPECT_FALSE(std::filesystem::exists(dir.path() / "out")) << "load() wrote something";
}

TEST(CohortExpansion, PrepareWritesEveryJobsConfigAndTheStageTable) {
  TempDir dir("cohort-expand");
  const auto c = cohort::load(cohort_file(dir, "robots:\n  paper: {}\n  thin: {bronchoscope_diameter_mm: 4}\n"));
  const auto wf = cohort::prepare(c, dir.path() / "bin", dir.path() / "workflow");
  for (const auto& s : c.scans)
    for (const auto& r : c.robots) {
      const auto cfg = c.output / ".cohort/configs" / s.id / (r.name + ".yaml");
      ASSERT_TRUE(std::filesystem::is_regular_file(cfg)) << cfg;
      EXPECT_NE(test::read_text(cfg).find("\"workspace\": \"" + (c.output / s.id / r.name).string() + "\""),
                std::string::npos);
    }
  const json w = json::parse(test::read_text(wf));
  EXPECT_EQ(w["robots"], json::array({"paper", "thin"}));
  EXPECT_EQ(w["threads_per_job"], 2);
  // The stage table is the pipeline's: the reach stage depends on the robot, the skeleton not.
  EXPECT_TRUE(w["stages"]["reach"]["robot"].get<bool>());
  EXPECT_FALSE(w["stages"]["skeleton"]["robot"].get<bool>());
  EXPECT_EQ(w["stages"]["plan"]["folders"][0], "plans");
  // Its upstream stages, from which the Snakefile's one stage rule orders the jobs.
  EXPECT_EQ(w["stages"]["skeleton"]["upstream"], json::array({"segmentation"}));
  EXPECT_TRUE(w["stages"]["phantom"]["upstream"].empty());
  // The thickest needle of the variants sets the atlas targets' clearance.
  EXPECT_DOUBLE_EQ(w["scans"]["a"]["targets"]["clearance_mm"].get<double>(),
                   0.5 * std::max(c.robots[0].robot.needle_diameter_mm, c.robots[1].robot.needle_diameter_mm));
  // A second prepare with nothing changed rewrites nothing (Snakemake reruns what is older).
  const auto before = std::filesystem::last_write_time(wf);
  (void)cohort::prepare(c, dir.path() / "bin", dir.path() / "workflow");
  EXPECT_EQ(std::filesystem::last_write_time(wf), before);
}
