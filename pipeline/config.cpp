#include "pipeline/config.hpp"

#include <algorithm>
#include <regex>

#include "core/config.hpp"
#include "core/error.hpp"

namespace lungplan::pipeline {

namespace {

using config::Kind;
using S = std::vector<std::string>;

void declare_top(config::Schema<Config>& s) {
  s.add({.key = "workspace", .help = "Folder this run writes", .kind = Kind::path, .flag = "workspace"},
        LUNGPLAN_SETTING(workspace));
  s.add({.key = "threads",
         .help = "Worker threads, 0 = all cores; one thread and a seed replay a run exactly",
         .min = 0,
         .max = 256,
         .flag = "threads",
         .stages = {"plan"}},
        LUNGPLAN_SETTING(threads));
}

void declare_input(config::Schema<Config>& s) {
  const S seg = {"segmentation"};
  s.add({.key = "input.ct",
         .help = "CT to segment: a DICOM series folder or a .nii/.nii.gz/.nrrd/.mha file",
         .kind = Kind::path,
         .flag = "ct",
         .stages = seg},
        LUNGPLAN_SETTING(input.ct));
  s.add({.key = "input.series",
         .help = "The series of a DICOM folder to read: its Series Instance UID or its description (default: the "
                 "thinnest complete axial CT series, named in the manifest)",
         .flag = "series",
         .stages = seg},
        LUNGPLAN_SETTING(input.series));
  s.add({.key = "input.dicom_resample",
         .help = "Resample a DICOM series with a missing slice or uneven steps onto even steps, with a warning, "
                 "instead of refusing it (exit 3)",
         .flag = "dicom-resample",
         .stages = seg},
        LUNGPLAN_SETTING(input.dicom_resample));
  s.add({.key = "input.masks.airways",
         .help = "Existing airway lumen mask (Med-MPD bronchialTree)",
         .kind = Kind::path,
         .flag = "airways",
         .stages = seg},
        LUNGPLAN_SETTING(input.masks.airways));
  s.add({.key = "input.masks.vessels",
         .help = "Existing large-vessel mask",
         .kind = Kind::path,
         .flag = "vessels",
         .stages = seg},
        LUNGPLAN_SETTING(input.masks.vessels));
  s.add({.key = "input.masks.lung",
         .help = "Existing lung interior mask (Med-MPD pleuralBoundary)",
         .kind = Kind::path,
         .flag = "lung",
         .stages = seg},
        LUNGPLAN_SETTING(input.masks.lung));
  s.add({.key = "input.masks.fissures",
         .help = "Existing fissure mask; lobes are the lung's parts between fissures",
         .kind = Kind::path,
         .flag = "fissures",
         .stages = seg},
        LUNGPLAN_SETTING(input.masks.fissures));
  s.add({.key = "input.masks.lobes",
         .help = "Existing lobe label volume (labels 1 and up)",
         .kind = Kind::path,
         .flag = "lobes",
         .stages = seg},
        LUNGPLAN_SETTING(input.masks.lobes));
  s.add({.key = "input.masks.nodules",
         .help = "Existing nodule mask; each nodule's centre becomes a target",
         .kind = Kind::path,
         .flag = "nodules",
         .stages = seg},
        LUNGPLAN_SETTING(input.masks.nodules));
}

void declare_targets(config::Schema<Config>& s) {
  const S pl = {"plan"};
  s.add({.key = "targets.file",
         .help = "CSV of targets with columns x,y,z and an optional id",
         .kind = Kind::path,
         .flag = "targets",
         .stages = pl},
        LUNGPLAN_SETTING(targets.file));
  s.add({.key = "targets.points", .help = "Targets given inline", .unit = "mm", .stages = pl},
        LUNGPLAN_SETTING(targets.points));
  s.add({.key = "targets.frame", .help = "Frame of the target coordinates", .flag = "frame", .stages = pl},
        LUNGPLAN_SETTING(targets.frame));
}

// The pipeline's own keys (the workspace, the inputs, the targets) and each library's section,
// mounted under its prefix in the order of the reference.
config::Schema<Config> declare_all() {
  config::Schema<Config> s;
  declare_top(s);
  declare_input(s);
  s.mount(
      "input.phantom", phantom::settings_schema(), [](Config & c) -> auto& { return c.input.phantom; });
  declare_targets(s);
  s.mount(
      "robot", robot_schema(), [](Config & c) -> auto& { return c.robot; });
  s.mount(
      "segmentation", segmentation::settings_schema(), [](Config & c) -> auto& { return c.segmentation; });
  s.mount(
      "skeleton", skeleton::settings_schema(), [](Config & c) -> auto& { return c.skeleton; });
  s.mount(
      "reach", skeleton::reach_schema(), [](Config & c) -> auto& { return c.reach; });
  s.mount(
      "planner", planner::settings_schema(), [](Config & c) -> auto& { return c.planner; });
  // `export` is a C++ keyword: the member is `exporting`.
  s.mount(
      "export", exporter::settings_schema(), [](Config & c) -> auto& { return c.exporting; });
  return s;
}

bool given_under(const config::GivenKeys& p, const std::string& prefix) {
  for (const auto& k : p.keys)
    if (k == prefix || k.rfind(prefix + ".", 0) == 0) return true;
  return false;
}

}  // namespace

InputMode input_mode(const Config& config, const config::GivenKeys& given, const std::string& where,
                     bool require_input) {
  const bool ct = config.input.ct.has_value();
  const bool masks = given_under(given, "input.masks");
  const bool phantom = given_under(given, "input.phantom");
  const int n = int(ct) + int(masks) + int(phantom);
  if (n > 1) throw_usage(where + ": give exactly one of input.ct, input.masks and input.phantom, not several");
  if (require_input && n == 0) throw_usage(where + ": give one of input.ct, input.masks or input.phantom");
  if (masks && !config.input.masks.airways)
    throw_usage(where + ": input.masks needs at least 'airways' (and normally 'lung' and 'vessels')");
  return ct ? InputMode::ct : masks ? InputMode::masks : phantom ? InputMode::phantom : InputMode::none;
}

const config::Schema<Config>& schema() {
  static const config::Schema<Config> s = declare_all();
  return s;
}

void check_folder_name(const std::string& name, const std::string& where, const std::string& what) {
  static const std::regex ok("[A-Za-z0-9_][A-Za-z0-9_.-]*");
  if (!std::regex_match(name, ok) || name.size() > 64)
    throw_usage(where + ": " + what + " '" + name +
                "' must be 1-64 letters, digits, '_', '-' or '.' (not first), since it names a folder");
}

std::vector<RobotVariant> read_robot_variants(const YAML::Node& robots, const Config& base,
                                              const std::filesystem::path& file, const std::string& what) {
  const std::string f = file.string();
  if (!robots.IsMap() || robots.size() == 0)
    throw_usage(config::yaml_location(f, robots.Mark()) + ": robots must map each variant's name to its robot.* keys");
  std::vector<RobotVariant> out;
  for (const auto& kv : robots) {
    RobotVariant r{kv.first.Scalar(), kv.second, {}};
    const std::string where = what + ", robots." + r.name;
    check_folder_name(r.name, where, "the robot variant's name");
    for (const auto& other : out)
      if (other.name == r.name) throw_usage(where + ": the name is given twice");
    if (r.overrides.IsNull()) r.overrides = YAML::Node(YAML::NodeType::Map);
    YAML::Node wrap(YAML::NodeType::Map);
    wrap["robot"] = r.overrides;
    Config probe = base;
    config::GivenKeys prov;
    with_context("reading " + where + " (a variant gives robot.* keys)",
                 [&] { schema().apply_yaml(probe, wrap, f, file.parent_path(), prov); });
    r.robot = probe.robot;
    validate(r.robot, where);
    out.push_back(std::move(r));
  }
  return out;
}

std::string robots_reference() {
  return "\n## `robots`\n\n"
         "A run config may also map robot variants' names to their `robot.*` keys, each over the config's own "
         "`robot` (`robots: {thin: {bronchoscope_diameter_mm: 4}}`; a name is 1-64 letters, digits, `_`, `-` or `.`, "
         "and `default` names the config's own robot). `lungplan serve` plans for any of them, each in a workspace "
         "of its own under `WORKSPACE/robots/NAME/` (docs/serve.md); `lungplan run` plans for `robot` alone.\n";
}

LoadedConfig load_config(const std::optional<std::filesystem::path>& file, const cli::Overrides& overrides,
                         bool require_input) {
  LoadedConfig out;
  const auto& sc = schema();
  std::optional<YAML::Node> robots;  // the config's `robots`, when it has them
  if (file) {
    out.file = std::filesystem::absolute(*file);
    YAML::Node doc = config::load_yaml_file(out.file);
    // `robots` (variants for lungplan serve) is read once the config's own robot is known.
    if (const YAML::Node& d = doc; d.IsMap() && d["robots"]) {
      robots = YAML::Clone(d["robots"]);
      doc.remove("robots");
    }
    sc.apply_yaml(out.config, doc, file->string(), out.file.parent_path(), out.given);
    if (!given_under(out.given, "workspace"))
      throw_usage("config '" + file->string() + "': key 'workspace' is required (the folder this run writes)");
  } else {
    out.config.workspace = std::filesystem::absolute(out.config.workspace).string();
  }
  for (const auto& [key, text] : overrides) sc.apply_override(out.config, key, text, out.given);
  const std::string where = file ? "config '" + file->string() + "'" : "command line";
  out.mode = input_mode(out.config, out.given, where, require_input);
  // The workspace: a folder of its own, never the file system's root, never a file.
  {
    const std::filesystem::path ws = std::filesystem::absolute(out.config.workspace).lexically_normal();
    if (ws == ws.root_path() || ws.relative_path().empty())
      throw_usage(where + ": workspace '" + out.config.workspace +
                  "' is the file system's root; give a folder of its own");
    std::error_code ec;
    if (std::filesystem::exists(ws, ec) && !std::filesystem::is_directory(ws, ec))
      throw_usage(where + ": workspace '" + out.config.workspace + "' exists and is not a folder");
  }
  // Every section's rules (robot, segmentation, planner: each registered with its keys).
  sc.validate(out.config, where);
  if (robots) {
    out.robots = read_robot_variants(*robots, out.config, out.file, where);
    for (const auto& r : out.robots)
      if (r.name == "default")
        throw_usage(where + ", robots.default: 'default' names the config's own robot; give the variant another name");
  }
  return out;
}

}  // namespace lungplan::pipeline
