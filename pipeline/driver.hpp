#pragma once
// The stage graph and the driver behind `lungplan run` and `lungplan status`.
#include <filesystem>
#include <functional>
#include <optional>
#include <ostream>
#include <string>
#include <vector>

#include "core/artifacts.hpp"
#include "pipeline/config.hpp"
#include "pipeline/workspace.hpp"

namespace lungplan::pipeline {

// What a running stage sees: the config, its workspace, and where it registers its outputs.
class StageContext {
 public:
  StageContext(const LoadedConfig& cfg, std::string stage);
  const LoadedConfig& cfg;
  const Config& config() const { return cfg.config; }
  const std::filesystem::path& workspace() const { return ws_.root(); }
  const Workspace& ws() const { return ws_; }
  const std::string& stage() const { return stage_; }
  // Registers a workspace-relative output and returns its absolute path. Write it atomically.
  std::filesystem::path output(const std::string& rel);
  std::filesystem::path output(const Artifact& a) { return output(a.rel()); }
  // Absolute path of an artifact produced upstream.
  std::filesystem::path input(const Artifact& a) const { return ws_(a); }
  const std::vector<std::string>& outputs() const { return outputs_; }
  json report = json::object();

 private:
  std::string stage_;
  Workspace ws_;
  std::vector<std::string> outputs_;
};

struct StageDef {
  std::string name;
  std::vector<std::string_view> folders;  // folders the stage owns; the first holds its manifest
  std::vector<std::string> upstream;  // stages whose outputs it reads
  std::function<bool(const LoadedConfig&)> enabled;
  std::function<std::vector<std::filesystem::path>(const LoadedConfig&)> external_inputs;
  std::vector<Artifact> expected_outputs;  // listed by `lungplan status` before the stage has run
  std::function<void(StageContext&)> run;
};

// The stages in run order.
const std::vector<StageDef>& stages();
// The stage of that name, or a usage error listing the valid names.
const StageDef& find_stage(const std::string& name);

struct RunOptions {
  std::optional<std::string> force;  // rerun this stage (and so those after it); "all" for every stage
  std::optional<std::string> until;  // stop after this stage
  bool dry_run = false;              // only say what would run
};

struct RunSummary {
  std::vector<std::string> ran, skipped;
  ExitCode code = ExitCode::ok;  // no_plan when the plan stage ran and found no plan for any target
};

RunSummary run(const LoadedConfig& cfg, const RunOptions& options);
// Runs one stage now (the stage executables); upstream stages must be present.
void run_stage(const LoadedConfig& cfg, const std::string& stage);
// Lists each artifact as fresh, stale or missing, and why.
void status(const LoadedConfig& cfg, std::ostream& out);

// The key a stage would run under now.
StageKey stage_key(const LoadedConfig& cfg, const StageDef& def);

}  // namespace lungplan::pipeline
