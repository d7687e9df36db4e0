// lungplan-plan: targets -> three-stage plans on a workspace that `lungplan run` prepared.
#include <iostream>

#include "core/artifacts.hpp"
#include "core/cli.hpp"
#include "core/progress.hpp"
#include "pipeline/config.hpp"
#include "pipeline/driver.hpp"

using namespace lungplan;

// Long because it is the tool's command line (its options with their help, the flags that set
// config keys), then one stage run.
int main(int argc, char** argv) {
  return cli::run_main("lungplan-plan", [&] {
    CLI::App app{
        "lungplan-plan: plans the bronchoscope, piercing tube and steerable needle to each target, backward "
        "from the target (or forward, the baseline), on a workspace prepared by `lungplan run`; or, with "
        "--needle-only --start-pose FILE, the needle alone from that pose.\n"
        "Writes WORKSPACE/plans/<id>.json and plans/summary.csv (or, with --out DIR, DIR/<id>.json, DIR/summary.csv "
        "and DIR/manifest.json, reading the workspace only: several runs may share one workspace this way).\n"
        "Exit codes: 0 plans found, 2 usage or config error, 3 a target that cannot be planned for (outside "
        "the volume or the lungs, in a vessel; with --needle-only also beyond the needle's length) or a start pose "
        "that cannot be planned from (not a rigid transform, outside the lungs, in a vessel), 4 no plan found in "
        "the time (with --needle-only also: outside the needle's reachable set)."};
    cli::configure_app(app);
    std::string config, target, out;
    bool needle_alone = false;
    cli::Overrides overrides;
    app.add_option("--config", config, "Run configuration (YAML)")->type_name("CONFIG");
    app.add_option("--target", target, "One target X,Y,Z (in --frame)")->type_name("X,Y,Z");
    app.add_flag("--needle-only", needle_alone,
                 "Plan the needle alone from --start-pose FILE (planner.planner needle_only; docs/planner.md)");
    app.add_option("--out", out,
                   "Write the plans, summary.csv and the manifest to this folder instead of WORKSPACE/plans/, and "
                   "only read the workspace (a shard of a cohort: docs/cohort.md)")
        ->type_name("DIR");
    cli::add_parameter_flags(app, pipeline::schema(), {"plan"}, overrides);
    cli::parse(app, argc, argv);
    if (needle_alone) {  // the flag for the config key's value
      if (overrides.count("planner.planner") && overrides["planner.planner"] != "needle_only")
        throw_usage("give --needle-only or --planner, not both");
      overrides["planner.planner"] = "needle_only";
    }
    if (!target.empty()) {
      if (overrides.count("targets.file")) throw_usage("give --target or --targets, not both");
      overrides["targets.points"] = "[[" + target + "]]";
    }
    auto cfg = pipeline::load_config(config.empty() ? std::nullopt : std::optional<std::filesystem::path>(config),
                                     overrides, false);
    const Workspace ws(cfg.config.workspace);
    namespace a = artifacts;
    pipeline::StageIo io;
    if (cfg.mode == pipeline::InputMode::none) {
      // A workspace alone: plan on what is there, whether or not a pipeline run made it.
      if (!std::filesystem::exists(ws(a::reach)))
        throw_usage("workspace '" + cfg.config.workspace + "' has no " + a::reach.rel() +
                    "; run 'lungplan run' on it first");
      cfg.mode = pipeline::InputMode::masks;  // the upstream stages are only read
      io.upstream_unchecked = true;
    }
    if (!cfg.config.targets.file && cfg.config.targets.points.empty() &&
        !std::filesystem::exists(ws(a::phantom_targets)) && !std::filesystem::exists(ws(a::segmentation_targets)))
      throw_usage("give --target X,Y,Z or --targets FILE.csv");
    if (!out.empty()) {
      if (!std::filesystem::exists(ws(a::reach)))
        throw_usage("workspace '" + cfg.config.workspace + "' has no " + a::reach.rel() +
                    "; run 'lungplan run' on it before planning into --out");
      io.alone_out = std::filesystem::absolute(out).lexically_normal();
      // A stage clears its folders when it reruns: shards kept in one would be lost.
      for (const auto& def : pipeline::stages())
        for (const auto folder : def.folders) {
          const auto f = std::filesystem::absolute(ws.folder(folder)).lexically_normal();
          const auto rel = io.alone_out->lexically_relative(f);
          if (!rel.empty() && *rel.begin() != "..")
            throw_usage("--out '" + out + "' lies in the workspace folder '" + f.string() + "', which stage '" +
                        def.name + "' clears when it reruns; give a folder outside the stages' folders");
        }
    }
    const ExitCode code = pipeline::run_stage(cfg, "plan", io);
    const auto m = pipeline::read_manifest(io.alone_out ? *io.alone_out : ws.folder(a::plans_dir));
    std::cerr << "lungplan-plan: " << (m ? m->report.value("targets_found", 0) : 0) << " of "
              << (m ? m->report.value("targets", 0) : 0) << " target(s) planned";
    if (m)
      for (const auto& miss : m->report["misses"])
        std::cerr << "\n  " << miss["id"].get<std::string>() << ": " << miss["status"].get<std::string>() << ", "
                  << miss["reason"].get<std::string>();
    std::cerr << "\n";
    return int(code);
  });
}
