// lungplan: the pipeline driver. `run CONFIG` runs every stage whose settings or inputs changed
// and skips the rest; `status CONFIG` says which artifacts are fresh, stale or missing;
// `provenance FILE...` prints what each artifact file carries of its origin.
#include <iostream>

#include "core/cli.hpp"
#include "core/error.hpp"
#include "core/fs.hpp"
#include "core/io.hpp"
#include "core/progress.hpp"
#include "pipeline/config.hpp"
#include "pipeline/driver.hpp"

using namespace lungplan;

int main(int argc, char** argv) {
  return cli::run_main("lungplan", [&] {
    CLI::App app{
        "lungplan: scan-to-plan pipeline for a three-stage steerable-needle lung robot.\n"
        "Exit codes: 0 success, 2 usage or config error, 3 unusable input data, 4 no plan found."};
    cli::configure_app(app);
    app.require_subcommand(1);
    std::string config_path;
    cli::Overrides overrides;
    pipeline::RunOptions options;
    std::string force, until;
    bool quiet = false;

    auto* run = app.add_subcommand("run", "Run the stages whose settings or inputs changed");
    run->add_option("config", config_path, "Run configuration (YAML)")->required()->type_name("CONFIG");
    run->add_option("--force", force, "Rerun this stage and those after it, fresh or not ('all' for every stage)")
        ->type_name("STAGE");
    run->add_option("--until", until, "Stop after this stage")->type_name("STAGE");
    run->add_flag("--dry-run", options.dry_run, "Only say which stages would run");
    run->add_flag("-q,--quiet", quiet, "No progress lines");
    cli::add_parameter_flags(*run, pipeline::schema(), {}, overrides);

    auto* status = app.add_subcommand("status", "Say which artifacts are fresh, stale or missing, and why");
    status->add_option("config", config_path, "Run configuration (YAML)")->required()->type_name("CONFIG");
    cli::add_parameter_flags(*status, pipeline::schema(), {}, overrides);

    std::string reference_out;
    auto* reference = app.add_subcommand("config-reference", "Print (or write) the config reference in Markdown");
    reference->add_option("--out", reference_out, "Write it to this file instead of stdout")->type_name("PATH");

    std::vector<std::string> origin_files;
    auto* origin = app.add_subcommand(
        "provenance", "Print the tool, version, stage and settings that made each artifact file (as one JSON object)");
    origin->add_option("files", origin_files, "Artifact files: JSON, NIfTI, OBJ, PLY or GLB")
        ->required()
        ->type_name("FILE");

    cli::parse(app, argc, argv);

    if (origin->parsed()) {
      json out = json::object();
      for (const auto& f : origin_files) {
        if (!std::filesystem::is_regular_file(f)) throw_input("'" + f + "': no such file");
        const auto p = io::read_provenance(f);
        if (!p) throw_input("'" + f + "' carries no provenance (no lungplan stage wrote it)");
        out[f] = *p;
      }
      std::cout << out.dump(2) << "\n";
      return 0;
    }

    if (reference->parsed()) {
      const std::string md = pipeline::schema().markdown_reference("lungplan configuration reference");
      if (reference_out.empty())
        std::cout << md;
      else
        fs::write_text_atomic(reference_out, md);
      return 0;
    }
    const auto cfg = pipeline::load_config(std::filesystem::path(config_path), overrides, true);
    if (status->parsed()) {
      pipeline::status(cfg, std::cout);
      return 0;
    }
    const ProgressScope progress("lungplan", quiet);
    if (!force.empty()) options.force = force;
    if (!until.empty()) options.until = until;
    const auto summary = pipeline::run(cfg, options);
    std::cerr << "lungplan: " << summary.ran.size() << " stage(s) run, " << summary.skipped.size()
              << " fresh; workspace " << cfg.config.workspace << "\n";
    return int(summary.code);
  });
}
