#pragma once
// Every artifact's place, written once. An artifact is a file of a stage's folder; in a workspace
// it lies at ROOT/folder/name, and a stage tool run alone (`--out DIR`) writes the same names into
// DIR. Renaming or moving an artifact is one line of the table below; no other file spells a
// workspace-relative path.
#include <cstdint>
#include <filesystem>
#include <string>
#include <string_view>
#include <vector>

namespace lungplan {

struct Artifact {
  std::string_view folder;  // the stage folder, relative to the workspace root
  std::string_view name;    // the file, relative to the stage folder
  // Workspace-relative path, as manifests record it.
  std::string rel() const { return std::string(folder) + "/" + std::string(name); }
};

// Workspace-relative path of a file of a stage folder that the table does not name one by one
// (meshes, plan files, review images).
inline std::string rel(std::string_view folder, std::string_view name) {
  return std::string(folder) + "/" + std::string(name);
}

namespace artifacts {
// Stage folders (each stage clears its own before it runs).
inline constexpr std::string_view phantom_dir = "phantom";
inline constexpr std::string_view segmentation_dir = "segmentation";
inline constexpr std::string_view segmentation_qc_dir = "qc/segmentation";
inline constexpr std::string_view skeleton_dir = "skeleton";
inline constexpr std::string_view skeleton_qc_dir = "qc/skeleton";
inline constexpr std::string_view reach_dir = "reach";
inline constexpr std::string_view plans_dir = "plans";
inline constexpr std::string_view meshes_dir = "meshes";
inline constexpr std::string_view review_dir = "qc/review";
// A stage tool run alone (--out DIR) puts its QC folder's files here, inside DIR.
inline constexpr std::string_view alone_qc_dir = "qc";

// The phantom: a synthetic CT, its nodules as targets, and the truth it was drawn from.
inline constexpr Artifact ct{phantom_dir, "ct.nii.gz"};
inline constexpr Artifact phantom_targets{phantom_dir, "targets.csv"};
inline constexpr Artifact truth_labels{phantom_dir, "truth/labels.nii.gz"};
inline constexpr Artifact truth_label_names{phantom_dir, "truth/labels.json"};
inline constexpr Artifact truth_lobes{phantom_dir, "truth/lobes.nii.gz"};
inline constexpr Artifact truth_airway_tree{phantom_dir, "truth/airway_tree.json"};
inline constexpr Artifact truth_vessels{phantom_dir, "truth/vessels.json"};
inline constexpr Artifact truth_nodules{phantom_dir, "truth/nodules.json"};

// Segmentation: masks on one grid (uint8) and the risk map (float).
inline constexpr Artifact lungs{segmentation_dir, "lungs.nii.gz"};
inline constexpr Artifact airways{segmentation_dir, "airways.nii.gz"};
inline constexpr Artifact vessels{segmentation_dir, "vessels.nii.gz"};
inline constexpr Artifact risk{segmentation_dir, "risk.nii.gz"};
inline constexpr Artifact obstacles{segmentation_dir, "obstacles.nii.gz"};
inline constexpr Artifact nodules{segmentation_dir, "nodules.nii.gz"};
inline constexpr Artifact fissures{segmentation_dir, "fissures.nii.gz"};
inline constexpr Artifact label_names{segmentation_dir, "labels.json"};
inline constexpr Artifact segmentation_targets{segmentation_dir, "targets.csv"};
// A DICOM folder's series, the files skipped and the series read, and why (a CT read from DICOM).
inline constexpr Artifact dicom_series_qc{segmentation_qc_dir, "dicom_series.txt"};

// Skeleton and reach.
inline constexpr Artifact skeleton_mask{skeleton_dir, "skeleton.nii.gz"};
inline constexpr Artifact airway_tree{skeleton_dir, "airway_tree.json"};
inline constexpr Artifact airway_lobes_qc{skeleton_qc_dir, "airway_lobes.png"};
inline constexpr Artifact reach{reach_dir, "reach.json"};
// The planner's distance fields (float32 mm, uncompressed so that the plan stage maps them):
// the tube's obstacles (large vessels; and fissures), the airway lumen, and per planning region
// the needle's obstacles (needle_field(label)).
inline constexpr Artifact field_tube_vessels{reach_dir, "fields/tube_vessels.nii"};
inline constexpr Artifact field_tube_vessels_fissures{reach_dir, "fields/tube_vessels_fissures.nii"};
inline constexpr Artifact field_airways{reach_dir, "fields/airways.nii"};
// The segmentation's risk map cropped to its nonzero voxels, uncompressed (mapped by the plan stage).
inline constexpr Artifact field_risk{reach_dir, "fields/risk.nii"};
inline std::string needle_field_name(int region) { return "fields/needle_" + std::to_string(region) + ".nii"; }

// Plans: one <id>.json per target and the summary.
inline constexpr Artifact plan_summary{plans_dir, "summary.csv"};
inline constexpr std::string_view plan_extension = ".json";

// Export.
inline constexpr Artifact airways_obj{meshes_dir, "airways.obj"};
inline constexpr Artifact scene{meshes_dir, "scene.glb"};
inline constexpr Artifact slicer_scene{meshes_dir, "scene.mrml"};
// The masks as one DICOM SEG referring to the CT series (a CT read from a DICOM folder).
inline constexpr Artifact dicom_seg{meshes_dir, "segmentation.seg.dcm"};
// Review pages: qc/review/<id>.html per found plan, an index of every plan, and one screenshot of
// the first plan's page (qc/review/<id>.page.png) when Chromium is there to take it.
inline constexpr Artifact review_index{review_dir, "index.html"};
inline constexpr std::string_view review_page_extension = ".html", review_page_shot_suffix = ".page.png";
}  // namespace artifacts

// The codes of the obstacles mask (artifacts::obstacles), which segmentation writes and the planner
// and the verifier read.
namespace obstacle {
enum Code : std::uint8_t {
  free = 0,          // lung parenchyma the needle may cross
  airway = 1,        // airway lumen and wall
  vessel = 2,        // large vessel
  fissure = 3,       // fissure between lobes
  outside_lung = 4,  // everything outside the lungs
  // soft tissue the CT shows and no mask holds (a missed vessel, an unsegmented airway's wall):
  // blocks the needle and the tube as a large vessel does (segmentation/unmasked.cpp)
  unmasked_tissue = 5,
};
}  // namespace obstacle

// A workspace folder: where each artifact of each stage lies.
class Workspace {
 public:
  Workspace() = default;
  explicit Workspace(std::filesystem::path root) : root_(std::move(root)) {}
  const std::filesystem::path& root() const { return root_; }
  std::filesystem::path operator()(const Artifact& a) const { return root_ / a.folder / a.name; }
  std::filesystem::path folder(std::string_view f) const { return root_ / f; }
  // A plan file of the plan stage.
  std::filesystem::path plan(const std::string& id) const {
    return root_ / artifacts::plans_dir / (id + std::string(artifacts::plan_extension));
  }
  // Every plan file of the plan stage, sorted (none when it has not run).
  std::vector<std::filesystem::path> plan_files() const;

 private:
  std::filesystem::path root_;
};

}  // namespace lungplan
