// `lungplan status CONFIG [--json]`: which artifacts are fresh, stale or missing, and why.
#include <iostream>
#include <memory>

#include "core/cli.hpp"
#include "pipeline/config.hpp"
#include "pipeline/driver.hpp"
#include "tools/lungplan/subcommand.hpp"

namespace lungplan::tool {

Subcommand add_status(CLI::App& app) {
  struct State {
    std::string config_path;
    cli::Overrides overrides;
    bool json = false;
  };
  auto s = std::make_shared<State>();
  auto* cmd = app.add_subcommand("status", "Say which artifacts are fresh, stale or missing, and why");
  cmd->add_option("config", s->config_path, "Run configuration (YAML)")->required()->type_name("CONFIG");
  cmd->add_flag("--json", s->json,
                "Print it as one JSON object: each stage's state, reasons and artifacts (docs/interfaces.md)");
  cli::add_parameter_flags(*cmd, pipeline::schema(), {}, s->overrides);
  return {cmd, [s] {
            const auto cfg = pipeline::load_config(std::filesystem::path(s->config_path), s->overrides, true);
            if (s->json)
              std::cout << pipeline::status_report(cfg).dump(2) << "\n";
            else
              pipeline::status(cfg, std::cout);
            return 0;
          }};
}

}  // namespace lungplan::tool
