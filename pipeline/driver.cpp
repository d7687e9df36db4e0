#include "pipeline/driver.hpp"

#include <errno.h>

#include <algorithm>
#include <cstdio>
#include <iomanip>
#include <sstream>

#include "core/error.hpp"
#include "core/fs.hpp"
#include "core/memory.hpp"
#include "core/parallel.hpp"
#include "core/progress.hpp"
#include "core/version.hpp"

namespace lungplan::pipeline {

namespace stdfs = std::filesystem;

// Defined in stages.cpp.
std::vector<StageDef> make_stages();
void check_config_targets(const LoadedConfig& cfg);  // usage errors for bad target ids

StageContext::StageContext(const LoadedConfig& c, const StageDef& def, StageIo io, Provenance provenance)
    : cfg(c),
      def_(def),
      io_(std::move(io)),
      ws_(c.config.workspace),
      root_(io_.alone_out ? *io_.alone_out : ws_.root()),
      provenance_(std::move(provenance)) {}

const std::string& StageContext::stage() const { return def_.name; }

stdfs::path StageContext::folder(std::string_view f) const {
  if (!io_.alone_out) return ws_.folder(f);
  return f == def_.folders.front() ? *io_.alone_out : *io_.alone_out / artifacts::alone_qc_dir;
}

stdfs::path StageContext::output(const std::string& rel) {
  stdfs::path p;
  for (const auto f : def_.folders)
    if (rel.size() > f.size() && rel.compare(0, f.size(), f) == 0 && rel[f.size()] == '/') {
      p = folder(f) / rel.substr(f.size() + 1);
      break;
    }
  if (p.empty()) throw_internal("stage '" + def_.name + "' wrote " + rel + ", outside its folders");
  const std::string recorded = p.lexically_relative(root_).generic_string();
  if (std::find(outputs_.begin(), outputs_.end(), recorded) == outputs_.end()) outputs_.push_back(recorded);
  fs::ensure_dir(p.parent_path());
  return p;
}

std::optional<stdfs::path> StageContext::given(const Artifact& a) const {
  const auto it = io_.given.find(a.rel());
  return it == io_.given.end() ? std::nullopt : std::optional<stdfs::path>(it->second);
}

stdfs::path StageContext::input(const Artifact& a) const {
  if (auto g = given(a)) return *g;
  return ws_(a);
}

const std::vector<StageDef>& stages() {
  static const std::vector<StageDef> all = [] {
    auto s = make_stages();
    // The schema checks its parameters' stages against kStageNames: the two lists are one.
    if (s.size() != kStageNames.size()) throw_internal("the stage table and kStageNames differ in length");
    for (std::size_t i = 0; i < s.size(); ++i)
      if (s[i].name != kStageNames[i])
        throw_internal("stage " + s[i].name + " is not kStageNames[" + std::to_string(i) + "]");
    return s;
  }();
  return all;
}

const StageDef& find_stage(const std::string& name) {
  std::string names;
  for (const auto& s : stages()) {
    if (s.name == name) return s;
    names += (names.empty() ? "" : ", ") + s.name;
  }
  throw_usage("unknown stage '" + name + "'; the stages are " + names);
}

namespace {

std::string human_bytes(std::uint64_t b) {
  std::ostringstream os;
  os << std::fixed << std::setprecision(b >= (1ull << 30) ? 2 : 0);
  if (b >= (1ull << 30))
    os << double(b) / double(1ull << 30) << " GB";
  else
    os << double(b) / double(1ull << 20) << " MB";
  return os.str();
}

void note(const std::string& stage, const std::string& text) {
  std::fprintf(stderr, "[%s] %s\n", stage.c_str(), text.c_str());
  std::fflush(stderr);
}

std::vector<const StageDef*> active_stages(const LoadedConfig& cfg) {
  std::vector<const StageDef*> out;
  for (const auto& s : stages())
    if (s.enabled(cfg)) out.push_back(&s);
  return out;
}

// A path inside folder (both made absolute and normal, links resolved where they exist).
bool inside(const stdfs::path& p, const stdfs::path& folder) {
  std::error_code ec;
  const stdfs::path a = stdfs::weakly_canonical(stdfs::absolute(p), ec),
                    f = stdfs::weakly_canonical(stdfs::absolute(folder), ec);
  auto fi = f.begin();
  auto ai = a.begin();
  for (; fi != f.end(); ++fi, ++ai) {
    if (fi->empty()) continue;  // a trailing separator
    if (ai == a.end() || *ai != *fi) return false;
  }
  return true;
}

// A stage clears its folders before it runs: no input of any stage may lie in one of them, or it
// would be deleted (after being read, or before). Checked before anything runs.
void refuse_inputs_in_stage_folders(const LoadedConfig& cfg) {
  const stdfs::path ws(cfg.config.workspace);
  for (const auto& def : stages()) {
    if (!def.enabled(cfg)) continue;
    for (const auto& in : def.external_inputs(cfg))
      for (const auto& owner : stages())
        for (const auto& folder : owner.folders)
          if (inside(in, ws / folder))
            throw_usage("input '" + in.string() + "' lies inside the workspace folder '" + (ws / folder).string() +
                        "', which stage '" + owner.name + "' clears and rewrites; move the file out of the workspace");
  }
}

// Before a run writes anything: the lock, and inputs that a stage would clear.
void prepare_workspace(const LoadedConfig& cfg) {
  refuse_inputs_in_stage_folders(cfg);
  check_config_targets(cfg);
  fs::lock_workspace(cfg.config.workspace, program_invocation_short_name);
}

ExitCode execute(const LoadedConfig& cfg, const StageDef& def, const StageKey& key, const StageIo& io = {}) {
  const stdfs::path ws(cfg.config.workspace);
  const stdfs::path dir = io.alone_out ? *io.alone_out : ws / def.folders.front();
  // Forget the previous result first: if this run dies, the stage reads as missing, and no
  // half-written file is ever trusted.
  std::error_code ec;
  stdfs::remove(dir / kManifestName, ec);
  if (io.alone_out) {
    fs::ensure_dir(dir);
    fs::require_writable(dir);
  } else {
    for (const auto& folder : def.folders) {
      stdfs::remove_all(ws / folder, ec);
      fs::ensure_dir(ws / folder);
      fs::require_writable(ws / folder);
    }
  }
  StageContext ctx(cfg, def, io, {def.name, key.fingerprint(), key.settings});
  const ProgressScope progress(def.name);
  release_free_memory();  // what earlier stages freed, so that this one's peak is its own
  reset_peak_memory();
  const Stopwatch clock;
  with_context("running stage '" + def.name + "'", [&] { def.run(ctx); });
  Manifest m;
  m.stage = def.name;
  m.version = kVersion;
  m.fingerprint = key.fingerprint();
  m.settings = key.settings;
  m.external_inputs = key.external_inputs;
  m.upstream = key.upstream;
  for (const auto& rel : ctx.outputs()) m.outputs[rel] = hash_file_or_absent(ctx.root() / rel);
  for (const auto& [rel, hash] : m.outputs)
    if (hash == "absent") throw_internal("stage '" + def.name + "' registered output " + rel + " but did not write it");
  m.wall_time_s = clock.seconds();
  m.peak_memory_bytes = peak_memory_bytes();
  m.finished_at = utc_now_iso8601();
  m.report = ctx.report;
  write_manifest(dir, m);
  std::ostringstream os;
  os << "done in " << std::fixed << std::setprecision(1) << m.wall_time_s << " s, peak memory "
     << human_bytes(m.peak_memory_bytes);
  note(def.name, os.str());
  return ctx.outcome;
}

}  // namespace

StageKey stage_key(const LoadedConfig& cfg, const StageDef& def, const StageIo& io) {
  StageKey key;
  key.stage = def.name;
  key.settings = schema().settings_for_stage(cfg.config, def.name);
  for (const auto& p : def.external_inputs(cfg)) key.external_inputs[p.string()] = hash_file_or_absent(p);
  // Files given in place of upstream artifacts are inputs from outside, like the config's own.
  for (const auto& [rel, p] : io.given) key.external_inputs[p.string()] = hash_file_or_absent(p);
  if (io.alone_out) return key;
  const stdfs::path ws(cfg.config.workspace);
  for (const auto& up : def.upstream) {
    const StageDef& u = find_stage(up);
    if (!u.enabled(cfg)) continue;
    const auto m = read_manifest(ws / u.folders.front());
    key.upstream[up] = m ? m->fingerprint : "missing";
  }
  return key;
}

RunSummary run(const LoadedConfig& cfg, const RunOptions& options) {
  if (options.force && *options.force != "all") find_stage(*options.force);
  if (options.until) find_stage(*options.until);
  const ThreadLimit limit(int(cfg.config.threads));
  fs::ensure_dir(cfg.config.workspace);
  if (!options.dry_run) prepare_workspace(cfg);
  RunSummary summary;
  bool forcing = options.force && *options.force == "all";
  for (const StageDef* def : active_stages(cfg)) {
    if (options.force && def->name == *options.force) forcing = true;
    const StageKey key = stage_key(cfg, *def);
    const Freshness f =
        check(read_manifest(stdfs::path(cfg.config.workspace) / def->folders.front()), key, cfg.config.workspace);
    for (const auto& up : def->upstream) {
      if (std::find(summary.ran.begin(), summary.ran.end(), up) != summary.ran.end()) forcing = true;
    }
    if (f.state == State::fresh && !forcing) {
      note(def->name, "fresh, skipped");
      summary.skipped.push_back(def->name);
    } else {
      note(def->name, forcing && f.state == State::fresh ? "forced" : state_name(f.state) + ": " + f.reasons.front());
      if (!options.dry_run) {
        const ExitCode code = execute(cfg, *def, key);
        if (summary.code == ExitCode::ok) summary.code = code;
      }
      summary.ran.push_back(def->name);
    }
    if (options.until && def->name == *options.until) break;
  }
  return summary;
}

ExitCode run_stage(const LoadedConfig& cfg, const std::string& name, const StageIo& io) {
  const StageDef& def = find_stage(name);
  const ThreadLimit limit(int(cfg.config.threads));
  if (io.alone_out) {
    fs::ensure_dir(*io.alone_out);
    fs::lock_workspace(*io.alone_out, program_invocation_short_name);
    return execute(cfg, def, stage_key(cfg, def, io), io);
  }
  if (!def.enabled(cfg)) throw_usage("stage '" + name + "' does not apply to this config's input");
  const stdfs::path ws(cfg.config.workspace);
  if (!io.upstream_unchecked)
    for (const auto& up : def.upstream) {
      const StageDef& u = find_stage(up);
      if (u.enabled(cfg) && !read_manifest(ws / u.folders.front()))
        throw_usage("workspace '" + ws.string() + "' has no completed '" + up + "' stage; run 'lungplan run' first");
    }
  fs::ensure_dir(ws);
  prepare_workspace(cfg);
  return execute(cfg, def, stage_key(cfg, def, io), io);
}

void status(const LoadedConfig& cfg, std::ostream& out) {
  const stdfs::path ws(cfg.config.workspace);
  out << "workspace " << ws.string() << "\n";
  std::map<std::string, State> states;
  for (const StageDef* def : active_stages(cfg)) {
    const auto manifest = read_manifest(ws / def->folders.front());
    Freshness f = check(manifest, stage_key(cfg, *def), ws);
    for (const auto& up : def->upstream) {
      const auto it = states.find(up);
      if (it != states.end() && it->second != State::fresh && f.state == State::fresh) {
        f.state = State::stale;
        f.reasons.push_back("upstream stage '" + up + "' is " + state_name(it->second));
      }
    }
    states[def->name] = f.state;
    out << "\n" << def->name << ": " << state_name(f.state) << "\n";
    for (const auto& r : f.reasons) out << "  because " << r << "\n";
    std::vector<std::string> artifacts;
    if (manifest) {
      for (const auto& [rel, hash] : manifest->outputs) artifacts.push_back(rel);
    } else {
      for (const auto& a : def->expected_outputs) artifacts.push_back(a.rel());
    }
    for (const auto& rel : artifacts) {
      std::string st = state_name(f.state);
      if (manifest) {
        const std::string now = hash_file_or_absent(ws / rel);
        if (now == "absent")
          st = "missing";
        else if (now != manifest->outputs.at(rel))
          st = "stale (modified)";
      } else if (hash_file_or_absent(ws / rel) != "absent") {
        st = "stale (no manifest: an interrupted or foreign run)";
      }
      out << "  " << std::left << std::setw(44) << rel << " " << st << "\n";
    }
  }
}

}  // namespace lungplan::pipeline
