// `lungplan stages [--json]`: the pipeline's stages in run order, from the stage table the
// libraries declare: each one's folders, upstream stages, algorithm version and outputs.
#include <iostream>
#include <memory>

#include "core/io.hpp"
#include "pipeline/driver.hpp"
#include "tools/lungplan/subcommand.hpp"

namespace lungplan::tool {

Subcommand add_stages(CLI::App& app) {
  auto as_json = std::make_shared<bool>(false);
  auto* cmd = app.add_subcommand("stages", "List the stages in run order: folders, upstream stages and outputs");
  cmd->add_flag("--json", *as_json, "Print them as one JSON object (docs/interfaces.md)");
  return {cmd, [as_json] {
            const json table = pipeline::stage_table();
            if (*as_json) {
              std::cout << table.dump(2) << "\n";
              return 0;
            }
            for (const auto& st : table["stages"]) {
              std::cout << st["name"].get<std::string>() << " (algorithm " << st["algorithm"].get<int>() << ")\n";
              std::cout << "  folders:";
              for (const auto& f : st["folders"]) std::cout << " " << f.get<std::string>();
              std::cout << "\n  upstream:";
              for (const auto& u : st["upstream"]) std::cout << " " << u.get<std::string>();
              if (st["upstream"].empty()) std::cout << " none";
              std::cout << "\n";
            }
            return 0;
          }};
}

}  // namespace lungplan::tool
