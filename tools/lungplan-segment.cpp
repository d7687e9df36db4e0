// lungplan-segment: a CT (or existing masks) -> lungs, airways, large vessels, risk map.
#include <iostream>

#include "core/cli.hpp"
#include "core/io.hpp"
#include "core/progress.hpp"
#include "pipeline/config.hpp"
#include "pipeline/driver.hpp"
#include "segmentation/segment.hpp"

using namespace lungplan;

int main(int argc, char** argv) {
  return cli::run_main("lungplan-segment", [&] {
    CLI::App app{"lungplan-segment: lungs (lobes where known), airway lumen, large vessels and a small-vessel risk map "
                 "from a chest CT, or the same from existing masks.\n"
                 "With --config or --workspace it runs the workspace's segmentation stage; with --out it writes to a "
                 "folder of its own.\nExit codes: 0 success, 2 usage or config error, 3 unusable input (not a CT, no "
                 "trachea, a seed outside the body)."};
    cli::configure_app(app);
    std::string config, out;
    cli::Overrides overrides;
    app.add_option("--config", config, "Run configuration (YAML)")->type_name("CONFIG");
    app.add_option("--out", out, "Write the results here instead of a workspace")->type_name("DIR");
    cli::add_parameter_flags(app, pipeline::schema(), {"segmentation"}, overrides);
    cli::parse(app, argc, argv);
    const auto cfg = pipeline::load_config(config.empty() ? std::nullopt : std::optional<std::filesystem::path>(config),
                                           overrides, false);
    if (out.empty()) {
      if (cfg.mode == pipeline::InputMode::none) throw_usage("give --ct, masks (--airways, --lung, ...), or --config");
      pipeline::run_stage(cfg, "segmentation");
      return 0;
    }
    Progress::set_stage("segmentation");
    segmentation::Result r;
    if (cfg.mode == pipeline::InputMode::ct) {
      const CtVolume ct = io::read_ct(*cfg.config.input.ct);
      r = segmentation::segment_ct(ct, cfg.config.segmentation, std::filesystem::path(out) / "qc");
    } else if (cfg.mode == pipeline::InputMode::masks) {
      const auto& m = cfg.config.input.masks;
      segmentation::ImportPaths p;
      p.airways = *m.airways;
      if (!m.lung) throw_usage("--lung is needed with --airways");
      p.lung = *m.lung;
      if (m.vessels) p.vessels = *m.vessels;
      if (m.fissures) p.fissures = *m.fissures;
      if (m.lobes) p.lobes = *m.lobes;
      if (m.nodules) p.nodules = *m.nodules;
      r = segmentation::import_masks(p, cfg.config.segmentation, std::filesystem::path(out) / "qc");
    } else {
      throw_usage("--out needs --ct or masks (--airways, --lung, ...)");
    }
    segmentation::write_result(r, out);
    write_json_atomic(std::filesystem::path(out) / "report.json", r.report);
    std::cerr << "lungplan-segment: wrote " << out << "\n";
    return 0;
  });
}
