// lungplan-skeleton: airway mask -> 3D thinning -> skeleton volume and directed airway tree.
#include <iostream>

#include "core/artifacts.hpp"
#include "core/cli.hpp"
#include "pipeline/config.hpp"
#include "pipeline/driver.hpp"

using namespace lungplan;

int main(int argc, char** argv) {
  return cli::run_main("lungplan-skeleton", [&] {
    CLI::App app{
        "lungplan-skeleton: thins an airway mask to its medial axis and parses it into a directed tree "
        "rooted in the trachea.\n  Alone:     lungplan-skeleton --airways MASK.nii.gz --out DIR  (writes "
        "DIR/skeleton.nii.gz, DIR/airway_tree.json and DIR/manifest.json)\n  Workspace: lungplan-skeleton --config "
        "RUN.yaml "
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
    pipeline::StageIo io;
    if (!airways.empty()) {
      io.alone_out = out;
      io.given[artifacts::airways.rel()] = airways;
    }
    const ExitCode code = pipeline::run_stage(cfg, "skeleton", io);
    if (!airways.empty()) std::cerr << "lungplan-skeleton: wrote " << out << "\n";
    return int(code);
  });
}
