#pragma once
// What lungplan-export makes of a workspace: anatomy surfaces, plan tubes, Slicer markups and
// review images.
#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "core/artifacts.hpp"
#include "core/json.hpp"
#include "core/provenance.hpp"
#include "core/robot.hpp"
#include "export/mesh.hpp"
#include "export/settings.hpp"
#include "planner/plan.hpp"
#include "skeleton/reach.hpp"

namespace lungplan::exporter {

// The version of the export stage's algorithm, recorded in its manifest and part of its fingerprint:
// bump it in the commit that changes what the stage writes for the same input and settings, so
// that workspaces made before it go stale (tests/golden/check.py fails when the stage's golden
// digests change while it and every stage before it kept their versions).
inline constexpr int kAlgorithmVersion = 4;  // 4: the margin first in the reviews, flagged

// A closed tube of `radius` along the poses (rings around each pose's direction, capped ends).
Mesh tube(const std::string& name, const std::vector<planner::Pose>& poses, double radius, std::array<float, 3> colour,
          int sides = 16);
Mesh sphere(const std::string& name, const Vec3& centre, double radius, std::array<float, 3> colour);
Mesh cylinder(const std::string& name, const skeleton::Cylinder& c, std::array<float, 3> colour, float opacity);

// The plan's meshes: bronchoscope (blue), tube (cyan), needle (green, lighter where the risk along
// it is lower, as the paper's Fig. 1) and the target (magenta), coloured from `palette`.
std::vector<Mesh> plan_meshes(const planner::Plan& plan, const RobotSettings& robot,
                              const std::vector<float>& needle_risk);

// 3D Slicer markups (.mrk.json, schema markups-schema-v1.0.3): a curve per stage and the
// target as a point. Returns the JSON of one file.
json markup_curve(const std::string& name, const std::vector<planner::Pose>& poses, std::array<float, 3> colour,
                  double spacing);
json markup_point(const std::string& name, const Vec3& p, std::array<float, 3> colour);

// The colours of every output (meshes, GLB, review images, HTML page, Slicer scene), in one place.
namespace palette {
inline constexpr std::array<float, 3> airways{0.93f, 0.82f, 0.62f}, vessels{0.8f, 0.1f, 0.1f},
    lungs{0.7f, 0.72f, 0.78f}, nodules{1.0f, 0.55f, 0.1f}, lesions{0.6f, 0.45f, 0.3f}, bronchoscope{0.15f, 0.35f, 1.0f},
    tube{0.0f, 0.9f, 0.9f}, needle{0.1f, 0.7f, 0.1f}, target{0.95f, 0.1f, 0.95f};
inline constexpr float lung_opacity = 0.25f;
// The needle's shade at risk w in [0, 1]: light green where low, dark green where high.
inline std::array<float, 3> needle_at_risk(float w) { return {0.65f * (1 - w), 1.0f - 0.6f * w, 0.65f * (1 - w)}; }
}  // namespace palette

struct RenderOptions {
  // The points to frame with `frame_margin_mm` around them, at least `frame_min_mm` wide
  // (default: everything drawn).
  std::vector<Vec3> frame;
  double frame_margin_mm = 10.0, frame_min_mm = 50.0;
  // Drawn last, over the anatomy (the plan), so that nothing hides it.
  std::vector<const Mesh*> overlay;
  bool annotate = true;  // orientation letters and a scale bar
  int size = 512;
};

// An orthographic software rendering of meshes (z-buffer, Lambert shading; no display needed),
// `size` square plus a title bar. `view` is the direction looked in: UnitY (toward posterior) is
// the view from the front, patient right on the image's left; UnitX the view from the patient's
// right, anterior on the image's right. Letters at the edges say which way the patient lies.
cv::Mat render(const std::vector<const Mesh*>& meshes, const Vec3& view, const Vec3& up, const std::string& title,
               const RenderOptions& options = {});

// A strip of colour patches with names, `width` wide.
cv::Mat legend(const std::vector<std::pair<std::string, std::array<float, 3>>>& entries, int width);

// The two views of a plan's 3D panels: among 24 around the patient (level and 45 degrees above
// and below), the one that sees the tube, the needle and the bronchoscope's end least
// foreshortened, then the best at least 60 degrees from it. Named as the camera stands ("from
// the front-right").
struct ReviewView {
  Vec3 direction, up;
  std::string name;
};
std::vector<ReviewView> review_views(const planner::Plan& plan);
// What the 3D panels frame: the tube, the needle and the target.
std::vector<Vec3> review_frame(const planner::Plan& plan);

// What the caption says beyond the plan file: its region (lobe or lung) and the cost's kind.
struct CaptionContext {
  std::string region;
  std::string cost_kind = "risk";
};
std::string cost_unit(const std::string& cost_kind);

// The review sheet's caption: the plan's region, its target in LPS and RAS, the stages' lengths,
// piercing angle, needle clearance, cost with its unit and what the tube crosses (fissures,
// tissue outside the lung), from the verifier's measures in the plan file where it has them.
std::string review_caption(const planner::Plan& plan, const CaptionContext& context = {});
// The same measures as (name, value with unit) rows, for the review pages and their index.
std::vector<std::pair<std::string, std::string>> plan_numbers(const planner::Plan& plan,
                                                              const CaptionContext& context = {});
// The review index's columns for a plan: one number per column, its unit in the column's name
// ("needle (mm)"), the robustness margin's first; the region is a column of its own, not here.
std::vector<std::pair<std::string, std::string>> index_numbers(const planner::Plan& plan,
                                                               const CaptionContext& context = {});

// A 3D Slicer scene (meshes/scene.mrml): the CT (a path relative to the scene's folder; empty:
// none), each model file with its colour and opacity (vertex colours shown where it has them)
// and each markups file. Coordinates LPS (the storage nodes say so).
struct SceneModel {
  std::string name, file;
  std::array<float, 3> colour;
  float opacity = 1;
  bool vertex_colours = false;
};
struct SceneMarkup {
  std::string name, file;
  std::array<float, 3> colour;
  bool curve = true;
};
std::string slicer_scene(const std::vector<SceneModel>& models, const std::vector<SceneMarkup>& markups,
                         const std::string& ct_file);

struct ExportReport {
  std::vector<std::string> files;  // relative to the workspace
  json summary = json::object();
};

// The DICOM folder the workspace's CT was read from, and how its series was chosen (input.series,
// input.dicom_resample): the DICOM SEG refers to that series.
struct DicomSource {
  std::filesystem::path folder;
  std::optional<std::string> series;
  bool resample = false;
};

// Everything, from a workspace's segmentation/, reach/ and plans/ into meshes/ and qc/review/
// (and meshes/segmentation.seg.dcm when `dicom` is given and settings.dicom_seg is on).
ExportReport export_workspace(const Workspace& workspace, const std::filesystem::path* ct_path,
                              const Settings& settings, const RobotSettings& robot, const Provenance& provenance = {},
                              const DicomSource* dicom = nullptr);

}  // namespace lungplan::exporter
