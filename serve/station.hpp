#pragma once
// The planning station behind `lungplan serve` (docs/serve.md): a workspace prepared through the
// reach stage, kept loaded (the planner's environment, the CT, the nodules), answering what the
// page and other clients ask: the workspace's grid and nodules, CT slices with the masks, anatomy
// surfaces, plans to any target (each verified, as the plan stage writes them), and saving the
// plans made into the workspace as the plan stage's result. No HTTP here (serve/http.cpp).
#include <atomic>
#include <cstdint>
#include <deque>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <vector>

#include "core/json.hpp"
#include "core/provenance.hpp"
#include "core/volume.hpp"
#include "pipeline/config.hpp"
#include "planner/environment.hpp"
#include "planner/plan.hpp"
#include "planner/targets.hpp"

namespace lungplan::serve {

// A request the client got wrong (HTTP 4xx): `status` and the message naming the fault.
struct BadRequest {
  int status = 400;
  std::string message;
};

// One plan request (POST /api/plan, GET /api/plan/stream), as given.
struct PlanQuery {
  Vec3 target = Vec3::Zero();  // in `frame`
  Frame frame = Frame::LPS;
  std::optional<double> time_limit;  // s; the config's planner.time_limit otherwise
  std::optional<std::int64_t> seed;
  std::optional<bool> first_only;
  std::string id;     // "" = the next serve-N
  std::string robot;  // a name of the config's robots; "" = "default", the config's own robot
};
// Parses a request body ({"target": [x, y, z], "frame": "LPS" | "RAS", "time_limit": s, "seed": n,
// "first_only": b, "id": "...", "robot": "..."}): a BadRequest naming the key when it is not one.
PlanQuery parse_plan_query(const std::string& body);

// One CT slice with the masks: width x height grey levels (the CT windowed, or the masks' shades
// when the workspace has no CT), then as many flag bytes (kFlag*), rows from the top of the view.
struct Slice {
  int width = 0, height = 0;
  std::vector<std::uint8_t> bytes;
};
inline constexpr std::uint8_t kFlagLung = 1, kFlagAirway = 2, kFlagVessel = 4, kFlagFissure = 8, kFlagNodule = 16;

// The three views on the volume's voxels, in radiological convention: axial with the patient's
// right on the left and anterior up, coronal and sagittal with superior up.
struct View {
  std::string name;
  int slice_axis = 2, h_axis = 0, v_axis = 1;  // grid axes
  bool h_flip = false, v_flip = false;         // screen left-to-right / top-to-bottom runs down the axis
};

// Prepares what a station for `cfg` plans in: the config's workspace through reach, and for each
// of the config's robot variants its own workspace (WORKSPACE/robots/NAME), started from copies of
// the stages that do not depend on the robot (pipeline::seed_robot_independent) and run through
// reach for that robot. Stages that are fresh are skipped, as lungplan run skips them.
void prepare_workspaces(const pipeline::LoadedConfig& cfg);

class Station {
 public:
  // Loads the workspace of `cfg` (its reach stage must be there, and each robot variant's:
  // prepare_workspaces): the environment, the CT (when the input has one) and the targets the plan
  // stage would plan for (listed as nodules). A variant's environment is loaded at its first plan.
  explicit Station(const pipeline::LoadedConfig& cfg);
  ~Station();
  Station(const Station&) = delete;
  Station& operator=(const Station&) = delete;

  // GET /api/workspace: grid (size, spacing, index_to_lps), views, regions, nodules, robot (the
  // config's own), robots (each one a plan may ask for, "default" first), planner.
  json workspace() const;
  // GET /api/slice/<view>/<index>: a BadRequest for an unknown view or an index outside it.
  Slice slice(const std::string& view, std::int64_t index, double level, double window) const;
  // GET /api/mesh/<name> (airways, vessels, lungs, nodules): the surface, made once and kept; as
  // bytes: uint32 vertex count, uint32 triangle count, float32 LPS xyz per vertex, uint32 indices.
  const std::string& mesh(const std::string& name);
  // GET /api/volume/<name>: the workspace file of a mask (its path), or a BadRequest.
  std::filesystem::path volume_file(const std::string& name) const;

  // Plans to the query's target: the plan file's JSON (status found, not_found or invalid_target).
  // A target outside the volume is a BadRequest. `on_kept` gets each plan the search keeps as it
  // improves (the plan file's JSON, its margin not yet settled); `cancel` ends the planning early.
  json plan(const PlanQuery& query, const std::function<void(const json&)>& on_kept = nullptr,
            const std::atomic<bool>* cancel = nullptr);
  // Each plan found from now on is also sent to this OpenIGTLink server (lungplan serve --igtl):
  // its target, trajectory, stages and poses as lungplan-export --igtl sends them. A failed send
  // is reported on stderr and does not fail the request.
  void send_plans_to(const std::string& host, int port);

  // POST /api/save: the plans made so far (all, or those of `ids`) written as the plan stage's
  // result into the workspace of the robot each was made for (the config's, or a variant's), under
  // that workspace's lock; returns what was written where.
  json save(const std::vector<std::string>& ids);
  // The plans made so far: id, status, target, robot.
  json plans() const;
  // One of them as its plan file (GET /api/plan/<id>), or a BadRequest (404).
  json plan_file(const std::string& id) const;

 private:
  struct Robot;  // a robot the station plans for: its config and workspace, its environment
  struct Made {  // a plan made, and the robot it was made for (an index of robots_)
    planner::Plan plan;
    std::size_t robot = 0;
  };
  std::string next_id(const std::string& wanted);
  Robot& robot(const std::string& name);  // a BadRequest naming the robots there are
  const planner::Environment& environment(Robot& r);
  json as_file(planner::Plan p, const Robot& r) const;

  const pipeline::LoadedConfig& cfg_;
  std::vector<std::unique_ptr<Robot>> robots_;  // [0]: "default", the config's own
  const planner::Environment* env_ = nullptr;   // the config's robot's: the anatomy for slices and meshes
  std::shared_ptr<const CtVolume> ct_;          // the CT the masks were made from, shared with the environments
  Mask nodules_;                                // empty when the workspace has none
  std::vector<planner::Target> targets_;
  std::vector<View> views_;
  int threads_ = 1;
  std::optional<std::pair<std::string, int>> igtl_;

  mutable std::mutex mutex_;  // plans_, counter_
  std::map<std::string, Made> plans_;
  std::deque<std::string> order_;  // the plans' ids, oldest first
  int counter_ = 0;
  std::mutex save_mutex_;
  std::mutex mesh_mutex_;
  std::map<std::string, std::shared_ptr<std::string>> meshes_;
};

}  // namespace lungplan::serve
