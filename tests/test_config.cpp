// The parameter schema: validation messages, overrides, and the generated reference.
#include <gtest/gtest.h>

#include "core/config.hpp"
#include "core/error.hpp"
#include "pipeline/config.hpp"
#include "tests/helpers.hpp"

using namespace lungplan;
using lungplan::test::TempDir;

namespace {

std::string load_error(const TempDir& dir, const std::string& yaml, const cli::Overrides& overrides = {}) {
  const auto file = dir / "c.yaml";
  test::write_text(file, yaml);
  try {
    pipeline::load_config(file, overrides, true);
  } catch (const Error& e) {
    EXPECT_EQ(e.code(), ExitCode::usage);
    return e.full_message();
  }
  return "";
}

}  // namespace

TEST(Config, LoadsTypedValuesAndResolvesPathsAgainstTheFile) {
  TempDir dir("cfg");
  test::write_text(dir / "c.yaml",
                   "workspace: out/w\ninput:\n  phantom: {seed: 7, preset: small}\n"
                   "planner:\n  time_limit: 2.5\n  first_only: yes\ntargets:\n  points: [[1, 2, 3]]\n  frame: RAS\n");
  const auto cfg = pipeline::load_config(dir / "c.yaml", {}, true);
  EXPECT_EQ(cfg.mode, pipeline::InputMode::phantom);
  EXPECT_EQ(cfg.config.input.phantom.seed, 7);
  EXPECT_EQ(cfg.config.input.phantom.preset, phantom::Preset::small);
  EXPECT_DOUBLE_EQ(cfg.config.planner.time_limit, 2.5);
  EXPECT_TRUE(cfg.config.planner.first_only);
  ASSERT_EQ(cfg.config.targets.points.size(), 1u);
  EXPECT_DOUBLE_EQ(cfg.config.targets.points[0][2], 3.0);
  EXPECT_EQ(cfg.config.targets.frame, Frame::RAS);
  EXPECT_EQ(std::filesystem::path(cfg.config.workspace), (dir.path() / "out/w").lexically_normal());
}

TEST(Config, UnknownKeyNamesFileLineAndSuggests) {
  TempDir dir("cfg");
  const auto msg = load_error(dir, "workspace: w\ninput:\n  phantom: {seed: 1}\nplanner:\n  time_limt: 3\n");
  EXPECT_NE(msg.find("c.yaml"), std::string::npos) << msg;
  EXPECT_NE(msg.find("line 5"), std::string::npos) << msg;
  EXPECT_NE(msg.find("planner.time_limt"), std::string::npos) << msg;
  EXPECT_NE(msg.find("did you mean 'planner.time_limit'"), std::string::npos) << msg;
}

TEST(Config, RightNameInTheWrongSectionIsSuggested) {
  TempDir dir("cfg");
  const auto msg = load_error(dir, "workspace: w\ninput:\n  phantom: {seed: 1}\nskeleton:\n  time_limit: 3\n");
  EXPECT_NE(msg.find("did you mean 'planner.time_limit'"), std::string::npos) << msg;
}

TEST(Config, WrongTypeAndOutOfRangeNameTheKey) {
  TempDir dir("cfg");
  auto msg = load_error(dir, "workspace: w\ninput:\n  phantom: {seed: 1}\nplanner:\n  time_limit: ten\n");
  EXPECT_NE(msg.find("planner.time_limit"), std::string::npos) << msg;
  EXPECT_NE(msg.find("expected a number"), std::string::npos) << msg;
  EXPECT_NE(msg.find("'ten'"), std::string::npos) << msg;
  msg = load_error(dir, "workspace: w\ninput:\n  phantom: {seed: 1}\nrobot:\n  tube_max_angle_deg: 120\n");
  EXPECT_NE(msg.find("robot.tube_max_angle_deg"), std::string::npos) << msg;
  EXPECT_NE(msg.find("[0, 90]"), std::string::npos) << msg;
  msg = load_error(dir, "workspace: w\ninput:\n  phantom: {seed: 1}\nplanner:\n  planner: sideways\n");
  EXPECT_NE(msg.find("one of backward|forward"), std::string::npos) << msg;
  msg = load_error(dir, "workspace: w\ninput:\n  phantom: {seed: 1}\ntargets:\n  points: [[1, 2]]\n");
  EXPECT_NE(msg.find("targets.points"), std::string::npos) << msg;
}

TEST(Config, ExactlyOneInputAndAWorkspace) {
  TempDir dir("cfg");
  auto msg = load_error(dir, "workspace: w\ninput:\n  phantom: {seed: 1}\n  ct: scan.nii.gz\n");
  EXPECT_NE(msg.find("exactly one of input.ct, input.masks and input.phantom"), std::string::npos) << msg;
  msg = load_error(dir, "workspace: w\n");
  EXPECT_NE(msg.find("give one of input.ct"), std::string::npos) << msg;
  msg = load_error(dir, "input:\n  phantom: {seed: 1}\n");
  EXPECT_NE(msg.find("'workspace' is required"), std::string::npos) << msg;
}

TEST(Config, SyntaxErrorsAndMissingFilesAreUsageErrors) {
  TempDir dir("cfg");
  const auto msg = load_error(dir, "workspace: [unclosed\n");
  EXPECT_NE(msg.find("YAML syntax error"), std::string::npos) << msg;
  try {
    pipeline::load_config(dir / "absent.yaml", {}, true);
    FAIL() << "no error";
  } catch (const Error& e) {
    EXPECT_EQ(e.code(), ExitCode::usage);
    EXPECT_NE(std::string(e.what()).find("absent.yaml"), std::string::npos);
  }
}

TEST(Config, FlagsOverrideTheFile) {
  TempDir dir("cfg");
  test::write_text(dir / "c.yaml",
                   "workspace: w\ninput:\n  phantom: {seed: 1}\nplanner:\n  time_limit: 2\n  seed: 3\n");
  const auto cfg =
      pipeline::load_config(dir / "c.yaml", {{"planner.time_limit", "7"}, {"planner.first_only", "true"}}, true);
  EXPECT_DOUBLE_EQ(cfg.config.planner.time_limit, 7);
  EXPECT_EQ(cfg.config.planner.seed, 3);
  EXPECT_TRUE(cfg.config.planner.first_only);
  const std::string msg =
      load_error(dir, "workspace: w\ninput:\n  phantom: {seed: 1}\n", {{"planner.time_limit", "-1"}});
  EXPECT_NE(msg.find("--time-limit"), std::string::npos) << msg;
  EXPECT_NE(msg.find("[0.001, 86400]"), std::string::npos) << msg;
}

TEST(Config, DefaultsComeFromTheSettingsStructs) {
  const auto* spec = pipeline::schema().find("robot.needle_min_radius_mm");
  ASSERT_NE(spec, nullptr);
  EXPECT_EQ(spec->default_value.get<double>(), RobotSettings{}.needle_min_radius_mm);
  EXPECT_EQ(pipeline::schema().find("planner.pr_bias")->default_value.get<double>(), 0.1);
  EXPECT_EQ(pipeline::schema().find("skeleton.thinning")->kind, config::Kind::choice);
}

namespace {
struct Inner {
  double step_mm = 2;
  bool refine = true;
};
struct Outer {
  Inner inner;
};
}  // namespace

// A library declares its section under its members' names; the pipeline mounts it under a prefix.
TEST(Config, ALibrarysSectionIsMountedAndItsKeysAreItsMembersNames) {
  config::Schema<Inner> lib;
  lib.add({.key = "step_mm", .help = "a step", .unit = "mm", .min = 0.5, .max = 5, .stages = {"plan"}},
          LUNGPLAN_SETTING(step_mm));
  try {
    lib.add({.key = "refine_on", .help = "drifted", .stages = {"plan"}}, LUNGPLAN_SETTING(refine));
    ADD_FAILURE() << "a key that is not its member's name was accepted";
  } catch (const Error& e) {
    EXPECT_EQ(e.code(), ExitCode::internal);
    EXPECT_NE(std::string(e.what()).find("'refine'"), std::string::npos) << e.what();
  }
  config::Schema<Outer> root;
  root.mount(
      "sec.inner", lib, [](Outer & o) -> auto& { return o.inner; });
  ASSERT_EQ(root.specs().size(), 1U);
  const config::Spec* spec = root.find("sec.inner.step_mm");
  ASSERT_NE(spec, nullptr);
  EXPECT_TRUE(root.is_section("sec"));
  EXPECT_EQ(spec->default_value.get<double>(), 2.0);
  Outer o;
  config::GivenKeys prov;
  root.apply_override(o, "sec.inner.step_mm", "4.5", prov);
  EXPECT_EQ(o.inner.step_mm, 4.5);
  EXPECT_EQ(root.get(o, "sec.inner.step_mm").get<double>(), 4.5);
  EXPECT_EQ(root.settings_for_stage(o, "plan").value("sec.inner.step_mm", 0.0), 4.5);
  EXPECT_THROW(root.apply_override(o, "sec.inner.step_mm", "9", prov), Error);  // the library's range holds
  // Every key of the run config, mounted or the pipeline's own, is one of these.
  EXPECT_NE(pipeline::schema().find("segmentation.lobes.fissure_threshold"), nullptr);
  EXPECT_NE(pipeline::schema().find("export.decimator"), nullptr);
}

// A library's rule between its keys comes with its section when mounted: the root's validate()
// runs it on the mounted member, naming the config; and the run config holds every section's.
TEST(Config, ALibrarysRulesAreMountedWithItsSection) {
  config::Schema<Inner> lib;
  lib.add({.key = "step_mm", .help = "a step", .unit = "mm", .min = 0.5, .max = 5}, LUNGPLAN_SETTING(step_mm));
  lib.rule([](const Inner& in, const std::string& where) {
    if (in.step_mm > 2 && in.refine) throw_usage(where + ": step_mm above 2 cannot refine");
  });
  config::Schema<Outer> root;
  root.mount(
      "sec.inner", lib, [](Outer & o) -> auto& { return o.inner; });
  ASSERT_EQ(root.rules().size(), 1U);
  Outer o;
  EXPECT_NO_THROW(root.validate(o, "config 'x.yaml'"));
  o.inner.step_mm = 3;
  try {
    root.validate(o, "config 'x.yaml'");
    ADD_FAILURE() << "the mounted rule did not run";
  } catch (const Error& e) {
    EXPECT_EQ(e.code(), ExitCode::usage);
    EXPECT_EQ(std::string(e.what()), "config 'x.yaml': step_mm above 2 cannot refine");
  }
  o.inner.refine = false;
  EXPECT_NO_THROW(root.validate(o, "config 'x.yaml'"));
  // The run config: the robot's, the segmentation's and the planner's rules, each registered by
  // its library.
  EXPECT_GE(pipeline::schema().rules().size(), 3U);
  pipeline::Config c;
  EXPECT_NO_THROW(pipeline::schema().validate(c, "defaults"));
  c.segmentation.vessels_min_scale_mm = 3;
  c.segmentation.vessels_max_scale_mm = 1;
  EXPECT_THROW(pipeline::schema().validate(c, "defaults"), Error);
  c = {};
  c.robot.bronchoscope_min_radius_mm = 0.1;
  EXPECT_THROW(pipeline::schema().validate(c, "defaults"), Error);
}

TEST(Config, StageSettingsListOnlyThatStagesParameters) {
  pipeline::Config c;
  const json plan = pipeline::schema().settings_for_stage(c, "plan");
  EXPECT_TRUE(plan.contains("planner.time_limit"));
  EXPECT_TRUE(plan.contains("robot.tube_max_length_mm"));
  EXPECT_FALSE(plan.contains("skeleton.thinning"));
  const json skel = pipeline::schema().settings_for_stage(c, "skeleton");
  EXPECT_TRUE(skel.contains("skeleton.thinning"));
  EXPECT_FALSE(skel.contains("planner.time_limit"));
}

TEST(Config, GeneratedReferenceInDocsIsCurrent) {
  // What `lungplan config-reference` prints: the run config's keys, then the cohort config's.
  const auto r = test::run_tool("lungplan", "config-reference");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const std::string run_keys = pipeline::schema().markdown_reference("lungplan configuration reference");
  EXPECT_EQ(r.out.compare(0, run_keys.size(), run_keys), 0) << "the run config's reference comes first";
  EXPECT_NE(r.out.find("`shard_size`"), std::string::npos) << "the cohort config's keys follow";
  const std::string committed = test::read_text(test::source_dir() / "docs/config-reference.md");
  EXPECT_EQ(committed, r.out) << "run: build/bin/lungplan config-reference --out docs/config-reference.md";
}

TEST(Config, RobotVariantsAreReadOverTheConfigsOwnRobot) {
  // A run config's `robots` (lungplan serve switches between them): each variant's keys over the
  // config's robot, the config's own robot unchanged by them.
  TempDir dir("cfg");
  test::write_text(dir / "c.yaml",
                   "workspace: w\ninput:\n  phantom: {seed: 1}\nrobot:\n  tube_max_length_mm: 40\n"
                   "robots:\n  thin: {bronchoscope_diameter_mm: 4, needle_max_length_mm: 150}\n  paper: {}\n");
  const auto cfg = pipeline::load_config(dir / "c.yaml", {}, true);
  ASSERT_EQ(cfg.robots.size(), 2u);
  EXPECT_EQ(cfg.robots[0].name, "thin");
  EXPECT_EQ(cfg.robots[0].robot.bronchoscope_diameter_mm, 4);
  EXPECT_EQ(cfg.robots[0].robot.needle_max_length_mm, 150);
  EXPECT_EQ(cfg.robots[0].robot.tube_max_length_mm, 40) << "the config's robot under the variant's keys";
  EXPECT_EQ(cfg.robots[1].robot.tube_max_length_mm, 40);
  EXPECT_EQ(cfg.config.robot.bronchoscope_diameter_mm, RobotSettings{}.bronchoscope_diameter_mm);
  EXPECT_EQ(cfg.config.robot.tube_max_length_mm, 40);
}

TEST(Config, BadRobotVariantsNameTheVariantAndTheKey) {
  TempDir dir("cfg");
  const std::string head = "workspace: w\ninput:\n  phantom: {seed: 1}\n";
  auto msg = load_error(dir, head + "robots:\n  thin: {needle_max_lenght_mm: 150}\n");
  EXPECT_NE(msg.find("robots.thin"), std::string::npos) << msg;
  EXPECT_NE(msg.find("did you mean 'robot.needle_max_length_mm'"), std::string::npos) << msg;
  msg = load_error(dir, head + "robots:\n  thin: {needle_max_length_mm: 0}\n");
  EXPECT_NE(msg.find("robots.thin"), std::string::npos) << msg;
  EXPECT_NE(msg.find("needle_max_length_mm"), std::string::npos) << msg;
  msg = load_error(dir, head + "robots:\n  ../up: {}\n");
  EXPECT_NE(msg.find("'../up' must be 1-64 letters"), std::string::npos) << msg;
  msg = load_error(dir, head + "robots:\n  default: {}\n");
  EXPECT_NE(msg.find("'default' names the config's own robot"), std::string::npos) << msg;
  msg = load_error(dir, head + "robots: [thin]\n");
  EXPECT_NE(msg.find("robots must map each variant's name"), std::string::npos) << msg;
}
