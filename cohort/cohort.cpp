#include "cohort/cohort.hpp"

#include <algorithm>
#include <cstdlib>
#include <set>
#include <sstream>
#include <thread>

#include "core/error.hpp"
#include "core/fs.hpp"
#include "core/version.hpp"
#include "pipeline/driver.hpp"
#include "planner/targets.hpp"

namespace lungplan::cohort {

namespace stdfs = std::filesystem;

namespace {

// The run-config sections a cohort shares between its scans; the rest of a run config (the
// workspace, the input, the targets, the threads) the cohort sets per scan and job.
const std::vector<std::string> kShared = {"planner", "robot", "segmentation", "skeleton", "reach"};
const std::vector<std::string> kListKeys = {"scans", "robots"};

std::string where_in(const std::string& file, const YAML::Node& n) { return config::yaml_location(file, n.Mark()); }

// Unknown keys of a mapping, with a did-you-mean over the known ones.
void check_keys(const YAML::Node& map, const std::vector<std::string>& known, const std::string& file,
                const std::string& what) {
  if (!map.IsMap()) throw_usage(where_in(file, map) + ": " + what + " must be a mapping of keys to values");
  for (const auto& kv : map) {
    const std::string k = kv.first.Scalar();
    if (std::find(known.begin(), known.end(), k) != known.end()) continue;
    const std::string near = config::did_you_mean(k, known);
    throw_usage(where_in(file, kv.first) + ": unknown key '" + k + "' in " + what +
                (near.empty() ? "" : "; did you mean '" + near + "'?"));
  }
}

void check_input_files(const Scan& s) {
  const auto& sc = pipeline::schema();
  pipeline::input_mode(s.run, s.given, s.where, true);
  for (const auto& spec : sc.specs()) {
    if (spec.kind != config::Kind::path || spec.key.rfind("input.", 0) != 0 || !s.given.keys.count(spec.key)) continue;
    const json v = sc.get(s.run, spec.key);
    std::error_code ec;
    if (v.is_string() && !stdfs::exists(v.get<std::string>(), ec))
      throw_usage(s.where + ": " + spec.key + ": no such file or folder '" + v.get<std::string>() + "'");
  }
}

ScanTargets read_targets(const YAML::Node& node, const Scan& s, const std::string& file, const stdfs::path& dir,
                         double default_spacing) {
  check_keys(node, {"file", "frame", "nodules", "atlas"}, file, s.where + ", targets");
  ScanTargets t;
  const int kinds = int(bool(node["file"])) + int(bool(node["nodules"])) + int(bool(node["atlas"]));
  if (kinds != 1)
    throw_usage(where_in(file, node) + ": " + s.where + ": targets gives exactly one of file, nodules and atlas");
  if (node["frame"] && !node["file"])
    throw_usage(where_in(file, node["frame"]) + ": " + s.where + ": targets.frame is for targets.file");
  if (node["file"]) {
    t.kind = TargetKind::file;
    t.file = stdfs::absolute(dir / node["file"].as<std::string>()).lexically_normal().string();
    if (node["frame"])  // read as a run config's targets.frame is
      t.frame = config::convert(*pipeline::schema().find("targets.frame"), node["frame"],
                                where_in(file, node["frame"]) + ": " + s.where + ", key 'targets.frame'", dir)
                    .get<Frame>();
    if (!stdfs::is_regular_file(t.file)) throw_usage(s.where + ": targets.file: no such file '" + t.file + "'");
    std::vector<planner::Target> list;
    try {
      list = planner::read_targets_csv(t.file, t.frame);
    } catch (const Error& e) {
      throw_usage(s.where + ": targets.file: " + e.full_message());
    }
    if (list.empty())
      throw_usage(s.where + ": targets.file '" + t.file + "' holds no targets: the target list is empty");
    t.count = list.size();
  } else if (node["nodules"]) {
    t.kind = TargetKind::nodules;
    if (!node["nodules"].IsScalar() || node["nodules"].as<std::string>() != "true")
      throw_usage(where_in(file, node["nodules"]) + ": " + s.where + ": targets.nodules is 'true' or absent");
    if (!s.run.input.masks.nodules && !s.given.keys.count("input.phantom"))
      throw_usage(s.where +
                  ": targets.nodules needs input.masks.nodules (or the phantom's nodules): the target list "
                  "is empty");
  } else {
    t.kind = TargetKind::atlas;
    t.spacing_mm = default_spacing;
    const YAML::Node a = node["atlas"];
    if (!a.IsNull()) {
      check_keys(a, {"spacing_mm"}, file, s.where + ", targets.atlas");
      if (a["spacing_mm"]) {
        try {
          t.spacing_mm = a["spacing_mm"].as<double>();
        } catch (const YAML::Exception&) {
          throw_usage(where_in(file, a["spacing_mm"]) + ": " + s.where + ": targets.atlas.spacing_mm must be a number");
        }
      }
    }
    if (!(t.spacing_mm >= 2 && t.spacing_mm <= 50))
      throw_usage(where_in(file, a) + ": " + s.where + ": targets.atlas.spacing_mm must lie in [2, 50] mm");
  }
  return t;
}

Scan read_scan(const YAML::Node& item, std::size_t i, const YAML::Node& shared, const Cohort& c) {
  const std::string file = c.file.string();
  Scan s;
  s.where = "cohort '" + file + "', scans[" + std::to_string(i) + "]";
  check_keys(item, {"id", "input", "targets"}, file, s.where);
  if (!item["id"] || !item["id"].IsScalar()) throw_usage(where_in(file, item) + ": " + s.where + " needs an id");
  s.id = item["id"].Scalar();
  s.where += " (id " + s.id + ")";
  pipeline::check_folder_name(s.id, s.where, "the scan id");  // it names folders and Snakemake wildcards
  if (!item["input"]) throw_usage(where_in(file, item) + ": " + s.where + " needs an input");
  if (!item["targets"]) throw_usage(where_in(file, item) + ": " + s.where + " needs targets");
  YAML::Node run(YAML::NodeType::Map);
  run["input"] = item["input"];
  for (const auto& kv : shared) run[kv.first.Scalar()] = kv.second;
  with_context("reading " + s.where,
               [&] { pipeline::schema().apply_yaml(s.run, run, file, c.file.parent_path(), s.given); });
  check_input_files(s);
  if (planner::plans_from_given_start(s.run.planner.planner))
    throw_usage(s.where + ": planner.planner " + json(s.run.planner.planner).get<std::string>() +
                " plans from one start pose; a cohort plans all three stages");
  s.targets = read_targets(item["targets"], s, file, c.file.parent_path(), c.settings.atlas_spacing_mm);
  return s;
}

void read_robots(const YAML::Node& robots, Cohort& c) {
  if (!robots) {
    c.robots.push_back({"paper", YAML::Node(YAML::NodeType::Map), c.scans.front().run.robot});
    return;
  }
  c.robots = pipeline::read_robot_variants(robots, c.scans.front().run, c.file, "cohort '" + c.file.string() + "'");
}

void set_nested(json& root, const std::string& key, const json& value) {
  json* at = &root;
  std::size_t start = 0;
  for (std::size_t dot; (dot = key.find('.', start)) != std::string::npos; start = dot + 1) {
    json& next = (*at)[key.substr(start, dot - start)];
    if (!next.is_object()) next = json::object();
    at = &next;
  }
  (*at)[key.substr(start)] = value;
}

void write_if_changed(const stdfs::path& path, const std::string& text) {
  std::error_code ec;
  if (stdfs::is_regular_file(path, ec) && fs::read_text(path) == text) return;
  fs::write_text_atomic(path, text);
}

}  // namespace

const config::Schema<Settings>& schema() {
  static const config::Schema<Settings> s = [] {
    config::Schema<Settings> t;
    using config::Kind;
    t.add(
        {.key = "output",
         .help = "Folder the cohort writes: a workspace per scan and robot, the report",
         .kind = Kind::path},
        [](Settings & c) -> auto& { return c.output; });
    t.add(
        {.key = "shard_size",
         .help = "Targets per planning job (a Snakemake job, a Slurm job)",
         .min = 1,
         .max = 100000},
        [](Settings & c) -> auto& { return c.shard_size; });
    t.add(
        {.key = "threads_per_job",
         .help = "Planner threads in each planning job; 1 with planner.seed and planner.iteration_limit replays "
                 "a cohort exactly, locally or on Slurm",
         .min = 1,
         .max = 256},
        [](Settings & c) -> auto& { return c.threads_per_job; });
    t.add(
        {.key = "atlas_spacing_mm",
         .help = "Grid spacing of a scan's `targets: {atlas: {}}` that gives none",
         .unit = "mm",
         .min = 2,
         .max = 50},
        [](Settings & c) -> auto& { return c.atlas_spacing_mm; });
    return t;
  }();
  return s;
}

std::string markdown_reference() {
  std::string md =
      "\n# Cohort configuration (`lungplan cohort CONFIG`)\n\n"
      "A cohort config (docs/cohort.md) has the keys below, a list `scans` (each `id`, `input` as in a run config, "
      "and `targets`: one of `{file: CSV, frame: LPS|RAS}`, `{nodules: true}`, `{atlas: {spacing_mm: MM}}`), a "
      "mapping `robots` (each variant's name to its `robot.*` keys; the paper's robot alone when absent), and the "
      "run sections it shares between its scans: `planner`, `robot`, `segmentation`, `skeleton` and `reach`, with "
      "the keys above. Paths are relative to the cohort file's folder.\n\n"
      "| key | type | meaning |\n| --- | --- | --- |\n";
  for (const auto& spec : schema().specs())
    md += "| `" + spec.key + "` | " + config::describe(spec) + " | " + spec.help + " |\n";
  return md;
}

Cohort load(const stdfs::path& path) {
  Cohort c;
  c.file = stdfs::absolute(path).lexically_normal();
  const std::string file = path.string();
  const YAML::Node doc = config::load_yaml_file(c.file);
  std::vector<std::string> known = kShared;
  known.insert(known.end(), kListKeys.begin(), kListKeys.end());
  for (const auto& s : schema().specs()) known.push_back(s.key);
  check_keys(doc, known, file, "the cohort config");
  YAML::Node own(YAML::NodeType::Map), shared(YAML::NodeType::Map);
  for (const auto& kv : doc) {
    const std::string k = kv.first.Scalar();
    if (std::find(kShared.begin(), kShared.end(), k) != kShared.end())
      shared[k] = kv.second;
    else if (std::find(kListKeys.begin(), kListKeys.end(), k) == kListKeys.end())
      own[k] = kv.second;
  }
  config::GivenKeys prov;
  schema().apply_yaml(c.settings, own, file, c.file.parent_path(), prov);
  if (!prov.keys.count("output")) throw_usage("cohort '" + file + "': key 'output' is required");
  c.output = stdfs::absolute(c.settings.output).lexically_normal();
  const YAML::Node scans = doc["scans"];
  if (!scans || !scans.IsSequence() || scans.size() == 0)
    throw_usage("cohort '" + file + "': 'scans' must list at least one scan");
  for (std::size_t i = 0; i < scans.size(); ++i) {
    c.scans.push_back(read_scan(scans[i], i, shared, c));
    for (std::size_t j = 0; j + 1 < c.scans.size(); ++j)
      if (c.scans[j].id == c.scans.back().id) throw_usage(c.scans.back().where + ": the id is given twice");
  }
  read_robots(doc["robots"], c);
  validate_jobs(c);
  return c;
}

namespace {

// One job's config: the scan's, the robot variant's keys over it, its workspace and threads.
pipeline::Config job_config(const Cohort& c, const Scan& scan, const Robot& robot, config::GivenKeys& given) {
  pipeline::Config cfg = scan.run;
  given = scan.given;
  YAML::Node wrap(YAML::NodeType::Map);
  wrap["robot"] = robot.overrides;
  pipeline::schema().apply_yaml(cfg, wrap, c.file.string(), c.file.parent_path(), given);
  cfg.workspace = (c.output / scan.id / robot.name).string();
  cfg.threads = c.settings.threads_per_job;
  given.keys.insert({"workspace", "threads"});
  return cfg;
}

}  // namespace

void validate_jobs(const Cohort& c) {
  for (const auto& s : c.scans)
    for (const auto& r : c.robots) {
      config::GivenKeys given;
      pipeline::schema().validate(job_config(c, s, r, given), s.where + ", robot " + r.name);
    }
}

json run_config(const Cohort& c, const Scan& scan, const Robot& robot) {
  config::GivenKeys given;
  const pipeline::Config cfg = job_config(c, scan, robot, given);
  json out = json::object();
  const auto& sc = pipeline::schema();
  // Sections given without keys (`input: {phantom: {}}`) stay in, as empty mappings.
  for (const auto& k : given.keys)
    if (!sc.find(k) && sc.is_section(k)) set_nested(out, k, json::object());
  for (const auto& spec : sc.specs())
    if (given.keys.count(spec.key)) set_nested(out, spec.key, sc.get(cfg, spec.key));
  return out;
}

// The pipeline's stage table as the Snakefile needs it, taken from pipeline::stages() and the
// schema rather than written out again there: each stage's folders (the first holds its
// manifest), its upstream stages, and whether its results depend on the robot (some robot.* key
// names the stage). The Snakefile's one stage rule runs every stage before plan from it.
json stage_table() {
  json out = json::object();
  const json table = pipeline::stage_table();
  for (const auto& st : table["stages"]) {
    const std::string name = st["name"];
    out[name] = {{"folders", st["folders"]},
                 {"robot", pipeline::depends_on_robot(pipeline::find_stage(name))},
                 {"upstream", st["upstream"]}};
  }
  return out;
}

stdfs::path prepare(const Cohort& c, const stdfs::path& bin_dir, const stdfs::path& workflow_dir) {
  const stdfs::path dir = c.output / ".cohort";
  json wf = {{"format", "lungplan.cohort-workflow/1"},
             {"cohort", c.file.string()},
             {"output", c.output.string()},
             {"bin", bin_dir.string()},
             {"workflow", workflow_dir.string()},
             {"python", "/usr/bin/python3"},
             {"version", kVersion},
             {"shard_size", c.settings.shard_size},
             {"threads_per_job", c.settings.threads_per_job},
             {"robots", json::array()},
             {"stages", stage_table()},
             {"scans", json::object()}};
  double clearance = 0;
  for (const auto& r : c.robots) {
    wf["robots"].push_back(r.name);
    clearance = std::max(clearance, 0.5 * r.robot.needle_diameter_mm);
  }
  for (const auto& s : c.scans) {
    json t = {{"kind", s.targets.kind == TargetKind::file      ? "file"
                       : s.targets.kind == TargetKind::nodules ? "nodules"
                                                               : "atlas"}};
    if (s.targets.kind == TargetKind::file) t.update({{"file", s.targets.file}, {"frame", json(s.targets.frame)}});
    if (s.targets.kind == TargetKind::atlas) t["spacing_mm"] = s.targets.spacing_mm;
    // Atlas targets keep the thickest variant's needle clear of obstacles, so that every
    // variant is asked about the same targets.
    t["clearance_mm"] = clearance;
    wf["scans"][s.id] = {{"targets", t}, {"planner", json(s.run.planner.planner)}};
    for (const auto& r : c.robots) {
      const stdfs::path cfg = dir / "configs" / s.id / (r.name + ".yaml");
      fs::ensure_dir(cfg.parent_path());
      write_if_changed(cfg, "# Written by `lungplan cohort " + c.file.string() + "`: scan " + s.id + ", robot " +
                                r.name + ". Edit the cohort config, not this.\n" + run_config(c, s, r).dump(1) + "\n");
    }
  }
  const stdfs::path out = dir / "workflow.json";
  write_if_changed(out, wf.dump(1) + "\n");
  return out;
}

std::vector<std::string> snakemake_command(const Cohort& c, const stdfs::path& workflow_config,
                                           const stdfs::path& workflow_dir, const Launch& launch) {
  std::vector<std::string> cmd = {
      "snakemake",
      "--snakefile",
      (workflow_dir / "Snakefile").string(),
      "--directory",
      c.output.string(),
      "--configfile",
      workflow_config.string(),
      "--rerun-incomplete",
      "--nolock",  // `lungplan cohort` holds OUTPUT/.lock instead (flock: none is left stale)
      "--show-failed-logs"};
  if (launch.slurm) {
    const std::string py = "/usr/bin/python3 ";
    cmd.insert(cmd.end(), {"--jobs", std::to_string(launch.jobs > 0 ? launch.jobs : 64), "--cluster",
                           py + (workflow_dir / "slurm" / "submit.py").string(), "--cluster-status",
                           py + (workflow_dir / "slurm" / "status.py").string(), "--cluster-cancel", "scancel",
                           "--latency-wait", "30", "--max-status-checks-per-second", "2", "--local-cores", "1"});
  } else {
    const unsigned cores = launch.jobs > 0 ? unsigned(launch.jobs) : std::max(1u, std::thread::hardware_concurrency());
    cmd.insert(cmd.end(), {"--cores", std::to_string(cores)});
  }
  if (launch.dry_run) cmd.push_back("--dry-run");
  return cmd;
}

stdfs::path workflow_dir() {
  if (const char* env = std::getenv("LUNGPLAN_WORKFLOW"); env && *env) return stdfs::absolute(env);
  return stdfs::path(LUNGPLAN_SOURCE_DIR) / "workflow";
}

}  // namespace lungplan::cohort
