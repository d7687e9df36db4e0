// `lungplan run CONFIG`: runs the stages whose settings or inputs changed, skipping the fresh ones.
#include <iostream>
#include <memory>

#include "core/cli.hpp"
#include "core/io.hpp"
#include "core/progress.hpp"
#include "pipeline/config.hpp"
#include "pipeline/driver.hpp"
#include "tools/lungplan/subcommand.hpp"

namespace lungplan::tool {

Subcommand add_run(CLI::App& app) {
  struct State {
    std::string config_path, force, until;
    cli::Overrides overrides;
    pipeline::RunOptions options;
    bool quiet = false, json = false;
  };
  auto s = std::make_shared<State>();
  auto* cmd = app.add_subcommand("run", "Run the stages whose settings or inputs changed");
  cmd->add_option("config", s->config_path, "Run configuration (YAML)")->required()->type_name("CONFIG");
  cmd->add_option("--force", s->force, "Rerun this stage and those after it, fresh or not ('all' for every stage)")
      ->type_name("STAGE");
  cmd->add_option("--until", s->until, "Stop after this stage")->type_name("STAGE");
  cmd->add_flag("--dry-run", s->options.dry_run, "Only say which stages would run");
  cmd->add_flag("-q,--quiet", s->quiet, "No progress lines");
  cmd->add_flag("--json", s->json,
                "At the end, print what the run did as one JSON object on stdout: the stages run and skipped, and "
                "the exit code (docs/interfaces.md)");
  cli::add_parameter_flags(*cmd, pipeline::schema(), {}, s->overrides);
  return {cmd, [s] {
            const auto cfg = pipeline::load_config(std::filesystem::path(s->config_path), s->overrides, true);
            const ProgressScope progress("lungplan", s->quiet);
            if (!s->force.empty()) s->options.force = s->force;
            if (!s->until.empty()) s->options.until = s->until;
            const auto summary = pipeline::run(cfg, s->options);
            std::cerr << "lungplan: " << summary.ran.size() << " stage(s) run, " << summary.skipped.size()
                      << " fresh; workspace " << cfg.config.workspace << "\n";
            if (s->json)
              std::cout << json{{"workspace", cfg.config.workspace},
                                {"ran", summary.ran},
                                {"skipped", summary.skipped},
                                {"exit_code", int(summary.code)}}
                               .dump()
                        << "\n";
            return int(summary.code);
          }};
}

}  // namespace lungplan::tool
