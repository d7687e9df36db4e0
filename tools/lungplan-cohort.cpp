// lungplan-cohort: the steps of a cohort's workflow that are lungplan's own (workflow/Snakefile
// calls them; docs/cohort.md). `targets` writes one scan's targets in shards, `atlas` merges a
// scan's planned shards for one robot into its results, atlas label map and PNGs.
#include <iostream>

#include "cohort/atlas.hpp"
#include "core/cli.hpp"
#include "core/error.hpp"
#include "pipeline/config.hpp"

using namespace lungplan;

namespace {

pipeline::LoadedConfig run_config(const std::string& path) {
  return pipeline::load_config(std::filesystem::path(path), {}, true);
}

}  // namespace

// Long because it is the tool's command line: its subcommands and their options with their help.
int main(int argc, char** argv) {
  return cli::run_main("lungplan-cohort", [&] {
    CLI::App app{
        "lungplan-cohort: the cohort workflow's own steps (workflow/Snakefile runs them; docs/cohort.md).\n"
        "Exit codes: 0 success, 2 usage error, 3 unusable input (no target clear of obstacles, a shard missing)."};
    cli::configure_app(app);
    app.require_subcommand(1);
    std::string config, out, kind = "atlas", file, frame = "LPS";
    cohort::TargetRequest req;
    auto* targets = app.add_subcommand("targets", "Write one scan's targets (targets.csv, shards/NNNN.csv)");
    targets->add_option("--config", config, "The scan's run config (a workspace segmented by 'lungplan run')")
        ->required()
        ->type_name("CONFIG");
    targets->add_option("--out", out, "Folder to write (replaced as a whole)")->required()->type_name("DIR");
    targets->add_option("--kind", kind, "atlas, file or nodules")->check(CLI::IsMember({"atlas", "file", "nodules"}));
    targets->add_option("--spacing", req.spacing_mm, "Atlas lattice spacing (mm)")->check(CLI::Range(2.0, 50.0));
    targets->add_option("--clearance", req.clearance_mm, "Atlas: the needle's radius (mm)")
        ->check(CLI::Range(0.0, 5.0));
    targets->add_option("--file", file, "Kind file: the CSV")->type_name("CSV");
    targets->add_option("--frame", frame, "Kind file: LPS or RAS")->check(CLI::IsMember({"LPS", "RAS"}));
    targets->add_option("--shard-size", req.shard_size, "Targets per shard")->check(CLI::Range(1, 100000));

    cohort::AtlasRequest atlas_req;
    auto* atlas = app.add_subcommand("atlas", "Merge one scan's planned shards for one robot into its atlas");
    atlas->add_option("--config", config, "The scan's run config for this robot")->required()->type_name("CONFIG");
    atlas->add_option("--targets", atlas_req.targets_dir, "What 'targets' wrote")->required()->type_name("DIR");
    atlas->add_option("--shards", atlas_req.shards_dir, "The folder of planned shards")->required()->type_name("DIR");
    atlas->add_option("--out", atlas_req.out, "Folder for results.csv, atlas.nii.gz, atlas.json, PNGs")
        ->required()
        ->type_name("DIR");
    atlas->add_option("--scan", atlas_req.scan, "Scan id")->required();
    atlas->add_option("--robot", atlas_req.robot, "Robot variant")->required();
    cli::parse(app, argc, argv);

    const auto cfg = run_config(config);
    const Workspace ws(cfg.config.workspace);
    if (targets->parsed()) {
      req.kind = kind == "atlas"  ? cohort::TargetKind::atlas
                 : kind == "file" ? cohort::TargetKind::file
                                  : cohort::TargetKind::nodules;
      if (req.kind == cohort::TargetKind::file && file.empty()) throw_usage("--kind file needs --file CSV");
      req.file = file;
      req.frame = frame == "RAS" ? Frame::RAS : Frame::LPS;
      const auto list = cohort::request_targets(ws, req);
      const Provenance p{"cohort-targets",
                         "",
                         {{"kind", kind},
                          {"spacing_mm", req.spacing_mm},
                          {"clearance_mm", req.clearance_mm},
                          {"shard_size", req.shard_size}}};
      cohort::write_targets(out, list, req, ws, p);
      std::cerr << "lungplan-cohort: " << list.size() << " target(s) in "
                << (list.size() + req.shard_size - 1) / req.shard_size << " shard(s) in " << out << "\n";
      return 0;
    }
    const Provenance p{"cohort-atlas", "", {{"scan", atlas_req.scan}, {"robot", atlas_req.robot}}};
    const json j = cohort::write_atlas(ws, atlas_req, p);
    for (const auto& [name, r] : j["per_region"].items())
      std::cerr << "lungplan-cohort: " << atlas_req.scan << " " << atlas_req.robot << " " << name << ": "
                << r.value("reached", 0) << " of " << r["targets"].get<int>() << " reached\n";
    return 0;
  });
}
