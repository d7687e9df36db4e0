// lungplan-eval: scores a workspace (or a folder of masks) against a phantom's ground truth.
#include <iostream>

#include "core/artifacts.hpp"
#include "core/cli.hpp"
#include "core/fs.hpp"
#include "phantom/eval.hpp"

using namespace lungplan;

int main(int argc, char** argv) {
  return cli::run_main("lungplan-eval", [&] {
    CLI::App app{
        "lungplan-eval: Dice of lungs, airways and large vessels; the ATM'22 airway measures (TD, BD, "
        "precision); and, for an extracted airway tree, matched branches, centreline distance, radius error "
        "and generations, against a phantom's truth.\nExit codes: 0 success, 2 usage error, 3 unreadable input."};
    cli::configure_app(app);
    std::string workspace, truth, seg, tree, json_out;
    app.add_option("--workspace", workspace, "A workspace run on a phantom (truth in phantom/, masks in segmentation/)")
        ->type_name("DIR");
    app.add_option("--truth", truth, "Phantom folder holding truth/ (default: WORKSPACE/phantom)")->type_name("DIR");
    app.add_option("--segmentation", seg, "Folder of lungs/airways/vessels .nii.gz (default: WORKSPACE/segmentation)")
        ->type_name("DIR");
    app.add_option("--tree", tree, "Extracted airway_tree.json (default: WORKSPACE/skeleton/airway_tree.json)")
        ->type_name("FILE");
    app.add_option("--json", json_out, "Also write the scores as JSON here")->type_name("FILE");
    cli::parse(app, argc, argv);
    const Workspace ws{std::filesystem::path(workspace)};
    phantom::EvalInputs in;
    if (workspace.empty() && (truth.empty() || seg.empty()))
      throw_usage("give --workspace, or --truth and --segmentation");
    in.truth_dir = truth.empty() ? ws.folder(artifacts::phantom_dir) : std::filesystem::path(truth);
    in.segmentation_dir = seg.empty() ? ws.folder(artifacts::segmentation_dir) : std::filesystem::path(seg);
    if (!tree.empty())
      in.tree = tree;
    else if (!workspace.empty())
      in.tree = ws(artifacts::airway_tree);
    const json score = phantom::evaluate(in);
    std::cout << phantom::format_table(score);
    if (!json_out.empty()) write_json_atomic(json_out, score);
    return 0;
  });
}
