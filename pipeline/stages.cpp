// The stage graph: what each stage reads, writes and runs. Each body is a thin call into its
// stage's library.
#include <fstream>

#include "core/error.hpp"
#include "core/fs.hpp"
#include "core/io.hpp"
#include "phantom/phantom.hpp"
#include "pipeline/driver.hpp"

namespace lungplan::pipeline {

namespace stdfs = std::filesystem;

namespace {

std::vector<stdfs::path> none(const LoadedConfig&) { return {}; }

void run_phantom(StageContext& ctx) {
  const auto anatomy = phantom::build_anatomy(ctx.config().input.phantom);
  const auto rendered = phantom::render(anatomy);
  const stdfs::path dir = ctx.workspace() / "phantom";
  for (const auto& rel : phantom::write_phantom(dir, anatomy, rendered)) ctx.output("phantom/" + rel);
  ctx.report["grid"] = anatomy.grid.describe();
  ctx.report["airway_branches"] = anatomy.stats.airway_branches;
  ctx.report["airway_generations"] = anatomy.stats.airway_generations;
  ctx.report["nodules"] = anatomy.nodules.size();
}

}  // namespace

std::vector<StageDef> make_stages() {
  std::vector<StageDef> s;
  s.push_back({"phantom",
               {"phantom"},
               {},
               [](const LoadedConfig& c) { return c.mode == InputMode::phantom; },
               none,
               [](const LoadedConfig&) {
                 return std::vector<std::string>{"phantom/ct.nii.gz", "phantom/targets.csv", "phantom/truth/labels.nii.gz"};
               },
               run_phantom});
  return s;
}

}  // namespace lungplan::pipeline
