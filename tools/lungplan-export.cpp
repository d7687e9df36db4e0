// lungplan-export: masks and plans -> OBJ / STL / PLY / glTF meshes, Slicer markups, review images.
#include <iostream>

#include "core/artifacts.hpp"
#include "core/cli.hpp"
#include "core/progress.hpp"
#include "export/igtl.hpp"
#include "export/scene.hpp"
#include "pipeline/config.hpp"
#include "pipeline/driver.hpp"

using namespace lungplan;

int main(int argc, char** argv) {
  return cli::run_main("lungplan-export", [&] {
    CLI::App app{
        "lungplan-export: surfaces of the airways, vessels, lungs (lobes) and nodules, tubes along each plan's "
        "stages, 3D Slicer markups and review images, from a workspace. Meshes are in LPS millimetres (Slicer "
        "loads them aligned with the CT).\nExit codes: 0 success, 2 usage or config error, 3 unusable input "
        "(an empty mask, a plan of another format); 1 also when the OpenIGTLink server cannot be reached."};
    cli::configure_app(app);
    std::string config, ct;
    cli::Overrides overrides;
    app.add_option("--config", config, "Run configuration (YAML)")->type_name("CONFIG");
    app.add_option("--review-ct", ct, "CT to draw the review images on (default: the workspace's own)")
        ->type_name("PATH");
    std::string igtl;
    app.add_option("--igtl", igtl,
                   "Also send the plans to this OpenIGTLink server (3D Slicer's OpenIGTLinkIF, a robot controller): "
                   "targets, trajectories, the stages as POLYDATA and the needle's poses, in RAS (docs/export.md)")
        ->type_name("HOST:PORT");
    cli::add_parameter_flags(app, pipeline::schema(), {"export"}, overrides);
    cli::parse(app, argc, argv);
    const auto to = igtl.empty() ? std::nullopt : std::optional(igtlink::parse_endpoint(igtl, "--igtl"));
    auto cfg = pipeline::load_config(config.empty() ? std::nullopt : std::optional<std::filesystem::path>(config),
                                     overrides, false);
    pipeline::StageIo io;
    if (!ct.empty()) io.given[artifacts::ct.rel()] = ct;
    if (cfg.mode == pipeline::InputMode::none) {
      // A workspace alone (or another folder in the same layout): its artifacts are read as they are.
      cfg.mode = pipeline::InputMode::masks;
      io.upstream_unchecked = true;
    }
    const ExitCode code = pipeline::run_stage(cfg, "export", io);
    if (code != ExitCode::ok || !to) return int(code);
    const igtlink::Catalogue catalogue{Workspace(cfg.workspace())};
    const auto sent = igtlink::send(catalogue, *to);
    std::cerr << "lungplan-export: sent " << sent.size() << " OpenIGTLink messages of " << catalogue.plans()
              << " plans to " << to->text() << " (RAS)\n";
    return 0;
  });
}
