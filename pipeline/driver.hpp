#pragma once
// The stage graph and the driver behind `lungplan run` and `lungplan status`.
#include <filesystem>
#include <functional>
#include <map>
#include <memory>
#include <optional>
#include <ostream>
#include <string>
#include <vector>

#include "core/artifacts.hpp"
#include "core/error.hpp"
#include "core/io.hpp"
#include "core/provenance.hpp"
#include "pipeline/config.hpp"
#include "pipeline/workspace.hpp"
#include "planner/targets.hpp"

namespace lungplan::pipeline {

struct StageDef;

// Where one run of a stage reads and writes. In a workspace (the default) every artifact lies at
// its place (core/artifacts.hpp). A stage tool run alone (`--out DIR`) reads the files given on
// its command line instead of upstream artifacts, and writes its artifacts, under the same names,
// and its manifest into DIR (the stage's qc folder into DIR/qc); DIR is not cleared.
struct StageIo {
  std::optional<std::filesystem::path> alone_out;
  std::map<std::string, std::filesystem::path> given;  // artifact (workspace-relative) -> the file given
  bool upstream_unchecked = false;  // read upstream artifacts from the workspace even without their manifests
  // Written whole beside the workspace's folder (WORKSPACE/.tmp-commit-STAGE-PID/FOLDER), manifest
  // and all, then swapped in with one rename (renameat2 RENAME_EXCHANGE): a process killed at any
  // point leaves the stage as it was or as it was written, never half. Stages of one folder only.
  bool swapped_in = false;
};

// What a running stage sees: the config, where its inputs are, where it registers its outputs,
// and the report and exit code it leaves.
class StageContext {
 public:
  StageContext(const LoadedConfig& cfg, const StageDef& def, StageIo io, Provenance provenance);
  const LoadedConfig& cfg;
  const Config& config() const { return cfg.config; }
  const Workspace& ws() const { return ws_; }
  const std::string& stage() const;
  // Where the stage's folder f lies in this run.
  std::filesystem::path folder(std::string_view f) const;
  // Registers an output (workspace-relative: one of the stage's folders, then the file) and
  // returns where to write it. Write it atomically.
  std::filesystem::path output(const std::string& rel);
  std::filesystem::path output(const Artifact& a) { return output(a.rel()); }
  // An artifact produced upstream (or the file given for it).
  std::filesystem::path input(const Artifact& a) const;
  // The file given for an artifact on a tool's command line, if any.
  std::optional<std::filesystem::path> given(const Artifact& a) const;
  // Outputs are recorded relative to this: the workspace, or DIR when the tool runs alone.
  const std::filesystem::path& root() const { return root_; }
  const std::vector<std::string>& outputs() const { return outputs_; }
  // What every file the stage writes carries of its origin: stage, fingerprint and settings.
  const Provenance& provenance() const { return provenance_; }
  json report = json::object();
  ExitCode outcome = ExitCode::ok;  // the stage's verdict on its result (the plan stage: no plan)

 private:
  const StageDef& def_;
  StageIo io_;
  Workspace ws_;
  std::filesystem::path root_;
  std::vector<std::string> outputs_;
  Provenance provenance_;
};

struct StageDef {
  std::string name;
  int algorithm = 0;                      // the stage library's kAlgorithmVersion
  std::vector<std::string_view> folders;  // folders the stage owns; the first holds its manifest
  std::vector<std::string> upstream;      // stages whose outputs it reads
  std::function<bool(const LoadedConfig&)> enabled;
  std::function<std::vector<std::filesystem::path>(const LoadedConfig&)> external_inputs;
  std::vector<Artifact> expected_outputs;  // listed by `lungplan status` before the stage has run
  std::function<void(StageContext&)> run;
  // After outputs of the stage were edited by hand and adopted (`lungplan adopt`): rebuilds the
  // outputs that are made from them (the segmentation's obstacle map from its masks) and returns
  // those it rewrote, workspace-relative. Empty: the stage has none.
  std::function<std::vector<std::string>(const Workspace&, const std::vector<std::string>& edited, const Provenance&)>
      rederive;
};

// The stages in run order.
const std::vector<StageDef>& stages();
// The stage table as one JSON object (`lungplan stages --json`, docs/interfaces.md): {"stages":
// [{"name", "algorithm", "folders", "upstream", "outputs"}]} in run order; outputs are the
// workspace-relative artifacts `lungplan status` lists before the stage has run.
json stage_table();
// The stage of that name, or a usage error listing the valid names.
const StageDef& find_stage(const std::string& name);
// Whether a stage's results depend on the robot (some robot.* key names the stage).
bool depends_on_robot(const StageDef& def);
// Starts workspace `to` (another robot's) from copies of workspace `from`'s completed stages that
// do not depend on the robot (each of their folders, QC images too), where `to` has none of a
// stage's folders: `lungplan run` on `to` then finds them fresh from their manifests. Each folder
// is copied beside its place and renamed into it when complete.
void seed_robot_independent(const std::filesystem::path& from, const std::filesystem::path& to);

struct RunOptions {
  std::optional<std::string> force;  // rerun this stage (and so those after it); "all" for every stage
  std::optional<std::string> until;  // stop after this stage
  bool dry_run = false;              // only say what would run
};

struct RunSummary {
  std::vector<std::string> ran, skipped;
  ExitCode code = ExitCode::ok;  // the first stage verdict other than ok (the plan stage's, planner::BatchResult)
};

RunSummary run(const LoadedConfig& cfg, const RunOptions& options);
// Runs one stage now (the stage executables), in the workspace (upstream stages must be present)
// or alone; returns the stage's exit code (0 unless its result says otherwise).
ExitCode run_stage(const LoadedConfig& cfg, const std::string& stage, const StageIo& io = {});
// Runs stage `stage` in the workspace with `body` in place of its own work (lungplan serve's save:
// the plans picked in the browser written as the plan stage writes its own), under the workspace
// lock and with its manifest as `run_stage` would, swapped in whole (StageIo::swapped_in); the
// manifest's report is the body's.
ExitCode run_stage_with(const LoadedConfig& cfg, const std::string& stage,
                        const std::function<void(StageContext&)>& body);
// Lists each artifact as fresh, stale or missing, and why.
void status(const LoadedConfig& cfg, std::ostream& out);
// The same as one JSON object (`lungplan status --json`, docs/interfaces.md): {"workspace",
// "stages": [{"name", "state", "reasons", "artifacts": [{"path", "state", "detail"}]}]}, the
// stages in run order; an artifact's state is its stage's, or "missing", or "edited" (edited by
// hand and not adopted), and an adopted edit adds "adopted_at".
json status_report(const LoadedConfig& cfg);

// `lungplan adopt FILE...`: keeps artifacts edited by hand. Each file is found in the workspace
// whose stage manifest lists it; its new hash is recorded there with `edited_by_hand` (the old
// hash and when), the stage's outputs made from it are rebuilt (StageDef::rederive), and so the
// stages after it become stale and the next run builds on the edit. Messages go to `out`.
void adopt(const std::vector<std::filesystem::path>& files, std::ostream& out);

// The targets the plan stage plans for: the config's own (a file, points), else the nodules found
// upstream (the phantom's, the segmentation's); empty when there are none.
std::vector<planner::Target> plan_stage_targets(const LoadedConfig& cfg);
// The CT a config's masks are made from: the phantom's, input.ct (a volume file or a DICOM folder,
// with input.series and input.dicom_resample), or for a stage tool run on a workspace alone (no
// config) the one its segmentation's manifest records; nullopt for masks without a CT, or when
// the CT is no longer there.
struct CtSource {
  std::filesystem::path path;
  io::DicomOptions dicom;
  bool dicom_folder = false;
};
std::optional<CtSource> input_ct(const LoadedConfig& cfg);
// The CT a workspace was made from, from what it holds: its phantom's CT, or the one its
// segmentation's manifest records (input.ct and the series read); nullopt when neither is there.
std::optional<CtSource> recorded_ct(const Workspace& ws);
// That CT read, to share (nullptr when there is none).
std::shared_ptr<const CtVolume> read_input_ct(const LoadedConfig& cfg);

// The key a stage would run under now.
StageKey stage_key(const LoadedConfig& cfg, const StageDef& def, const StageIo& io = {});

}  // namespace lungplan::pipeline
