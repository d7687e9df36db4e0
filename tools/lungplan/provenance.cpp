// `lungplan provenance FILE...`: what each artifact file carries of its origin, as one JSON object.
#include <filesystem>
#include <iostream>
#include <memory>

#include "core/error.hpp"
#include "core/io.hpp"
#include "tools/lungplan/subcommand.hpp"

namespace lungplan::tool {

Subcommand add_provenance(CLI::App& app) {
  auto files = std::make_shared<std::vector<std::string>>();
  auto* cmd = app.add_subcommand(
      "provenance", "Print the tool, version, stage and settings that made each artifact file (as one JSON object)");
  cmd->add_option("files", *files, "Artifact files: JSON, NIfTI, OBJ, PLY or GLB")->required()->type_name("FILE");
  return {cmd, [files] {
            json out = json::object();
            for (const auto& f : *files) {
              if (!std::filesystem::is_regular_file(f)) throw_input("'" + f + "': no such file");
              const auto p = io::read_provenance(f);
              if (!p) throw_input("'" + f + "' carries no provenance (no lungplan stage wrote it)");
              out[f] = *p;
            }
            std::cout << out.dump(2) << "\n";
            return 0;
          }};
}

}  // namespace lungplan::tool
