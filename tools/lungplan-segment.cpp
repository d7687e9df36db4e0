// lungplan-segment: a CT (or existing masks) -> lungs, airways, large vessels, risk map.
#include <iostream>

#include "core/cli.hpp"
#include "core/dicom.hpp"
#include "core/io.hpp"
#include "core/progress.hpp"
#include "pipeline/config.hpp"
#include "pipeline/driver.hpp"
#include "segmentation/segment.hpp"

using namespace lungplan;

int main(int argc, char** argv) {
  return cli::run_main("lungplan-segment", [&] {
    CLI::App app{
        "lungplan-segment: lungs (lobes where known), airway lumen, large vessels and a small-vessel risk map "
        "from a chest CT, or the same from existing masks.\n"
        "With --config or --workspace it runs the workspace's segmentation stage; with --out it writes to a "
        "folder of its own.\nExit codes: 0 success, 2 usage or config error, 3 unusable input (not a CT, no "
        "trachea, a seed outside the body)."};
    cli::configure_app(app);
    std::string config, out;
    cli::Overrides overrides;
    app.add_option("--config", config, "Run configuration (YAML)")->type_name("CONFIG");
    app.add_option("--out", out, "Write the results here instead of a workspace")->type_name("DIR");
    bool list_series = false;
    app.add_flag("--list-series", list_series,
                 "Only list the series of the DICOM folder given by --ct (or the config) and the one that would be "
                 "read, and why; exit 3 when none can be");
    cli::add_parameter_flags(app, pipeline::schema(), {"segmentation"}, overrides);
    cli::parse(app, argc, argv);
    const auto cfg = pipeline::load_config(config.empty() ? std::nullopt : std::optional<std::filesystem::path>(config),
                                           overrides, false);
    if (list_series) {
      if (cfg.mode != pipeline::InputMode::ct || !std::filesystem::is_directory(*cfg.config.input.ct))
        throw_usage("--list-series needs --ct (or input.ct) naming a DICOM folder");
      const auto folder = io::scan_dicom_folder(*cfg.config.input.ct);
      std::cout << folder.table();
      for (const auto& s : folder.skipped) std::cout << "  skipped " << s << "\n";
      const auto choice = io::choose_series(folder, cfg.config.input.series, cfg.config.input.dicom_resample);
      std::cout << "read: " << folder.series[choice.index].uid << " (" << folder.series[choice.index].description
                << "), " << choice.why << "\n";
      return 0;
    }
    if (out.empty() && cfg.mode == pipeline::InputMode::none)
      throw_usage("give --ct, masks (--airways, --lung, ...), or --config");
    if (!out.empty() && cfg.mode != pipeline::InputMode::ct && cfg.mode != pipeline::InputMode::masks)
      throw_usage("--out needs --ct or masks (--airways, --lung, ...)");
    pipeline::StageIo io;
    if (!out.empty()) io.alone_out = out;
    const ExitCode code = pipeline::run_stage(cfg, "segmentation", io);
    if (!out.empty()) std::cerr << "lungplan-segment: wrote " << out << "\n";
    return int(code);
  });
}
