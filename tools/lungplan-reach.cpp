// lungplan-reach: airway tree -> cylinder model, bronchoscope-reachable set B, piercing region P.
#include <iostream>

#include "core/cli.hpp"
#include "core/io.hpp"
#include "core/progress.hpp"
#include "pipeline/config.hpp"
#include "pipeline/driver.hpp"
#include "skeleton/reach.hpp"

using namespace lungplan;

int main(int argc, char** argv) {
  return cli::run_main("lungplan-reach", [&] {
    CLI::App app{
        "lungplan-reach: fits a cylinder to each airway branch and finds the set B the bronchoscope can "
        "reach and the region P the piercing tube can reach from it.\n  Alone:     lungplan-reach --tree "
        "airway_tree.json --airways MASK.nii.gz --out DIR\n  Workspace: lungplan-reach --config RUN.yaml\n"
        "Exit codes: 0 success, 2 usage or config error, 3 unusable input."};
    cli::configure_app(app);
    std::string config, tree_path, airways, out;
    cli::Overrides overrides;
    app.add_option("--config", config, "Run configuration (YAML)")->type_name("CONFIG");
    app.add_option("--tree", tree_path, "airway_tree.json (alone, with --airways and --out)")->type_name("FILE");
    app.add_option("--airways", airways, "Airway mask the tree came from")->type_name("MASK");
    app.add_option("--out", out, "Folder for reach.json")->type_name("DIR");
    cli::add_parameter_flags(app, pipeline::schema(), {"reach"}, overrides);
    cli::parse(app, argc, argv);
    const auto cfg = pipeline::load_config(config.empty() ? std::nullopt : std::optional<std::filesystem::path>(config),
                                           overrides, false);
    pipeline::StageIo io;
    if (!out.empty()) {
      if (tree_path.empty() || airways.empty()) throw_usage("--out needs --tree and --airways");
      io.alone_out = out;
      io.given[artifacts::airway_tree.rel()] = tree_path;
      io.given[artifacts::airways.rel()] = airways;
    }
    const ExitCode code = pipeline::run_stage(cfg, "reach", io);
    if (!out.empty()) std::cerr << "lungplan-reach: wrote " << out << "\n";
    return int(code);
  });
}
