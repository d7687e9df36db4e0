#pragma once
// lungplan-segment: lungs (lobes where known), airway lumen, large vessels and a small-vessel
// risk map from a chest CT -- the paper's cost map I_C -- or the same from existing masks.
#include <filesystem>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "core/artifacts.hpp"
#include "core/json.hpp"
#include "core/provenance.hpp"
#include "core/volume.hpp"
#include "segmentation/settings.hpp"

namespace lungplan::segmentation {

// The version of this stage's algorithm, recorded in its manifest and part of its fingerprint:
// bump it in the commit that changes what the stage writes for the same input and settings, so
// that workspaces made before it go stale (tests/golden/check.py fails when the stage's golden
// digests change while it and every stage before it kept their versions).
// 2: the fissures' contrast follows the lung's own background (noisy, textured CTs).
// 3: tip tracking's threshold beats null tracks started in the parenchyma (correlated noise), and
// thin branches with no dark core along their length are pruned first.
// 4: a track ends at the change point of its contrast, crosses short gaps, and is smoothed.
inline constexpr int kAlgorithmVersion = 6;

struct Result {
  Mask lungs;        // 0 outside, 1.. = lungs or lobes (names in lung_labels)
  Mask airways;      // airway lumen, one connected tree
  Mask vessels;      // large vessels (obstacles)
  FloatVolume risk;  // small-vessel risk in [0, 1]
  Mask fissures;     // empty when unknown
  // Every fissure sheet the CT shows, on a lobe boundary or not (a fissure that parts no lobe in
  // the watershed is a fissure still): obstacle::fissure in the map; empty unless found in the CT.
  Mask fissure_sheets;
  // Where the two lungs touch, the pleura between them (each lung's voxels within a voxel and a
  // half of the other's): obstacle::fissure; empty with one lung or imported masks.
  Mask pleura;
  Mask nodules;   // round lesions (targets, not obstacles); empty when none
  Mask unmasked;  // soft tissue in the CT no mask holds (obstacle::unmasked_tissue); empty without a CT
  std::vector<std::string> lung_labels;
  std::string planning_regions;                       // "lobes" or "lungs"
  std::vector<std::pair<std::string, Vec3>> targets;  // nodule centres (LPS) when nodules are known
  json report = json::object();
};

// Segments a CT in HU. QC images go to qc_dir (when not empty), also when the segmentation
// fails: a volume that is not a CT, no trachea, or a seed outside the body are input errors
// (exit 3) that say what was looked for and name the QC image that shows it.
Result segment_ct(const CtVolume& ct, const Settings& settings, const std::filesystem::path& qc_dir);

struct ImportPaths {
  std::filesystem::path airways, lung;
  std::optional<std::filesystem::path> vessels, fissures, lobes, nodules;
};
// Brings existing masks (the Med-MPD layout) into the project's layout on the airway mask's
// grid: lobes from a lobe volume or from the lung's parts between fissures, risk from proximity
// to the vessels (no CT to find small vessels in), nodule centres as targets.
Result import_masks(const ImportPaths& paths, const Settings& settings, const std::filesystem::path& qc_dir);

// The obstacles mask (codes: obstacle::Code in core/artifacts.hpp).
Mask obstacle_volume(const Result& r);

// Another set of masks to check plans against (lungplan-verify --truth DIR): the Med-MPD layout
// (bronchialTree, pleuralBoundary and, when there, vessels, fissures, nodule and lobes .nii.gz)
// brought in by the importer, so that its regions and obstacle map are made as for any imported
// masks; every airway voxel of the mask counts, not only the tree the importer keeps. A usage
// error names a folder without the two masks needed.
struct CheckMasks {
  Mask lungs, airways, vessels, obstacles;
  std::vector<std::string> lung_labels;
  std::string source;
};
CheckMasks read_truth(const std::filesystem::path& dir, const Settings& settings);

// After masks of a workspace's segmentation were edited by hand and adopted: the obstacle map is
// made again from the lungs, airways, vessels and fissures as they now are (unless the edits
// include the obstacle map itself). Returns the artifacts rewritten (workspace-relative).
std::vector<std::string> rebuild_from_edits(const Workspace& ws, const std::vector<std::string>& edited,
                                            const Provenance& provenance);

// Writes lungs, airways, vessels, risk, obstacles (and fissures, targets.csv) plus labels.json
// into dir; returns the file names written.
std::vector<std::string> write_result(const Result& r, const std::filesystem::path& dir,
                                      const Provenance& provenance = {});

// QC images: axial, coronal and sagittal slices through `centres` with the masks overlaid, and an
// airway projection. Returns the files written.
std::vector<std::string> write_qc(const std::filesystem::path& dir, const CtVolume* ct, const Result& r,
                                  const std::vector<std::pair<std::string, Vec3>>& centres);

}  // namespace lungplan::segmentation
