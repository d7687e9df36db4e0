#pragma once
// The workspace: one folder per stage, each with its artifacts and a manifest recording the
// tool version, the stage's algorithm version, its resolved settings, the hashes of its inputs
// and outputs, what its upstream stages had produced when it ran, the outputs edited by hand and
// adopted, wall time and peak memory. A stage is fresh when its manifest's fingerprint (version,
// algorithm, settings, external input hashes, upstream fingerprints) matches the current one,
// its upstream stages' outputs are those it was made from, and its outputs are intact; otherwise
// it is stale or missing, with the reasons.
#include <filesystem>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include "core/json.hpp"

namespace lungplan::pipeline {

inline constexpr const char* kManifestFormat = "lungplan.manifest/1";
inline constexpr const char* kManifestName = "manifest.json";
// While a stage runs, the files it owns in its folders (its previous outputs and each file it
// commits, listed before the file appears), one workspace-relative path a line, beside its
// manifest. A run that dies leaves it, so that the next run knows those files for lungplan's.
inline constexpr const char* kJournalName = ".lungplan-writing";

struct Manifest {
  std::string stage;
  std::string version;
  int algorithm = 0;  // the stage's algorithm version (its library's constant)
  std::string fingerprint;
  json settings = json::object();
  std::map<std::string, std::string> external_inputs;   // absolute path -> hash
  std::map<std::string, std::string> upstream;          // stage -> fingerprint
  std::map<std::string, std::string> upstream_outputs;  // stage -> digest of its outputs when this stage ran
  std::map<std::string, std::string> outputs;           // workspace-relative path -> hash
  // Outputs edited by hand and adopted (`lungplan adopt`): path -> {"hash", "previous_hash",
  // "adopted_at"}, and for an output rebuilt from them, "derived_from": [paths].
  json edited_by_hand = json::object();
  double wall_time_s = 0;
  std::uint64_t peak_memory_bytes = 0;
  std::string finished_at;       // UTC, ISO 8601
  json report = json::object();  // stage-specific summary (counts, choices made)

  json to_json() const;
  static Manifest from_json(const json& j);
  // The digest of the outputs' hashes: what a stage downstream records of this one.
  std::string outputs_digest() const;
};

enum class State { fresh, stale, missing };
std::string state_name(State s);

struct Freshness {
  State state = State::missing;
  std::vector<std::string> reasons;  // empty when fresh
  std::vector<std::string> edited;   // outputs whose file differs from the manifest's hash (edited, not adopted)
  std::vector<std::string> adopted;  // outputs edited by hand and adopted
};

// Inputs a stage's fingerprint covers, computed before it runs.
struct StageKey {
  std::string stage;
  int algorithm = 0;
  json settings = json::object();
  std::map<std::string, std::string> external_inputs;  // path -> hash ("absent" if missing)
  std::map<std::string, std::string> upstream;         // stage -> fingerprint
  // Not in the fingerprint (which the files' provenance carries, and which must not change with an
  // upstream plan's timings): each upstream stage's outputs digest now, and what was edited there.
  std::map<std::string, std::string> upstream_outputs;
  std::map<std::string, std::vector<std::string>> upstream_edits;
  std::string fingerprint() const;
};

std::optional<Manifest> read_manifest(const std::filesystem::path& stage_dir);
void write_manifest(const std::filesystem::path& stage_dir, const Manifest& m);
// Compares a manifest with the current key and the files on disk.
Freshness check(const std::optional<Manifest>& manifest, const StageKey& key, const std::filesystem::path& workspace);

std::string hash_file_or_absent(const std::filesystem::path& path);

// The workspace-relative files a stage owns in its folders: those its manifest (if readable)
// lists and those its journal (if a run died) lists.
std::vector<std::string> owned_files(const std::filesystem::path& workspace, const std::filesystem::path& stage_dir);
// What is in a stage's folders that lungplan did not write: every file that is not owned, not the
// manifest or journal and not one of lungplan's temporaries (workspace-relative, sorted).
std::vector<std::string> foreign_files(const std::filesystem::path& workspace, const std::vector<std::string>& folders,
                                       const std::vector<std::string>& owned);
std::string utc_now_iso8601();

}  // namespace lungplan::pipeline
