// lungplan-skeleton: airway mask -> 3D thinning -> skeleton volume and directed airway tree.
#include <iostream>

#include "core/cli.hpp"
#include "core/io.hpp"
#include "core/progress.hpp"
#include "pipeline/config.hpp"
#include "pipeline/driver.hpp"
#include "skeleton/thinning.hpp"
#include "skeleton/tree_builder.hpp"

using namespace lungplan;

int main(int argc, char** argv) {
  return cli::run_main("lungplan-skeleton", [&] {
    CLI::App app{"lungplan-skeleton: thins an airway mask to its medial axis and parses it into a directed tree "
                 "rooted in the trachea.\n  Alone:     lungplan-skeleton --airways MASK.nii.gz --out DIR  (writes "
                 "DIR/skeleton.nii.gz and DIR/airway_tree.json)\n  Workspace: lungplan-skeleton --config RUN.yaml "
                 "(or --workspace DIR)\nExit codes: 0 success, 2 usage or config error, 3 unusable input (an empty "
                 "mask, no tube-like part)."};
    cli::configure_app(app);
    std::string config, airways, out;
    cli::Overrides overrides;
    app.add_option("--config", config, "Run configuration (YAML)")->type_name("CONFIG");
    app.add_option("--airways", airways, "Airway mask to thin (alone, with --out)")->type_name("MASK");
    app.add_option("--out", out, "Folder for skeleton.nii.gz and airway_tree.json")->type_name("DIR");
    cli::add_parameter_flags(app, pipeline::schema(), {"skeleton"}, overrides);
    cli::parse(app, argc, argv);
    const auto cfg = pipeline::load_config(config.empty() ? std::nullopt : std::optional<std::filesystem::path>(config),
                                           overrides, false);
    if (airways.empty() != out.empty()) throw_usage("--airways and --out go together");
    if (airways.empty()) {
      pipeline::run_stage(cfg, "skeleton");
      return 0;
    }
    Progress::set_stage("skeleton");
    const Mask mask = with_context("reading '" + airways + "'", [&] { return io::read_mask(airways); });
    const auto mode = cfg.config.skeleton.thinning == "lee" ? skeleton::ThinningMode::lee : skeleton::ThinningMode::preserve;
    const Mask skel = skeleton::thin(mask, mode);
    const std::filesystem::path dir(out);
    io::write(dir / "skeleton.nii.gz", skel);
    json report;
    try {
      const Tree tree = skeleton::build_tree(skel, mask, cfg.config.skeleton, report);
      tree.write(dir / "airway_tree.json");
      std::cerr << "lungplan-skeleton: " << tree.edges.size() << " branches in " << report["generations"]
                << " generations; wrote " << out << "\n";
    } catch (Error& e) {
      e.add_context("building the airway tree of '" + airways + "' (the skeleton was written)");
      throw;
    }
    return 0;
  });
}
