// lungplan-phantom: writes a synthetic chest CT (int16 NIfTI, HU) with its ground truth.
#include <iostream>

#include "core/cli.hpp"
#include "core/parallel.hpp"
#include "core/progress.hpp"
#include "phantom/phantom.hpp"
#include "pipeline/config.hpp"

using namespace lungplan;

int main(int argc, char** argv) {
  return cli::run_main("lungplan-phantom", [&] {
    CLI::App app{"lungplan-phantom: a synthetic chest CT in HU with its ground truth (labels, lobes, airway and "
                 "vessel trees, nodule targets).\nExit codes: 0 success, 2 usage error."};
    cli::configure_app(app);
    std::string out;
    std::string config;
    cli::Overrides overrides;
    app.add_option("--out", out, "Folder to write (ct.nii.gz, targets.csv, truth/)")->required()->type_name("DIR");
    app.add_option("--config", config, "Take input.phantom settings from this config")->type_name("CONFIG");
    cli::add_parameter_flags(app, pipeline::schema(), {"phantom"}, overrides);
    cli::parse(app, argc, argv);
    const auto cfg = pipeline::load_config(config.empty() ? std::nullopt : std::optional<std::filesystem::path>(config),
                                           overrides, false);
    Progress::set_stage("phantom");
    const auto anatomy = [&] {
      Progress step("anatomy");
      return phantom::build_anatomy(cfg.config.input.phantom);
    }();
    const auto rendered = phantom::render(anatomy);
    {
      Progress step("writing");
      phantom::write_phantom(out, anatomy, rendered);
    }
    std::cerr << "lungplan-phantom: " << anatomy.grid.describe() << "; " << anatomy.stats.airway_branches
              << " airway branches in " << anatomy.stats.airway_generations << " generations, "
              << anatomy.nodules.size() << " nodules; wrote " << out << "\n";
    return 0;
  });
}
