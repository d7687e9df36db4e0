#include "pipeline/workspace.hpp"

#include <algorithm>
#include <ctime>
#include <set>
#include <sstream>

#include "core/error.hpp"
#include "core/fs.hpp"
#include "core/version.hpp"

namespace lungplan::pipeline {

namespace stdfs = std::filesystem;

json Manifest::to_json() const {
  json j{{"format", kManifestFormat},
         {"stage", stage},
         {"tool_version", version},
         {"algorithm", algorithm},
         {"fingerprint", fingerprint},
         {"settings", settings},
         {"external_inputs", external_inputs},
         {"upstream", upstream},
         {"upstream_outputs", upstream_outputs},
         {"outputs", outputs},
         {"wall_time_s", wall_time_s},
         {"peak_memory_bytes", peak_memory_bytes},
         {"finished_at", finished_at},
         {"report", report}};
  if (!edited_by_hand.empty()) j["edited_by_hand"] = edited_by_hand;
  return j;
}

std::string Manifest::outputs_digest() const { return fs::hex64(fs::hash_bytes(json(outputs).dump())); }

Manifest Manifest::from_json(const json& j) {
  if (j.value("format", "") != kManifestFormat) throw_input("not a " + std::string(kManifestFormat) + " manifest");
  Manifest m;
  m.stage = j.at("stage").get<std::string>();
  m.version = j.at("tool_version").get<std::string>();
  m.algorithm = j.value("algorithm", 0);  // 0: a manifest of a lungplan before algorithm versions
  m.fingerprint = j.at("fingerprint").get<std::string>();
  m.settings = j.at("settings");
  m.external_inputs = j.at("external_inputs").get<std::map<std::string, std::string>>();
  m.upstream = j.at("upstream").get<std::map<std::string, std::string>>();
  m.upstream_outputs = j.value("upstream_outputs", std::map<std::string, std::string>{});
  m.outputs = j.at("outputs").get<std::map<std::string, std::string>>();
  m.edited_by_hand = j.value("edited_by_hand", json::object());
  if (!m.edited_by_hand.is_object()) throw_input("the manifest's edited_by_hand is not an object");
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
               {"algorithm", algorithm},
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

namespace {

using Reasons = std::vector<std::string>;

// What changed of the settings and of the external inputs since the manifest was written.
void settings_and_inputs(const Manifest& m, const StageKey& key, Reasons& out) {
  for (const auto& [k, v] : key.settings.items()) {
    if (!m.settings.contains(k))
      out.push_back("setting " + k + " is new (" + v.dump() + ")");
    else if (m.settings[k] != v)
      out.push_back("setting " + k + " changed from " + m.settings[k].dump() + " to " + v.dump());
  }
  for (const auto& [k, v] : m.settings.items())
    if (!key.settings.contains(k)) out.push_back("setting " + k + " was removed");
  for (const auto& [path, hash] : key.external_inputs) {
    const auto it = m.external_inputs.find(path);
    if (it == m.external_inputs.end())
      out.push_back("input " + path + " is new");
    else if (it->second != hash)
      out.push_back("input " + path + (hash == "absent" ? " is missing" : " changed"));
  }
  for (const auto& [path, hash] : m.external_inputs)
    if (!key.external_inputs.count(path)) out.push_back("input " + path + " is no longer used");
}

// Upstream stages rerun with other settings or code (their fingerprints), or with the same but
// other results: redone by another build, their folder replaced, an output edited by hand and
// adopted (their outputs' digest).
void upstream_changes(const Manifest& m, const StageKey& key, Reasons& out) {
  for (const auto& [stage, fp] : key.upstream) {
    const auto it = m.upstream.find(stage);
    if (it == m.upstream.end() || it->second != fp) {
      out.push_back("upstream stage '" + stage + "' was rerun or changed");
      continue;
    }
    const auto now = key.upstream_outputs.find(stage);
    const auto then = m.upstream_outputs.find(stage);
    if (now == key.upstream_outputs.end() || (then != m.upstream_outputs.end() && then->second == now->second))
      continue;
    std::string why = "upstream stage '" + stage + "' has other results than this stage was made from";
    const auto edits = key.upstream_edits.find(stage);
    if (edits != key.upstream_edits.end() && !edits->second.empty()) {
      why += " (edited by hand:";
      for (const auto& e : edits->second) why += " " + e;
      why += ")";
    }
    out.push_back(why);
  }
}

}  // namespace

Freshness check(const std::optional<Manifest>& manifest, const StageKey& key, const stdfs::path& workspace) {
  Freshness f;
  if (!manifest) {
    f.state = State::missing;
    f.reasons.push_back("stage '" + key.stage + "' has not completed in this workspace");
    return f;
  }
  const Manifest& m = *manifest;
  if (m.version != kVersion) f.reasons.push_back("tool version changed from " + m.version + " to " + kVersion);
  if (m.algorithm != key.algorithm)
    f.reasons.push_back("algorithm " + std::to_string(key.algorithm) + ", the workspace has " +
                        (m.algorithm > 0 ? std::to_string(m.algorithm) : std::string("none (an older lungplan)")));
  settings_and_inputs(m, key, f.reasons);
  upstream_changes(m, key, f.reasons);
  if (f.reasons.empty() && m.fingerprint != key.fingerprint()) f.reasons.push_back("fingerprint differs");
  for (const auto& [rel, hash] : m.outputs) {
    const std::string now = hash_file_or_absent(workspace / rel);
    if (now == "absent") {
      f.reasons.push_back("output " + rel + " is missing");
    } else if (now != hash) {
      f.edited.push_back(rel);
      f.reasons.push_back("output " + rel + " was modified since the stage wrote it (edited by hand?): keep the edit " +
                          "with 'lungplan adopt " + (workspace / rel).string() + "', or recompute it with --force " +
                          key.stage);
    }
  }
  for (const auto& [rel, edit] : m.edited_by_hand.items()) f.adopted.push_back(rel);
  f.state = f.reasons.empty() ? State::fresh : State::stale;
  return f;
}

std::vector<std::string> owned_files(const stdfs::path& workspace, const stdfs::path& stage_dir) {
  std::set<std::string> owned;
  if (const auto m = read_manifest(stage_dir))
    for (const auto& [rel, hash] : m->outputs) owned.insert(rel);
  std::error_code ec;
  const stdfs::path journal = stage_dir / kJournalName;
  if (stdfs::is_regular_file(journal, ec)) {
    std::istringstream lines(fs::read_text(journal));
    for (std::string line; std::getline(lines, line);)
      if (!line.empty() && line.front() != '#') owned.insert(line);
  }
  (void)workspace;
  return {owned.begin(), owned.end()};
}

std::vector<std::string> foreign_files(const stdfs::path& workspace, const std::vector<std::string>& folders,
                                       const std::vector<std::string>& owned) {
  const std::set<std::string> mine(owned.begin(), owned.end());
  std::vector<std::string> out;
  for (std::size_t i = 0; i < folders.size(); ++i) {
    const stdfs::path dir = workspace / folders[i];
    std::error_code ec;
    if (!stdfs::is_directory(dir, ec)) continue;
    for (auto it = stdfs::recursive_directory_iterator(dir, ec); !ec && it != stdfs::recursive_directory_iterator();
         it.increment(ec)) {
      if (it->is_directory(ec) && !it->is_symlink(ec)) continue;
      const std::string name = it->path().filename().string();
      const std::string rel = it->path().lexically_relative(workspace).generic_string();
      if (mine.count(rel) || name.rfind(".tmp-", 0) == 0) continue;
      if (it->path().parent_path() == workspace / folders.front() && (name == kManifestName || name == kJournalName))
        continue;
      out.push_back(rel);
    }
  }
  std::sort(out.begin(), out.end());
  return out;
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
