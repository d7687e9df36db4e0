#include "pipeline/driver.hpp"

#include <errno.h>
#include <fcntl.h>
#include <unistd.h>

#include <algorithm>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <iomanip>
#include <mutex>
#include <set>
#include <sstream>

#include <stdio.h>

#include "core/error.hpp"
#include "core/fs.hpp"
#include "core/io.hpp"
#include "core/memory.hpp"
#include "core/parallel.hpp"
#include "core/progress.hpp"
#include "core/version.hpp"
#include "pipeline/stages.hpp"

namespace lungplan::pipeline {

namespace stdfs = std::filesystem;

namespace {

// Where a stage swapped in whole (StageIo::swapped_in) is written first: beside its folder, on the
// same file system, so that one rename puts it in place.
constexpr std::string_view kSwapPrefix = ".tmp-commit-";

stdfs::path swap_root(const stdfs::path& ws, const std::string& stage) {
  return ws / (std::string(kSwapPrefix) + stage + "-" + std::to_string(::getpid()));
}

}  // namespace

StageContext::StageContext(const LoadedConfig& c, const StageDef& def, StageIo io, Provenance provenance)
    : cfg(c),
      def_(def),
      io_(std::move(io)),
      ws_(c.config.workspace),
      root_(io_.alone_out    ? *io_.alone_out
            : io_.swapped_in ? swap_root(ws_.root(), def.name)
                             : ws_.root()),
      provenance_(std::move(provenance)) {}

const std::string& StageContext::stage() const { return def_.name; }

stdfs::path StageContext::folder(std::string_view f) const {
  if (io_.swapped_in) return root_ / f;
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
    auto table = make_stages();
    // Every parameter's stages are the table's: a typo would silently leave the parameter out of
    // that stage's fingerprint.
    for (const auto& spec : schema().specs())
      for (const auto& stage : spec.stages)
        if (std::none_of(table.begin(), table.end(), [&](const StageDef& d) { return d.name == stage; }))
          throw_internal("parameter " + spec.key + " names stage '" + stage + "', which does not exist");
    return table;
  }();
  return all;
}

json stage_table() {
  json out = {{"stages", json::array()}};
  for (const auto& def : stages()) {
    json folders = json::array(), outputs = json::array();
    for (const auto f : def.folders) folders.push_back(std::string(f));
    for (const auto& a : def.expected_outputs) outputs.push_back(a.rel());
    out["stages"].push_back({{"name", def.name},
                             {"algorithm", def.algorithm},
                             {"folders", folders},
                             {"upstream", def.upstream},
                             {"outputs", outputs}});
  }
  return out;
}

const StageDef& find_stage(const std::string& name) {
  std::string names;
  for (const auto& s : stages()) {
    if (s.name == name) return s;
    names += (names.empty() ? "" : ", ") + s.name;
  }
  throw_usage("unknown stage '" + name + "'; the stages are " + names);
}

bool depends_on_robot(const StageDef& def) {
  for (const auto& spec : schema().specs())
    if (spec.key.rfind("robot.", 0) == 0 && std::count(spec.stages.begin(), spec.stages.end(), def.name)) return true;
  return false;
}

void seed_robot_independent(const stdfs::path& from, const stdfs::path& to) {
  for (const auto& def : stages()) {
    if (depends_on_robot(def) || !read_manifest(from / def.folders.front())) continue;
    if (std::any_of(def.folders.begin(), def.folders.end(), [&](std::string_view f) { return stdfs::exists(to / f); }))
      continue;
    for (const auto f : def.folders) {
      if (!stdfs::exists(from / f)) continue;
      const stdfs::path dst = to / f, part = to / (std::string(f) + ".seed");
      with_context("copying " + (from / f).string() + " to " + dst.string(), [&] {
        stdfs::remove_all(part);
        fs::ensure_dir(dst.parent_path());
        stdfs::copy(from / f, part, stdfs::copy_options::recursive | stdfs::copy_options::copy_symlinks);
        stdfs::rename(part, dst);
      });
    }
  }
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

// ---- What a stage may delete -------------------------------------------------------------------
// A stage clears its folders before it runs, but only of the files it owns (its last manifest's
// outputs, or its journal's when a run died) and of lungplan's temporaries. While it runs, each
// file it commits is listed in its journal first (core/fs.hpp's commit observer), so that a run
// killed midway leaves nothing the next run could take for a user's file.

// The journal of the stage running now in this process (one at a time).
struct Journal {
  std::mutex mutex;
  stdfs::path file, workspace;
  std::vector<stdfs::path> folders;
};
Journal g_journal;

bool lexically_inside(const stdfs::path& p, const stdfs::path& folder) {
  const auto rel = p.lexically_normal().lexically_relative(folder.lexically_normal());
  return !rel.empty() && *rel.begin() != "..";
}

void journal_commit(const stdfs::path& final_path) {
  const std::lock_guard<std::mutex> lock(g_journal.mutex);
  if (g_journal.file.empty()) return;
  const stdfs::path p = stdfs::absolute(final_path);
  for (const auto& folder : g_journal.folders)
    if (lexically_inside(p, folder)) {
      std::ofstream(g_journal.file, std::ios::app)
          << p.lexically_normal().lexically_relative(g_journal.workspace).generic_string() << "\n";
      return;
    }
}

// While it lives, every file committed into the stage's folders is listed in its journal, which
// starts with the files the stage owned before. finish() (after the manifest is written) removes
// the journal; a stage that fails keeps it while any file it lists is still there.
class JournalScope {
 public:
  JournalScope(const stdfs::path& ws, const StageDef& def, const std::vector<std::string>& owned) {
    const std::lock_guard<std::mutex> lock(g_journal.mutex);
    g_journal.workspace = stdfs::absolute(ws).lexically_normal();
    g_journal.folders.clear();
    for (const auto f : def.folders) g_journal.folders.push_back(g_journal.workspace / f);
    g_journal.file = g_journal.folders.front() / kJournalName;
    std::string text = "# lungplan: the files stage '" + def.name + "' owns while it runs\n";
    for (const auto& rel : owned) text += rel + "\n";
    fs::write_text_atomic(g_journal.file, text);
    fs::set_commit_observer(journal_commit);
  }
  ~JournalScope() {
    fs::set_commit_observer(nullptr);
    const std::lock_guard<std::mutex> lock(g_journal.mutex);
    std::error_code ec;
    if (!finished_) {
      bool any = false;
      for (const auto& rel : owned_files(g_journal.workspace, g_journal.folders.front()))
        any = any || stdfs::exists(g_journal.workspace / rel, ec);
      if (any) {
        g_journal.file.clear();
        return;
      }
    }
    stdfs::remove(g_journal.file, ec);
    g_journal.file.clear();
  }
  JournalScope(const JournalScope&) = delete;
  JournalScope& operator=(const JournalScope&) = delete;
  void finish() { finished_ = true; }

 private:
  bool finished_ = false;
};

std::vector<std::string> folder_names(const StageDef& def) { return {def.folders.begin(), def.folders.end()}; }

// Why running a stage now would lose something of the user's, or empty: files in its folders that
// lungplan did not write; outputs edited by hand (adopted or not) that it would overwrite, unless
// the user forced the stage.
std::vector<std::string> unsafe_to_clear(const LoadedConfig& cfg, const StageDef& def, const Freshness& f,
                                         bool forced) {
  const stdfs::path ws(cfg.config.workspace);
  std::vector<std::string> out;
  const auto foreign = foreign_files(ws, folder_names(def), owned_files(ws, ws / def.folders.front()));
  if (!foreign.empty()) {
    std::string text = "stage '" + def.name + "' clears its folders before it runs, and they hold " +
                       std::to_string(foreign.size()) + " file(s) lungplan did not write:";
    for (std::size_t i = 0; i < foreign.size() && i < 10; ++i) text += "\n    " + (ws / foreign[i]).string();
    if (foreign.size() > 10) text += "\n    ... and " + std::to_string(foreign.size() - 10) + " more";
    text += "\n  move them out of the workspace, or choose another workspace (the config's 'workspace')";
    out.push_back(text);
  }
  if (forced) return out;
  for (const auto& rel : f.edited)
    out.push_back("stage '" + def.name + "' would overwrite " + (ws / rel).string() +
                  ", which was edited by hand since the stage wrote it:\n  keep the edit with 'lungplan adopt " +
                  (ws / rel).string() + "' (the stages after it then build on it), or recompute it with --force " +
                  def.name);
  if (!f.adopted.empty() && f.state != State::fresh) {
    std::string text = "stage '" + def.name + "' must run again (" + f.reasons.front() +
                       ") but would overwrite what was edited by hand and adopted:";
    for (const auto& rel : f.adopted) text += " " + (ws / rel).string();
    text += "\n  recompute it anyway with --force " + def.name + ", or undo the change that made it stale";
    out.push_back(text);
  }
  return out;
}

[[noreturn]] void refuse(const std::vector<std::string>& problems) {
  std::string text = "nothing was run, so that nothing of yours is lost:";
  for (const auto& p : problems) text += "\n  " + p;
  throw_usage(text);
}

// Deletes what the stage owns in its folders (and lungplan's temporaries there), leaving
// everything else; then makes sure the folders exist and can be written.
void clear_owned(const stdfs::path& ws, const StageDef& def, const std::vector<std::string>& owned) {
  std::error_code ec;
  for (const auto& rel : owned)
    for (const auto f : def.folders)
      if (lexically_inside(ws / rel, ws / f)) {
        stdfs::remove(ws / rel, ec);
        break;
      }
  for (const auto f : def.folders) {
    const stdfs::path dir = ws / f;
    std::vector<stdfs::path> temps;
    for (auto it = stdfs::recursive_directory_iterator(dir, ec); !ec && it != stdfs::recursive_directory_iterator();
         it.increment(ec))
      if (it->path().filename().string().rfind(".tmp-", 0) == 0) temps.push_back(it->path());
    for (const auto& t : temps) stdfs::remove_all(t, ec);
    fs::ensure_dir(dir);
    fs::require_writable(dir);
  }
}

// The files adopted in the stages before `def` (transitively upstream), which what it writes is
// built on: the provenance it stamps on every file.
json hand_edits_upstream(const LoadedConfig& cfg, const StageDef& def) {
  const stdfs::path ws(cfg.config.workspace);
  std::set<std::string> seen;
  std::vector<std::string> todo(def.upstream.begin(), def.upstream.end());
  json out = json::array();
  while (!todo.empty()) {
    const std::string name = todo.back();
    todo.pop_back();
    if (!seen.insert(name).second) continue;
    const StageDef& u = find_stage(name);
    if (!u.enabled(cfg)) continue;
    todo.insert(todo.end(), u.upstream.begin(), u.upstream.end());
    if (const auto m = read_manifest(ws / u.folders.front()))
      for (const auto& [rel, e] : m->edited_by_hand.items()) {
        json edit{{"file", rel}, {"stage", name}, {"adopted_at", e.value("adopted_at", "")}};
        if (e.contains("derived_from")) edit["rebuilt_from"] = e["derived_from"];
        out.push_back(edit);
      }
  }
  std::sort(out.begin(), out.end(), [](const json& a, const json& b) { return a["file"] < b["file"]; });
  return out;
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

// What a stage swapped in whole left when its process was killed (the new folder not yet swapped
// in, or the old one swapped out): removed under the lock, so that no other process's is.
void remove_unfinished_swaps(const stdfs::path& ws) {
  std::error_code ec;
  std::vector<stdfs::path> left;
  for (const auto& e : stdfs::directory_iterator(ws, ec))
    if (e.path().filename().string().rfind(kSwapPrefix, 0) == 0) left.push_back(e.path());
  for (const auto& p : left) stdfs::remove_all(p, ec);
}

// Before a run writes anything: the lock, and inputs that a stage would clear.
void prepare_workspace(const LoadedConfig& cfg) {
  refuse_inputs_in_stage_folders(cfg);
  check_config_targets(cfg);
  fs::lock_workspace(cfg.config.workspace, program_invocation_short_name);
  remove_unfinished_swaps(cfg.config.workspace);
}

// Puts the stage's folder written at `staged` in place of the workspace's in one rename (the old
// one, if any, is swapped out to `staged` and removed after).
void swap_in(const stdfs::path& staged, const stdfs::path& target) {
  std::error_code ec;
  if (stdfs::exists(target, ec)) {
    if (::renameat2(AT_FDCWD, staged.c_str(), AT_FDCWD, target.c_str(), RENAME_EXCHANGE) != 0)
      throw_internal("cannot swap " + staged.string() + " in for " + target.string() + ": " + std::strerror(errno));
  } else if (::rename(staged.c_str(), target.c_str()) != 0) {
    throw_internal("cannot move " + staged.string() + " to " + target.string() + ": " + std::strerror(errno));
  }
}

ExitCode execute(const LoadedConfig& cfg, const StageDef& def, const StageKey& key, const StageIo& io = {}) {
  const stdfs::path ws(cfg.config.workspace);
  const stdfs::path staged = io.swapped_in ? swap_root(ws, def.name) : stdfs::path();
  const stdfs::path dir = io.alone_out    ? *io.alone_out
                          : io.swapped_in ? staged / def.folders.front()
                                          : ws / def.folders.front();
  std::optional<JournalScope> journal;
  std::error_code ec;
  if (io.swapped_in) {
    if (def.folders.size() != 1)
      throw_internal("stage '" + def.name + "' has several folders: it cannot be swapped in");
    stdfs::remove_all(staged, ec);
    fs::ensure_dir(dir);
    fs::require_writable(dir);
  } else if (io.alone_out) {
    stdfs::remove(dir / kManifestName, ec);
    fs::ensure_dir(dir);
    fs::require_writable(dir);
  } else {
    // The files the stage owns are listed in its journal before the manifest goes, so that a run
    // that dies from here on still knows them. Forgetting the previous result first means a
    // half-written stage reads as missing, and no half-written file is ever trusted.
    const auto owned = owned_files(ws, dir);
    if (const auto foreign = foreign_files(ws, folder_names(def), owned); !foreign.empty())
      refuse(unsafe_to_clear(cfg, def, {}, true));
    journal.emplace(ws, def, owned);
    stdfs::remove(dir / kManifestName, ec);
    clear_owned(ws, def, owned);
  }
  Provenance provenance{def.name, key.fingerprint(), key.settings};
  if (!io.alone_out) provenance.hand_edits = hand_edits_upstream(cfg, def);
  StageContext ctx(cfg, def, io, provenance);
  const ProgressScope progress(def.name);
  release_free_memory();  // what earlier stages freed, so that this one's peak is its own
  reset_peak_memory();
  const Stopwatch clock;
  // A stage swapped in whole that fails leaves nothing: its folder was never in place.
  struct Unstaged {
    const stdfs::path& staged;
    bool done = false;
    ~Unstaged() {
      std::error_code e;
      if (!done && !staged.empty()) stdfs::remove_all(staged, e);
    }
  } unstaged{staged};
  with_context("running stage '" + def.name + "'", [&] { def.run(ctx); });
  Manifest m;
  m.stage = def.name;
  m.version = kVersion;
  m.algorithm = def.algorithm;
  m.fingerprint = key.fingerprint();
  m.settings = key.settings;
  m.external_inputs = key.external_inputs;
  m.upstream = key.upstream;
  m.upstream_outputs = key.upstream_outputs;
  for (const auto& rel : ctx.outputs()) m.outputs[rel] = hash_file_or_absent(ctx.root() / rel);
  for (const auto& [rel, hash] : m.outputs)
    if (hash == "absent") throw_internal("stage '" + def.name + "' registered output " + rel + " but did not write it");
  m.wall_time_s = clock.seconds();
  m.peak_memory_bytes = peak_memory_bytes();
  m.finished_at = utc_now_iso8601();
  m.report = ctx.report;
  if (!provenance.hand_edits.empty()) m.report["built_on_hand_edits"] = provenance.hand_edits;
  write_manifest(dir, m);
  if (journal) journal->finish();
  if (io.swapped_in) {
    swap_in(dir, ws / def.folders.front());
    stdfs::remove_all(staged, ec);
    unstaged.done = true;
  }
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
  key.algorithm = def.algorithm;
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
    if (!m) continue;
    key.upstream_outputs[up] = m->outputs_digest();
    for (const auto& [rel, edit] : m->edited_by_hand.items()) key.upstream_edits[up].push_back(rel);
  }
  return key;
}

namespace {

// Before a run executes anything: which stages it will run (a stale one, a forced one, and every
// stage after one that runs), and whether any of them would delete a user's file or overwrite a
// hand edit; if so, a usage error listing each.
void check_nothing_is_lost(const LoadedConfig& cfg, const RunOptions& options) {
  const stdfs::path ws(cfg.config.workspace);
  std::vector<std::string> problems, ran;
  bool user_forced = options.force && *options.force == "all", forcing = user_forced;
  for (const StageDef* def : active_stages(cfg)) {
    if (options.force && def->name == *options.force) user_forced = forcing = true;
    for (const auto& up : def->upstream)
      if (std::find(ran.begin(), ran.end(), up) != ran.end()) forcing = true;
    const Freshness f = check(read_manifest(ws / def->folders.front()), stage_key(cfg, *def), ws);
    if (f.state != State::fresh || forcing) {
      ran.push_back(def->name);
      for (auto& p : unsafe_to_clear(cfg, *def, f, user_forced)) problems.push_back(std::move(p));
    }
    if (options.until && def->name == *options.until) break;
  }
  if (!problems.empty()) refuse(problems);
}

}  // namespace

RunSummary run(const LoadedConfig& cfg, const RunOptions& options) {
  if (options.force && *options.force != "all") find_stage(*options.force);
  if (options.until) find_stage(*options.until);
  const ThreadLimit limit(int(cfg.config.threads));
  fs::ensure_dir(cfg.config.workspace);
  if (!options.dry_run) prepare_workspace(cfg);
  check_nothing_is_lost(cfg, options);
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

namespace {

// Runs `def` now in the workspace, whatever its state (`why`: the reason its manifest records), its
// upstream stages present unless `io` says they are not checked.
ExitCode run_now(const LoadedConfig& cfg, const StageDef& def, const StageIo& io, const char* why) {
  const stdfs::path ws(cfg.config.workspace);
  if (!io.upstream_unchecked)
    for (const auto& up : def.upstream) {
      const StageDef& u = find_stage(up);
      if (u.enabled(cfg) && !read_manifest(ws / u.folders.front()))
        throw_usage("workspace '" + ws.string() + "' has no completed '" + up + "' stage; run 'lungplan run' first");
    }
  fs::ensure_dir(ws);
  prepare_workspace(cfg);
  const StageKey key = stage_key(cfg, def, io);
  Freshness f = check(read_manifest(ws / def.folders.front()), key, ws);
  if (f.state == State::fresh) f.state = State::stale;  // it runs whatever its state
  if (f.reasons.empty()) f.reasons.push_back(why);
  if (const auto problems = unsafe_to_clear(cfg, def, f, false); !problems.empty()) refuse(problems);
  return execute(cfg, def, key, io);
}

}  // namespace

ExitCode run_stage(const LoadedConfig& cfg, const std::string& name, const StageIo& io) {
  const StageDef& def = find_stage(name);
  const ThreadLimit limit(int(cfg.config.threads));
  if (io.alone_out) {
    fs::ensure_dir(*io.alone_out);
    fs::lock_workspace(*io.alone_out, program_invocation_short_name);
    return execute(cfg, def, stage_key(cfg, def, io), io);
  }
  if (!def.enabled(cfg)) throw_usage("stage '" + name + "' does not apply to this config's input");
  return run_now(cfg, def, io, "its tool was run");
}

ExitCode run_stage_with(const LoadedConfig& cfg, const std::string& name,
                        const std::function<void(StageContext&)>& body) {
  StageDef def = find_stage(name);
  def.run = body;
  StageIo io;
  io.swapped_in = true;
  return run_now(cfg, def, io, "its results were replaced");
}

namespace {

// One artifact's line of the status: its state ("fresh", "stale", "missing", or "edited": edited
// by hand and not adopted) and what the text form says of it.
json artifact_status(const stdfs::path& ws, const StageDef& def, const std::optional<Manifest>& manifest,
                     const std::string& rel, State stage_state) {
  json a = {{"path", rel}, {"state", state_name(stage_state)}, {"detail", state_name(stage_state)}};
  if (!manifest) {
    if (hash_file_or_absent(ws / rel) != "absent")
      a.update({{"state", "stale"}, {"detail", "stale (no manifest: an interrupted or foreign run)"}});
    return a;
  }
  const std::string now = hash_file_or_absent(ws / rel);
  if (now == "absent") {
    a.update({{"state", "missing"}, {"detail", "missing"}});
  } else if (now != manifest->outputs.at(rel)) {
    a.update({{"state", "edited"},
              {"detail", "edited by hand, not adopted ('lungplan adopt " + (ws / rel).string() +
                             "' keeps it, --force " + def.name + " recomputes it)"}});
  } else if (manifest->edited_by_hand.contains(rel)) {
    const json& e = manifest->edited_by_hand[rel];
    a["adopted_at"] = e.value("adopted_at", "");
    a["detail"] = a["detail"].get<std::string>() +
                  (e.contains("derived_from") ? " (rebuilt from the hand edits, " : " (edited by hand, adopted ") +
                  e.value("adopted_at", "") + ")";
  }
  return a;
}

}  // namespace

json status_report(const LoadedConfig& cfg) {
  const stdfs::path ws(cfg.config.workspace);
  json report = {{"workspace", ws.string()}, {"stages", json::array()}};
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
    std::vector<std::string> rels;
    if (manifest) {
      for (const auto& [rel, hash] : manifest->outputs) rels.push_back(rel);
    } else {
      for (const auto& a : def->expected_outputs) rels.push_back(a.rel());
    }
    json artifacts = json::array();
    for (const auto& rel : rels) artifacts.push_back(artifact_status(ws, *def, manifest, rel, f.state));
    report["stages"].push_back(
        {{"name", def->name}, {"state", state_name(f.state)}, {"reasons", f.reasons}, {"artifacts", artifacts}});
  }
  return report;
}

void status(const LoadedConfig& cfg, std::ostream& out) {
  const json report = status_report(cfg);
  out << "workspace " << report["workspace"].get<std::string>() << "\n";
  for (const auto& st : report["stages"]) {
    out << "\n" << st["name"].get<std::string>() << ": " << st["state"].get<std::string>() << "\n";
    for (const auto& r : st["reasons"]) out << "  because " << r.get<std::string>() << "\n";
    for (const auto& a : st["artifacts"])
      out << "  " << std::left << std::setw(44) << a["path"].get<std::string>() << " " << a["detail"].get<std::string>()
          << "\n";
  }
}

namespace {

// The workspace and stage whose manifest lists `file` among its outputs: the nearest folder above
// the file holding a stage folder whose manifest does.
struct Owner {
  stdfs::path workspace;
  const StageDef* def = nullptr;
  std::string rel;
};

Owner owner_of(const stdfs::path& file) {
  const stdfs::path abs = stdfs::absolute(file).lexically_normal();
  for (stdfs::path dir = abs.parent_path(); !dir.empty(); dir = dir.parent_path()) {
    const std::string rel = abs.lexically_relative(dir).generic_string();
    for (const auto& def : stages())
      if (const auto m = read_manifest(dir / def.folders.front()); m && m->outputs.count(rel)) return {dir, &def, rel};
    if (dir == dir.root_path()) break;
  }
  throw_usage("'" + file.string() +
              "' is not an artifact of a lungplan workspace (no stage's manifest above it lists it); adopt takes the "
              "files of a workspace's stage folders, e.g. WORKSPACE/segmentation/airways.nii.gz");
}

// The stages that read `name`'s outputs, directly or through others, in run order.
std::vector<std::string> stages_after(const std::string& name) {
  std::set<std::string> after{name};
  std::vector<std::string> out;
  for (const auto& def : stages())
    for (const auto& up : def.upstream)
      if (after.count(up) && !after.count(def.name)) {
        after.insert(def.name);
        out.push_back(def.name);
      }
  return out;
}

// An edited file must still read as what it replaces: a volume on the grid of the stage's other
// volumes, a JSON document. An input error naming the file otherwise.
void check_edit_readable(const stdfs::path& ws, const Manifest& m, const std::string& rel) {
  const stdfs::path file = ws / rel;
  const auto ends = [&](const std::string& x) {
    return rel.size() >= x.size() && rel.rfind(x) == rel.size() - x.size();
  };
  if (ends(".json")) {
    with_context("reading the edited '" + file.string() + "'", [&] { (void)read_json_file(file); });
    return;
  }
  if (!ends(".nii.gz") && !ends(".nii")) return;
  const Grid edited = io::read_grid(file);
  for (const auto& [other, hash] : m.outputs) {
    if (other == rel || m.edited_by_hand.contains(other) ||
        !(other.size() > 7 && other.rfind(".nii.gz") == other.size() - 7))
      continue;
    const Grid g = io::read_grid(ws / other);
    if (!g.same_as(edited))
      throw_input("the edited '" + file.string() + "' is not on the grid of " + (ws / other).string() + " (" +
                  edited.describe() + " against " + g.describe() + "); save it on the volume it was loaded with");
    break;
  }
  (void)with_context("reading the edited '" + file.string() + "'", [&] { return io::read_mask(file); });
}

}  // namespace

void adopt(const std::vector<stdfs::path>& files, std::ostream& out) {
  // Group the files by workspace and stage, checking each before anything is recorded.
  std::map<std::pair<std::string, std::string>, std::vector<std::string>> groups;
  std::map<std::string, const StageDef*> defs;
  for (const auto& f : files) {
    std::error_code ec;
    if (!stdfs::is_regular_file(f, ec)) throw_input("'" + f.string() + "': no such file");
    const Owner o = owner_of(f);
    groups[{o.workspace.string(), o.def->name}].push_back(o.rel);
    defs[o.def->name] = o.def;
  }
  for (const auto& [key, rels] : groups) {
    const stdfs::path ws(key.first);
    const StageDef& def = *defs[key.second];
    fs::lock_workspace(ws, "lungplan adopt");
    const stdfs::path dir = ws / def.folders.front();
    Manifest m = *read_manifest(dir);
    const std::string now = utc_now_iso8601();
    std::vector<std::string> edited;
    for (const auto& rel : rels) {
      const std::string hash = hash_file_or_absent(ws / rel);
      if (hash == m.outputs.at(rel)) {
        out << "lungplan adopt: " << (ws / rel).string()
            << (m.edited_by_hand.contains(rel) ? " is adopted already\n"
                                               : " is as stage '" + def.name + "' wrote it\n");
        continue;
      }
      check_edit_readable(ws, m, rel);
      const std::string previous = m.edited_by_hand.contains(rel)
                                       ? m.edited_by_hand[rel].value("previous_hash", m.outputs.at(rel))
                                       : m.outputs.at(rel);
      m.edited_by_hand[rel] = {{"hash", hash}, {"previous_hash", previous}, {"adopted_at", now}};
      m.outputs[rel] = hash;
      edited.push_back(rel);
      out << "lungplan adopt: " << (ws / rel).string() << " edited by hand, adopted into stage '" << def.name << "'\n";
    }
    if (edited.empty()) continue;
    if (def.rederive) {
      Provenance p{def.name, m.fingerprint, m.settings};
      for (const auto& rel : def.rederive(Workspace(ws), edited, p)) {
        const std::string previous = m.edited_by_hand.contains(rel)
                                         ? m.edited_by_hand[rel].value("previous_hash", m.outputs[rel])
                                         : m.outputs[rel];
        m.outputs[rel] = hash_file_or_absent(ws / rel);
        m.edited_by_hand[rel] = {
            {"hash", m.outputs[rel]}, {"previous_hash", previous}, {"adopted_at", now}, {"derived_from", edited}};
        out << "lungplan adopt: " << (ws / rel).string() << " rebuilt from the edit\n";
      }
    }
    write_manifest(dir, m);
    const auto after = stages_after(def.name);
    if (!after.empty()) {
      out << "lungplan adopt: stale now, and built on the edit at the next 'lungplan run':";
      for (const auto& a : after) out << " " << a;
      out << "\n";
    }
  }
}

}  // namespace lungplan::pipeline
