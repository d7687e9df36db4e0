#pragma once
// The two steps of a cohort's workflow that are lungplan's own: the targets of one scan, in
// shards (a grid over each lobe for a reachability atlas, a CSV, or the nodules), and, once
// every shard is planned, the results of one scan and robot: one row per target with its
// outcome, the atlas as a label map over the scan (reached, out of reach, walled in) and a PNG
// per lobe, and the counts per lobe.
#include <filesystem>
#include <string>
#include <vector>

#include "cohort/cohort.hpp"
#include "core/artifacts.hpp"
#include "core/grid.hpp"
#include "core/json.hpp"
#include "core/provenance.hpp"

namespace lungplan::cohort {

struct TargetRequest {
  TargetKind kind = TargetKind::atlas;
  std::filesystem::path file;  // kind file
  Frame frame = Frame::LPS;    // kind file
  double spacing_mm = 10;      // kind atlas
  double clearance_mm = 0.5;   // kind atlas: the needle's radius; the voxel half diagonal is added
  std::size_t shard_size = 50;
};

struct CohortTarget {
  std::string id;
  Vec3 lps = Vec3::Zero();
  int region = 0;           // the lung label at the target (0: outside the lungs)
  std::string region_name;  // from segmentation/labels.json
};

// Atlas targets: the points of a lattice with the given spacing (multiples of it in LPS) that
// lie in a lobe, with no obstacle and no other lobe within clearance plus a voxel diagonal (the
// planner's collision distance is clearance plus half of one); in lattice order, ids a00001, ...
std::vector<CohortTarget> atlas_targets(const Workspace& ws, double spacing_mm, double clearance_mm);
// The targets of a request, each with its lobe.
std::vector<CohortTarget> request_targets(const Workspace& ws, const TargetRequest& request);
// Writes dir/targets.csv (id, x, y, z in LPS, region, region_name), dir/shards/NNNN.csv
// (id, x, y, z) and dir/targets.json (counts per lobe, the grid's voxel count): built in a
// sibling folder and renamed into place, so that dir is complete or absent.
void write_targets(const std::filesystem::path& dir, const std::vector<CohortTarget>& targets,
                   const TargetRequest& request, const Workspace& ws, const Provenance& provenance);

// A target's outcome in an atlas.
enum class Outcome : std::uint8_t { none, reached, out_of_reach, walled_in, not_plannable };
std::string outcome_name(Outcome o);
// From a plan file: found -> reached; an invalid target -> not plannable; a miss -> out of
// reach when the robot's lengths stopped it (nothing within reach, no tube end, no tube reaching
// B within its length most often), walled in when obstacles did.
Outcome outcome_of(const json& plan);

struct AtlasRequest {
  std::filesystem::path targets_dir;  // what write_targets wrote
  std::filesystem::path shards_dir;   // one folder per shard, each lungplan-plan --out
  std::filesystem::path out;          // results.csv, atlas.nii.gz, atlas.json, atlas-<lobe>.png
  std::string scan, robot;
};
// Reads every target's plan file from the shards, writes the results and returns atlas.json.
json write_atlas(const Workspace& ws, const AtlasRequest& request, const Provenance& provenance);

}  // namespace lungplan::cohort
