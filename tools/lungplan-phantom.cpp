// lungplan-phantom: writes a synthetic chest CT (int16 NIfTI, HU) with its ground truth, or a CT
// rendered from a real lung's expert masks (--from-masks) with the same truth layout.
#include <iostream>

#include "core/cli.hpp"
#include "core/parallel.hpp"
#include "core/progress.hpp"
#include "phantom/from_masks.hpp"
#include "phantom/phantom.hpp"
#include "pipeline/config.hpp"
#include "pipeline/driver.hpp"

using namespace lungplan;

int main(int argc, char** argv) {
  return cli::run_main("lungplan-phantom", [&] {
    CLI::App app{
        "lungplan-phantom: a synthetic chest CT in HU with its ground truth (labels, lobes, airway and "
        "vessel trees, nodule targets); or, with --from-masks, a CT rendered from expert masks in the Med-MPD "
        "layout with the same truth, for lungplan-eval.\nExit codes: 0 success, 2 usage error, 3 unreadable or "
        "unusable input."};
    cli::configure_app(app);
    std::string out;
    std::string config;
    std::string masks;
    cli::Overrides overrides;
    app.add_option("--out", out, "Folder to write (ct.nii.gz, targets.csv, truth/)")->required()->type_name("DIR");
    app.add_option("--config", config, "Take input.phantom settings from this config")->type_name("CONFIG");
    app.add_option("--from-masks", masks,
                   "Render the CT from the masks in this folder (bronchialTree, pleuralBoundary, fissures, vessels "
                   "and, when present, nodule .nii.gz); uses the seed, noise and blur settings")
        ->type_name("DIR");
    cli::add_parameter_flags(app, pipeline::schema(), {"phantom"}, overrides);
    cli::parse(app, argc, argv);
    const auto cfg = pipeline::load_config(config.empty() ? std::nullopt : std::optional<std::filesystem::path>(config),
                                           overrides, false);
    ExitCode code = ExitCode::ok;
    if (!masks.empty()) {
      const auto phantom = phantom::render_from_masks(masks, cfg.config.input.phantom);
      phantom::write_masks_phantom(out, phantom);
    } else {
      pipeline::StageIo io;
      io.alone_out = out;
      code = pipeline::run_stage(cfg, "phantom", io);
    }
    std::cerr << "lungplan-phantom: wrote " << out << "\n";
    return int(code);
  });
}
