#pragma once
// The workspace: one folder per stage, each with its artifacts and a manifest recording the
// tool version, the stage's resolved settings, the hashes of its inputs and outputs, wall time
// and peak memory. A stage is fresh when its manifest's fingerprint (version, settings,
// external input hashes, upstream fingerprints) matches the current one and its outputs are
// intact; otherwise it is stale or missing, with the reasons.
#include <filesystem>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include "core/json.hpp"

namespace lungplan::pipeline {

inline constexpr const char* kManifestFormat = "lungplan.manifest/1";
inline constexpr const char* kManifestName = "manifest.json";

struct Manifest {
  std::string stage;
  std::string version;
  std::string fingerprint;
  json settings = json::object();
  std::map<std::string, std::string> external_inputs;  // absolute path -> hash
  std::map<std::string, std::string> upstream;         // stage -> fingerprint
  std::map<std::string, std::string> outputs;          // workspace-relative path -> hash
  double wall_time_s = 0;
  std::uint64_t peak_memory_bytes = 0;
  std::string finished_at;       // UTC, ISO 8601
  json report = json::object();  // stage-specific summary (counts, choices made)

  json to_json() const;
  static Manifest from_json(const json& j);
};

enum class State { fresh, stale, missing };
std::string state_name(State s);

struct Freshness {
  State state = State::missing;
  std::vector<std::string> reasons;  // empty when fresh
};

// Inputs a stage's fingerprint covers, computed before it runs.
struct StageKey {
  std::string stage;
  json settings = json::object();
  std::map<std::string, std::string> external_inputs;  // path -> hash ("absent" if missing)
  std::map<std::string, std::string> upstream;         // stage -> fingerprint
  std::string fingerprint() const;
};

std::optional<Manifest> read_manifest(const std::filesystem::path& stage_dir);
void write_manifest(const std::filesystem::path& stage_dir, const Manifest& m);
// Compares a manifest with the current key and the files on disk.
Freshness check(const std::optional<Manifest>& manifest, const StageKey& key, const std::filesystem::path& workspace);

std::string hash_file_or_absent(const std::filesystem::path& path);
std::string utc_now_iso8601();

}  // namespace lungplan::pipeline
