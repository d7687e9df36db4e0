#pragma once
// The run configuration: one YAML file. Every parameter is declared once, beside the settings it
// sets: the pipeline's own (workspace, input, targets) in config.cpp, each library's in its
// settings.cpp, mounted here under the library's prefix.
#include <array>
#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include "core/cli.hpp"
#include "core/config.hpp"
#include "core/frame.hpp"
#include "core/robot.hpp"
#include "export/settings.hpp"
#include "phantom/settings.hpp"
#include "planner/settings.hpp"
#include "segmentation/settings.hpp"
#include "skeleton/settings.hpp"

namespace lungplan::pipeline {

struct InputMasks {
  std::optional<std::string> airways;   // airway lumen (Med-MPD bronchialTree)
  std::optional<std::string> vessels;   // large vessels
  std::optional<std::string> lung;      // lung interior (pleuralBoundary)
  std::optional<std::string> fissures;  // lobe boundaries, optional
  std::optional<std::string> lobes;     // a lobe label volume, optional
  std::optional<std::string> nodules;   // lesions, optional (their centres become targets)
};

struct InputSettings {
  std::optional<std::string> ct;  // DICOM folder or volume file
  // A DICOM folder's series to read (UID or description; none: the thinnest complete axial CT),
  // and whether one with a missing slice or uneven steps is resampled instead of refused.
  std::optional<std::string> series;
  bool dicom_resample = false;
  InputMasks masks;
  phantom::Settings phantom;
};

struct TargetSettings {
  std::optional<std::string> file;  // CSV with x,y,z[,id]
  std::vector<std::array<double, 3>> points;
  Frame frame = Frame::LPS;
};

struct Config {
  std::string workspace = "out/demo";
  std::int64_t threads = 0;
  InputSettings input;
  TargetSettings targets;
  RobotSettings robot;
  segmentation::Settings segmentation;
  skeleton::Settings skeleton;
  skeleton::ReachSettings reach;
  planner::Settings planner;
  exporter::Settings exporting;
};

enum class InputMode { none, ct, masks, phantom };

// A robot variant: a name (it names a folder) and its robot.* keys over a base robot. A cohort's
// `robots` and a run config's (lungplan serve switches between them) are read by
// read_robot_variants.
struct RobotVariant {
  std::string name;
  YAML::Node overrides;  // the variant's robot.* keys (a mapping; empty for the base robot itself)
  RobotSettings robot;   // the base robot with them
};

struct LoadedConfig {
  Config config;
  config::GivenKeys given;     // the keys the file or the command line set
  std::filesystem::path file;  // empty when built from flags alone
  InputMode mode = InputMode::none;
  // The config's `robots` over its `robot` (lungplan serve plans for any of them; lungplan run
  // for `robot` alone); empty when the config has none.
  std::vector<RobotVariant> robots;
  std::filesystem::path workspace() const { return config.workspace; }
};

// Every parameter, the pipeline's own and each library's section. A parameter's `stages` must
// name stages of the stage table: pipeline::stages() refuses a declaration naming another.
const config::Schema<Config>& schema();

// Which input the settings give: exactly one of input.ct, input.masks (with at least airways) and
// input.phantom, or none when !require_input; exit 2 naming `where` otherwise. load_config and the
// cohort's scans both ask it.
InputMode input_mode(const Config& config, const config::GivenKeys& given, const std::string& where,
                     bool require_input);

// Refuses (exit 2, naming `where` and `what`) a name that names a folder unless it is 1-64 letters,
// digits, '_', '-' or '.' (not first).
void check_folder_name(const std::string& name, const std::string& where, const std::string& what);

// Reads `robots`, a mapping of each variant's name to its robot.* keys, over `base`'s robot; each
// variant is validated. `what` names the file in messages ("cohort 'F'", "config 'F'").
std::vector<RobotVariant> read_robot_variants(const YAML::Node& robots, const Config& base,
                                              const std::filesystem::path& file, const std::string& what);

// The reference's section on a run config's `robots` (lungplan config-reference).
std::string robots_reference();

// Loads and validates a config file (when given) and applies command-line overrides; each
// library's validate() checks its section's rules between keys (each key's range is the schema's).
// `require_input`: exactly one of input.ct, input.masks, input.phantom must be present.
LoadedConfig load_config(const std::optional<std::filesystem::path>& file, const cli::Overrides& overrides,
                         bool require_input);

}  // namespace lungplan::pipeline
