// lungplan-verify: re-checks plan files against a workspace's masks, independently of the planner.
#include <iostream>

#include "core/artifacts.hpp"
#include "core/cli.hpp"
#include "core/io.hpp"
#include "pipeline/config.hpp"
#include "pipeline/driver.hpp"
#include "pipeline/workspace.hpp"
#include "planner/plan.hpp"
#include "planner/verify.hpp"
#include "segmentation/segment.hpp"

using namespace lungplan;

namespace {

// The robot every plan is held to: the one the workspace's plan stage ran with (its manifest),
// with any robot flag given here on top; never the numbers a plan file states of itself.
// (Without a plan stage, the reach stage's robot numbers, as far as it has them.)
RobotSettings workspace_robot(const Workspace& ws, const pipeline::LoadedConfig& cfg) {
  namespace a = artifacts;
  pipeline::Config from_ws = cfg.config;
  config::GivenKeys given;
  for (const auto folder : {a::reach_dir, a::plans_dir})
    if (const auto m = pipeline::read_manifest(ws.folder(folder)))
      for (const auto& [key, value] : m->settings.items())
        if (key.rfind("robot.", 0) == 0 && !cfg.given.keys.count(key) && value.is_number())
          pipeline::schema().apply_override(from_ws, key, value.dump(), given);
  return from_ws.robot;
}

// The CT the plans are checked in, and the scan's soft-tissue threshold over the workspace's own
// masks (as the planner measured it, so that the two agree): `given`, or the one the workspace was
// made from; nullopt when it was made from masks alone.
struct PlansCt {
  std::string file;
  std::shared_ptr<const CtVolume> ct;
  TissueStats tissue;
};
std::optional<PlansCt> plans_ct(const Workspace& ws, const std::string& given) {
  namespace a = artifacts;
  std::optional<pipeline::CtSource> src;
  if (!given.empty()) {
    std::error_code ec;
    if (!std::filesystem::exists(given, ec)) throw_usage("--ct '" + given + "': no such file or folder");
    src = pipeline::CtSource{given, {}, std::filesystem::is_directory(given, ec)};
  } else {
    src = pipeline::recorded_ct(ws);
  }
  if (!src) return std::nullopt;
  PlansCt out;
  out.file = src->path.string();
  out.ct = with_context("reading the CT '" + out.file + "'",
                        [&] { return std::make_shared<const CtVolume>(io::read_ct(src->path, nullptr, src->dicom)); });
  const Mask lungs = io::read_mask(ws(a::lungs));
  const Mask vessels = io::read_mask_on_grid(ws(a::vessels), lungs.grid);
  const Mask obstacles = io::read_mask_on_grid(ws(a::obstacles), lungs.grid);
  out.tissue = planner::tissue_stats_on(*out.ct, lungs, obstacles, vessels);
  return out;
}

// What is wrong with one plan file: a robot other than the workspace's, a plan the independent
// checker refuses, stages in a file without a plan, or no plan file at all. `has_plan` is cleared
// for a file whose status is not found.
std::vector<std::string> check_file(const std::string& file, const json& robot_json, const planner::VerifyInputs& in,
                                    bool& has_plan, std::string& margin, json& measures) {
  std::vector<std::string> violations;
  planner::Verdict v;
  try {
    const json j = read_json_file(file);
    const planner::Plan plan = planner::Plan::from_json(j, file);
    // What the plan claims of the robot must be the workspace's robot.
    for (const auto& [key, value] : robot_json.items()) {
      const json claimed = j.contains("robot") && j["robot"].is_object() ? j["robot"].value(key, json()) : json();
      if (!claimed.is_number() || std::abs(claimed.get<double>() - value.get<double>()) > 1e-9)
        violations.push_back("the plan states robot." + key + " = " + (claimed.is_null() ? "nothing" : claimed.dump()) +
                             ", but the workspace's robot has " + value.dump());
    }
    if (plan.found()) {
      v = planner::verify(plan, in);
      // The robustness margin: each error's claim against its witnesses.
      const planner::MarginVerdict mv = planner::verify_margin(plan, in);
      if (mv.claimed) margin = mv.summary();
      violations.insert(violations.end(), mv.violations.begin(), mv.violations.end());
    } else {
      has_plan = false;
      if (j.contains("stages"))
        violations.push_back("status '" + std::string(to_string(plan.status)) + "' but the file holds stages");
    }
  } catch (const Error& e) {
    if (e.code() != ExitCode::input) throw;
    violations.push_back(std::string("not a plan file: ") + e.what());
  }
  violations.insert(violations.end(), v.violations.begin(), v.violations.end());
  measures = v.measures;
  return violations;
}

}  // namespace

// Long because it is the tool's command line (its options with their help), then the loop over
// the plan files and their report.
int main(int argc, char** argv) {
  return cli::run_main("lungplan-verify", [&] {
    CLI::App app{
        "lungplan-verify: re-checks plans with its own 0.1 mm sampling against the masks (curvature, "
        "lengths, piercing angle, tangency at the joints, needle clearance, tube free of vessels and leaving "
        "the airway once, under the lobe rule inside the target's lobe, bronchoscope inside B), against the "
        "workspace's robot, whatever the plan file states; every file is checked, whatever its status. A "
        "robustness margin is checked against its witnesses (the needle from each moved start) and refused when it "
        "claims more than they support; a margin without witnesses is reported as unverified.\n"
        "Exit codes: 0 every plan valid, 2 usage error, 3 a plan file that violates a constraint, is not a "
        "plan, or unreadable input."};
    cli::configure_app(app);
    std::string workspace;
    std::vector<std::string> plans;
    bool quiet = false;
    cli::Overrides overrides;
    app.add_option("--workspace", workspace, "Workspace holding segmentation/ and reach/")
        ->required()
        ->type_name("DIR");
    app.add_option("plans", plans, "Plan files (default: every plan in WORKSPACE/plans)")->type_name("PLAN.json");
    app.add_flag("-q,--quiet", quiet, "Only the summary");
    std::string truth, json_out;
    app.add_option("--truth", truth,
                   "Check the plans against these masks instead of the workspace's (the Med-MPD layout: "
                   "bronchialTree, pleuralBoundary, vessels, fissures, nodule, lobes .nii.gz), with the same rules; "
                   "the bronchoscope's B is the workspace's. Also measures how deep each needle runs inside "
                   "each kind of obstacle")
        ->type_name("DIR");
    app.add_option("--json", json_out, "Also write every file's verdict (violations, measures) to this JSON file")
        ->type_name("FILE");
    std::string ct_file;
    bool no_ct = false;
    app.add_option("--ct", ct_file,
                   "Check the plans in this CT (default: the one the workspace was made from, when it was made from "
                   "one): soft tissue on a needle's or a tube's path refuses the plan, whatever the masks say")
        ->type_name("PATH");
    app.add_flag("--no-ct-check", no_ct, "Check the plans against the masks alone");
    // The tube rule every plan must meet, whatever the plan says of itself (the stricter of the
    // two is enforced).
    app.add_option_function<std::string>(
           "--tube-region", [&](const std::string& v) { overrides["planner.tube_region"] = v; },
           "Tube rule to enforce at least: lobe (inside the target's region beyond the airway wall, clear of "
           "fissures) or vessels (clear of large vessels only); a plan made under lobe is checked under lobe "
           "(planner.tube_region; choice, default lobe)")
        ->type_name("VALUE");
    app.add_option_function<std::string>(
           "--airway-wall", [&](const std::string& v) { overrides["planner.airway_wall_mm"] = v; },
           "The airway wall's thickness under lobe (planner.airway_wall_mm; real, mm, default 1.5)")
        ->type_name("VALUE");
    cli::add_parameter_flags(app, pipeline::schema(), {"reach"}, overrides);
    cli::parse(app, argc, argv);
    const auto cfg = pipeline::load_config(std::nullopt, overrides, false);
    namespace a = artifacts;
    const Workspace ws{std::filesystem::path(workspace)};
    if (plans.empty())
      for (const auto& f : ws.plan_files()) plans.push_back(f.string());
    std::sort(plans.begin(), plans.end());
    if (plans.empty()) throw_usage("no plan files given and none in " + ws.folder(a::plans_dir).string());
    segmentation::CheckMasks masks;
    if (!truth.empty()) {
      masks = segmentation::read_truth(truth, cfg.config.segmentation);
    } else {
      masks.lungs = io::read_mask(ws(a::lungs));
      masks.airways = io::read_mask_on_grid(ws(a::airways), masks.lungs.grid);
      masks.vessels = io::read_mask_on_grid(ws(a::vessels), masks.lungs.grid);
      masks.obstacles = io::read_mask_on_grid(ws(a::obstacles), masks.lungs.grid);
    }
    const Mask &lungs = masks.lungs, &airways = masks.airways, &vessels = masks.vessels, &obstacles = masks.obstacles;
    const auto reach = skeleton::Reach::read(ws(a::reach));
    const auto ct = no_ct ? std::nullopt : plans_ct(ws, ct_file);
    const RobotSettings robot = workspace_robot(ws, cfg);
    const json robot_json = planner::Plan::robot_json(robot);
    int bad = 0, checked = 0, without = 0;
    json report = {{"workspace", workspace}, {"truth", truth}, {"plans", json::array()}};
    planner::VerifyInputs in{&lungs,
                             &airways,
                             &vessels,
                             &obstacles,
                             &reach,
                             robot,
                             cfg.config.planner.tube_region,
                             cfg.config.planner.airway_wall_mm,
                             !truth.empty()};
    std::optional<planner::CtCheckInputs> ct_in;
    std::shared_ptr<const planner::CtBlocks> blocks;
    if (ct) {
      ct_in = planner::CtCheckInputs{ct->ct.get(),
                                     ct->tissue,
                                     &airways,
                                     &lungs,
                                     cfg.config.planner.airway_wall_mm,
                                     0.5 * robot.needle_diameter_mm,
                                     0.5 * robot.tube_diameter_mm};
      // The CT sampled as the planner sampled it: at its clearance margin beyond the contact
      // distance (the plan stage's setting), so that what it kept the verifier keeps.
      if (const auto m = pipeline::read_manifest(ws.folder(a::plans_dir)))
        ct_in->margin_mm = m->settings.value("planner.clearance_margin_mm", 0.0);
      blocks = planner::CtBlocks::build(*ct->ct);  // the block bounds: check_ct reads no distances
      ct_in->blocks = blocks.get();
      in.ct = &*ct_in;
      report["ct"] = {{"file", ct->file}, {"tissue", ct->tissue.to_json()}};
      if (!quiet)
        std::cout << "checking in the CT " << ct->file << " too (soft tissue above "
                  << message_number(ct->tissue.threshold_hu) << " HU)\n";
    }
    for (const auto& file : plans) {
      bool has_plan = true;
      std::string margin;
      json measures = json::object();
      const std::vector<std::string> violations = check_file(file, robot_json, in, has_plan, margin, measures);
      report["plans"].push_back(
          {{"file", file}, {"plan", has_plan}, {"violations", violations}, {"measures", measures}, {"margin", margin}});
      if (!has_plan) ++without;
      const bool ok = violations.empty();
      ++checked;
      if (!ok) ++bad;
      if (!quiet || !ok) {
        std::cout << file << ": " << (ok ? "valid" : "INVALID") << "\n";
        if (!margin.empty()) std::cout << "  margin verified: " << margin << "\n";
        for (const auto& m : violations) std::cout << "  " << m << "\n";
      }
    }
    std::cout << checked << " plan file(s) checked, " << bad << " invalid, " << without << " without a plan"
              << (truth.empty() ? "" : " (against the masks in " + truth + ")") << "\n";
    if (!json_out.empty()) write_json_atomic(json_out, report);
    return bad ? int(ExitCode::input) : 0;
  });
}
