// lungplan-phantom: writes a synthetic chest CT (int16 NIfTI, HU) with its ground truth.
#include <iostream>

#include "core/cli.hpp"
#include "core/parallel.hpp"
#include "core/progress.hpp"
#include "phantom/phantom.hpp"
#include "pipeline/config.hpp"
#include "pipeline/driver.hpp"

using namespace lungplan;

int main(int argc, char** argv) {
  return cli::run_main("lungplan-phantom", [&] {
    CLI::App app{
        "lungplan-phantom: a synthetic chest CT in HU with its ground truth (labels, lobes, airway and "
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
    pipeline::StageIo io;
    io.alone_out = out;
    const ExitCode code = pipeline::run_stage(cfg, "phantom", io);
    std::cerr << "lungplan-phantom: wrote " << out << "\n";
    return int(code);
  });
}
