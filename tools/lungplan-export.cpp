// lungplan-export: masks and plans -> OBJ / STL / PLY / glTF meshes, Slicer markups, review images.
#include <iostream>

#include "core/cli.hpp"
#include "core/progress.hpp"
#include "export/scene.hpp"
#include "pipeline/config.hpp"
#include "pipeline/driver.hpp"

using namespace lungplan;

int main(int argc, char** argv) {
  return cli::run_main("lungplan-export", [&] {
    CLI::App app{"lungplan-export: surfaces of the airways, vessels, lungs (lobes) and nodules, tubes along each plan's "
                 "stages, 3D Slicer markups and review images, from a workspace. Meshes are in LPS millimetres (Slicer "
                 "loads them aligned with the CT).\nExit codes: 0 success, 2 usage or config error, 3 unusable input "
                 "(an empty mask, a plan of another format)."};
    cli::configure_app(app);
    std::string config, ct;
    cli::Overrides overrides;
    app.add_option("--config", config, "Run configuration (YAML)")->type_name("CONFIG");
    app.add_option("--review-ct", ct, "CT to draw the review images on (default: the workspace's own)")->type_name("PATH");
    cli::add_parameter_flags(app, pipeline::schema(), {"export"}, overrides);
    cli::parse(app, argc, argv);
    auto cfg = pipeline::load_config(config.empty() ? std::nullopt : std::optional<std::filesystem::path>(config), overrides, false);
    if (cfg.mode != pipeline::InputMode::none) {
      pipeline::run_stage(cfg, "export");
      return 0;
    }
    // A workspace alone (or another folder in the same layout): no manifest, just the files.
    Progress::set_stage("export");
    const std::filesystem::path review_ct(ct);
    const auto r = exporter::export_workspace(Workspace(cfg.config.workspace), ct.empty() ? nullptr : &review_ct, cfg.config.exporting,
                                              cfg.config.robot);
    std::cerr << "lungplan-export: " << r.files.size() << " files in " << cfg.config.workspace << "/meshes\n";
    return 0;
  });
}
