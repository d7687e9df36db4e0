// `lungplan adopt FILE...`: keeps artifacts edited by hand (pipeline::adopt).
#include <iostream>
#include <memory>

#include "pipeline/driver.hpp"
#include "tools/lungplan/subcommand.hpp"

namespace lungplan::tool {

Subcommand add_adopt(CLI::App& app) {
  auto files = std::make_shared<std::vector<std::string>>();
  auto* cmd = app.add_subcommand(
      "adopt",
      "Keep artifacts edited by hand (a mask corrected in 3D Slicer): record each in its stage's manifest, rebuild "
      "what the stage makes from it, and make the stages after it stale so that the next run builds on the edit");
  cmd->add_option("files", *files, "Edited artifact files of a workspace (e.g. W/segmentation/airways.nii.gz)")
      ->required()
      ->type_name("FILE");
  return {cmd, [files] {
            pipeline::adopt({files->begin(), files->end()}, std::cerr);
            return 0;
          }};
}

}  // namespace lungplan::tool
