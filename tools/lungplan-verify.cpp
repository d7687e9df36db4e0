// lungplan-verify: re-checks plan files against a workspace's masks, independently of the planner.
#include <iostream>

#include "core/cli.hpp"
#include "core/io.hpp"
#include "planner/plan.hpp"
#include "planner/verify.hpp"
#include "pipeline/config.hpp"

using namespace lungplan;

int main(int argc, char** argv) {
  return cli::run_main("lungplan-verify", [&] {
    CLI::App app{"lungplan-verify: re-checks plans with its own 0.1 mm sampling against the masks (curvature, "
                 "lengths, piercing angle, tangency at the joints, needle clearance, tube free of vessels and leaving "
                 "the airway once, bronchoscope inside B).\nExit codes: 0 every plan valid, 1 a plan violates a "
                 "constraint, 2 usage error, 3 unreadable input."};
    cli::configure_app(app);
    std::string workspace;
    std::vector<std::string> plans;
    bool quiet = false;
    cli::Overrides overrides;
    app.add_option("--workspace", workspace, "Workspace holding segmentation/ and reach/")->required()->type_name("DIR");
    app.add_option("plans", plans, "Plan files (default: every plan in WORKSPACE/plans)")->type_name("PLAN.json");
    app.add_flag("-q,--quiet", quiet, "Only the summary");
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
    const std::filesystem::path ws(workspace);
    if (plans.empty() && std::filesystem::is_directory(ws / "plans"))
      for (const auto& e : std::filesystem::directory_iterator(ws / "plans"))
        if (e.path().extension() == ".json" && e.path().filename() != "manifest.json") plans.push_back(e.path().string());
    std::sort(plans.begin(), plans.end());
    if (plans.empty()) throw_usage("no plan files given and none in " + (ws / "plans").string());
    const Mask lungs = io::read_mask(ws / "segmentation/lungs.nii.gz");
    const Mask airways = io::read_mask_on_grid(ws / "segmentation/airways.nii.gz", lungs.grid);
    const Mask vessels = io::read_mask_on_grid(ws / "segmentation/vessels.nii.gz", lungs.grid);
    const Mask obstacles = io::read_mask_on_grid(ws / "segmentation/obstacles.nii.gz", lungs.grid);
    const auto reach = skeleton::Reach::read(ws / "reach/reach.json");
    int bad = 0, checked = 0, skipped = 0;
    for (const auto& file : plans) {
      const json j = read_json_file(file);
      if (j.value("status", "") != "found") {
        ++skipped;
        continue;
      }
      const planner::Plan plan = planner::Plan::from_json(j, file);
      RobotSettings robot = cfg.config.robot;
      if (j.contains("robot")) {
        const auto& r = j["robot"];
        robot.bronchoscope_diameter_mm = r.value("bronchoscope_diameter_mm", robot.bronchoscope_diameter_mm);
        robot.tube_diameter_mm = r.value("tube_diameter_mm", robot.tube_diameter_mm);
        robot.tube_max_length_mm = r.value("tube_max_length_mm", robot.tube_max_length_mm);
        robot.tube_max_angle_deg = r.value("tube_max_angle_deg", robot.tube_max_angle_deg);
        robot.needle_diameter_mm = r.value("needle_diameter_mm", robot.needle_diameter_mm);
        robot.needle_max_length_mm = r.value("needle_max_length_mm", robot.needle_max_length_mm);
        robot.needle_min_radius_mm = r.value("needle_min_radius_mm", robot.needle_min_radius_mm);
      }
      const auto v = planner::verify(plan, {&lungs, &airways, &vessels, &obstacles, &reach, robot,
                                            cfg.config.planner.tube_region, cfg.config.planner.airway_wall_mm});
      ++checked;
      if (!v.ok) ++bad;
      if (!quiet || !v.ok) {
        std::cout << file << ": " << (v.ok ? "valid" : "INVALID") << "\n";
        for (const auto& m : v.violations) std::cout << "  " << m << "\n";
      }
    }
    std::cout << checked << " plan(s) checked, " << bad << " invalid, " << skipped << " without a plan\n";
    return bad ? int(ExitCode::internal) : 0;
  });
}
