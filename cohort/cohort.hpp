#pragma once
// A cohort: many scans, each planned for many targets with several robot designs, run as a
// Snakemake workflow (workflow/Snakefile) on this machine's cores or on Slurm. This file reads
// and checks the cohort config (docs/cohort.md) and writes what the workflow reads: one run
// config per scan and robot (each a workspace of its own, OUTPUT/<scan>/<robot>/) and
// OUTPUT/.cohort/workflow.json.
#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

#include "core/config.hpp"
#include "core/frame.hpp"
#include "core/json.hpp"
#include "pipeline/config.hpp"

namespace lungplan::cohort {

// The cohort's own scalar keys (the run-config sections it shares with `lungplan run`, such as
// planner and robot, are declared in pipeline/config.cpp).
struct Settings {
  std::string output;                // where the workspaces and the report go
  std::int64_t shard_size = 50;      // targets per planning job
  std::int64_t threads_per_job = 1;  // planner threads in each job (1: seeded runs replay exactly)
  double atlas_spacing_mm = 10;      // grid spacing of `targets: {atlas: {}}` without one
};
const config::Schema<Settings>& schema();
// The cohort keys' reference (Markdown), appended to docs/config-reference.md.
std::string markdown_reference();

enum class TargetKind { file, nodules, atlas };

struct ScanTargets {
  TargetKind kind = TargetKind::atlas;
  std::string file;  // kind file: absolute path
  Frame frame = Frame::LPS;
  double spacing_mm = 10;  // kind atlas
  std::size_t count = 0;   // kind file: targets in it
};

struct Scan {
  std::string id;
  std::string where;        // "cohort 'c.yaml', scans[1] (id p5)", for messages
  pipeline::Config run;     // input and the shared sections, resolved
  config::GivenKeys given;  // keys the cohort config gave for this scan
  ScanTargets targets;
};

// A robot variant (robot.* keys of it; empty for the paper's robot), resolved over the first
// scan's robot for the workflow's clearance.
using Robot = pipeline::RobotVariant;

struct Cohort {
  std::filesystem::path file;  // absolute
  Settings settings;
  std::filesystem::path output;  // absolute
  std::vector<Scan> scans;
  std::vector<Robot> robots;
};

// Reads and checks a cohort config. Every problem is a usage error (exit 2) naming the file, the
// entry and the key, raised before anything is written or submitted: an unknown or misspelt key
// (in the cohort's own keys, a scan's input, a robot variant or a shared section), an input file
// that does not exist, a target file without targets, a duplicate scan id or robot name, a rule
// between keys that a job's config would break (validate_jobs).
Cohort load(const std::filesystem::path& file);

// Every job's config (each scan with each robot variant) through the rules `lungplan run` applies
// (pipeline::schema().validate()): a rule broken is a usage error naming the scan and the robot,
// before any job runs. load() calls it.
void validate_jobs(const Cohort& c);
// The run config of one scan with one robot, as `lungplan run` reads it (JSON, which is YAML).
json run_config(const Cohort& c, const Scan& scan, const Robot& robot);

// Writes OUTPUT/.cohort/configs/<scan>-<robot>.yaml and OUTPUT/.cohort/workflow.json; each file is
// rewritten only when its content changes, since Snakemake reruns what is older than its inputs.
// Returns the workflow config's path.
std::filesystem::path prepare(const Cohort& c, const std::filesystem::path& bin_dir,
                              const std::filesystem::path& workflow_dir);

struct Launch {
  bool slurm = false;
  bool dry_run = false;
  int jobs = 0;  // local: cores to use (0 = all); Slurm: jobs queued at once (0 = 64)
};

// The Snakemake command line that runs the cohort.
std::vector<std::string> snakemake_command(const Cohort& c, const std::filesystem::path& workflow_config,
                                           const std::filesystem::path& workflow_dir, const Launch& launch);

// Where the workflow lies: $LUNGPLAN_WORKFLOW, else the source tree's workflow/ folder.
std::filesystem::path workflow_dir();

}  // namespace lungplan::cohort
