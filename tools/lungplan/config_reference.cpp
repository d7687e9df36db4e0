// `lungplan config-reference [--out FILE]`: the config reference in Markdown (docs/config.md).
#include <iostream>
#include <memory>

#include "cohort/cohort.hpp"
#include "core/fs.hpp"
#include "pipeline/config.hpp"
#include "tools/lungplan/subcommand.hpp"

namespace lungplan::tool {

Subcommand add_config_reference(CLI::App& app) {
  auto out = std::make_shared<std::string>();
  auto* cmd = app.add_subcommand("config-reference", "Print (or write) the config reference in Markdown");
  cmd->add_option("--out", *out, "Write it to this file instead of stdout")->type_name("PATH");
  return {cmd, [out] {
            const std::string md = pipeline::schema().markdown_reference("lungplan configuration reference") +
                                   pipeline::robots_reference() + cohort::markdown_reference();
            if (out->empty())
              std::cout << md;
            else
              fs::write_text_atomic(*out, md);
            return 0;
          }};
}

}  // namespace lungplan::tool
