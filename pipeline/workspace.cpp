#include "pipeline/workspace.hpp"

#include <ctime>

#include "core/error.hpp"
#include "core/fs.hpp"
#include "core/version.hpp"

namespace lungplan::pipeline {

namespace stdfs = std::filesystem;

json Manifest::to_json() const {
  return json{{"format", kManifestFormat},  {"stage", stage},
              {"tool_version", version},    {"fingerprint", fingerprint},
              {"settings", settings},       {"external_inputs", external_inputs},
              {"upstream", upstream},       {"outputs", outputs},
              {"wall_time_s", wall_time_s}, {"peak_memory_bytes", peak_memory_bytes},
              {"finished_at", finished_at}, {"report", report}};
}

Manifest Manifest::from_json(const json& j) {
  if (j.value("format", "") != kManifestFormat) throw_input("not a " + std::string(kManifestFormat) + " manifest");
  Manifest m;
  m.stage = j.at("stage").get<std::string>();
  m.version = j.at("tool_version").get<std::string>();
  m.fingerprint = j.at("fingerprint").get<std::string>();
  m.settings = j.at("settings");
  m.external_inputs = j.at("external_inputs").get<std::map<std::string, std::string>>();
  m.upstream = j.at("upstream").get<std::map<std::string, std::string>>();
  m.outputs = j.at("outputs").get<std::map<std::string, std::string>>();
  m.wall_time_s = j.value("wall_time_s", 0.0);
  m.peak_memory_bytes = j.value("peak_memory_bytes", std::uint64_t(0));
  m.finished_at = j.value("finished_at", "");
  m.report = j.value("report", json::object());
  return m;
}

std::string state_name(State s) {
  switch (s) {
    case State::fresh:
      return "fresh";
    case State::stale:
      return "stale";
    case State::missing:
      return "missing";
  }
  return "?";
}

std::string StageKey::fingerprint() const {
  const json j{{"version", kVersion},
               {"stage", stage},
               {"settings", settings},
               {"external_inputs", external_inputs},
               {"upstream", upstream}};
  return fs::hex64(fs::hash_bytes(j.dump()));
}

std::optional<Manifest> read_manifest(const stdfs::path& stage_dir) {
  const stdfs::path p = stage_dir / kManifestName;
  std::error_code ec;
  if (!stdfs::exists(p, ec)) return std::nullopt;
  try {
    return Manifest::from_json(read_json_file(p));
  } catch (const std::exception&) {
    return std::nullopt;  // unreadable manifests count as missing; the stage reruns
  }
}

void write_manifest(const stdfs::path& stage_dir, const Manifest& m) {
  write_json_atomic(stage_dir / kManifestName, m.to_json());
}

std::string hash_file_or_absent(const stdfs::path& path) {
  std::error_code ec;
  if (!stdfs::exists(path, ec)) return "absent";
  // A FIFO or a device is never read here (it could block or never end); its reader refuses it.
  if (!stdfs::is_regular_file(path, ec) && !stdfs::is_directory(path, ec)) return "not a regular file";
  return fs::hex64(fs::hash_path(path));
}

Freshness check(const std::optional<Manifest>& manifest, const StageKey& key, const stdfs::path& workspace) {
  Freshness f;
  if (!manifest) {
    f.state = State::missing;
    f.reasons.push_back("stage '" + key.stage + "' has not completed in this workspace");
    return f;
  }
  const Manifest& m = *manifest;
  if (m.version != kVersion) f.reasons.push_back("tool version changed from " + m.version + " to " + kVersion);
  for (const auto& [k, v] : key.settings.items()) {
    if (!m.settings.contains(k))
      f.reasons.push_back("setting " + k + " is new (" + v.dump() + ")");
    else if (m.settings[k] != v)
      f.reasons.push_back("setting " + k + " changed from " + m.settings[k].dump() + " to " + v.dump());
  }
  for (const auto& [k, v] : m.settings.items())
    if (!key.settings.contains(k)) f.reasons.push_back("setting " + k + " was removed");
  for (const auto& [path, hash] : key.external_inputs) {
    const auto it = m.external_inputs.find(path);
    if (it == m.external_inputs.end())
      f.reasons.push_back("input " + path + " is new");
    else if (it->second != hash)
      f.reasons.push_back("input " + path + (hash == "absent" ? " is missing" : " changed"));
  }
  for (const auto& [path, hash] : m.external_inputs)
    if (!key.external_inputs.count(path)) f.reasons.push_back("input " + path + " is no longer used");
  for (const auto& [stage, fp] : key.upstream) {
    const auto it = m.upstream.find(stage);
    if (it == m.upstream.end() || it->second != fp)
      f.reasons.push_back("upstream stage '" + stage + "' was rerun or changed");
  }
  if (f.reasons.empty() && m.fingerprint != key.fingerprint()) f.reasons.push_back("fingerprint differs");
  for (const auto& [rel, hash] : m.outputs) {
    const std::string now = hash_file_or_absent(workspace / rel);
    if (now == "absent")
      f.reasons.push_back("output " + rel + " is missing");
    else if (now != hash)
      f.reasons.push_back("output " + rel + " was modified");
  }
  f.state = f.reasons.empty() ? State::fresh : State::stale;
  return f;
}

std::string utc_now_iso8601() {
  const std::time_t t = std::time(nullptr);
  std::tm tm{};
  gmtime_r(&t, &tm);
  char buf[32];
  std::strftime(buf, sizeof buf, "%Y-%m-%dT%H:%M:%SZ", &tm);
  return buf;
}

}  // namespace lungplan::pipeline
