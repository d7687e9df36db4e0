#pragma once
// What lungplan-export makes of a workspace: anatomy surfaces, plan tubes, Slicer markups and
// review images.
#include <filesystem>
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

// A closed tube of `radius` along the poses (rings around each pose's direction, capped ends).
Mesh tube(const std::string& name, const std::vector<planner::Pose>& poses, double radius, std::array<float, 3> colour,
          int sides = 16);
Mesh sphere(const std::string& name, const Vec3& centre, double radius, std::array<float, 3> colour);
Mesh cylinder(const std::string& name, const skeleton::Cylinder& c, std::array<float, 3> colour, float opacity);

// The plan's meshes: bronchoscope (blue), tube (cyan), needle (green, lighter where the risk along
// it is lower, as the paper's Fig. 1) and the target (red).
std::vector<Mesh> plan_meshes(const planner::Plan& plan, const RobotSettings& robot,
                              const std::vector<float>& needle_risk);

// 3D Slicer markups (.mrk.json, schema markups-schema-v1.0.3): a curve per stage and the
// target as a point. Returns the JSON of one file.
json markup_curve(const std::string& name, const std::vector<planner::Pose>& poses, std::array<float, 3> colour,
                  double spacing);
json markup_point(const std::string& name, const Vec3& p, std::array<float, 3> colour);

// An orthographic software rendering of meshes (z-buffer, Lambert shading; no display needed),
// 512 x 512 plus a title bar. `view` is the direction looked in: UnitY (toward posterior) is the
// view from the front, patient right on the image's left; UnitX the view from the patient's
// right, anterior on the image's right.
cv::Mat render(const std::vector<const Mesh*>& meshes, const Vec3& view, const Vec3& up, const std::string& title);

// The review sheet's caption: the plan's lengths, piercing angle, needle clearance, cost and
// what the tube crosses (fissures, tissue outside the lung), from the verifier's measures in the
// plan file where it has them.
std::string review_caption(const planner::Plan& plan);

struct ExportReport {
  std::vector<std::string> files;  // relative to the workspace
  json summary = json::object();
};

// Everything, from a workspace's segmentation/, reach/ and plans/ into meshes/ and qc/review/.
ExportReport export_workspace(const Workspace& workspace, const std::filesystem::path* ct_path,
                              const Settings& settings, const RobotSettings& robot, const Provenance& provenance = {});

}  // namespace lungplan::exporter
