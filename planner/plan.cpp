#include "planner/plan.hpp"

#include <cmath>

#include "core/error.hpp"

namespace lungplan::planner {

namespace {

double path_length(const std::vector<Pose>& v) {
  double l = 0;
  for (std::size_t i = 1; i < v.size(); ++i) l += (v[i].p - v[i - 1].p).norm();
  return l;
}

json poses_json(const std::vector<Pose>& poses) {
  std::vector<Vec3> dirs;
  for (const auto& q : poses) dirs.push_back(q.t);
  const auto frames = frames_along(dirs);
  json out = json::array();
  for (std::size_t i = 0; i < poses.size(); ++i) {
    json m = json::array();
    for (int r = 0; r < 3; ++r) {
      for (int c = 0; c < 3; ++c) m.push_back(frames[i](r, c));
      m.push_back(poses[i].p[r]);
    }
    for (double v : {0.0, 0.0, 0.0, 1.0}) m.push_back(v);
    out.push_back(m);
  }
  return out;
}

std::vector<Pose> poses_from(const json& j, const std::string& what) {
  std::vector<Pose> out;
  if (!j.is_array()) throw_input(what + " must be a list of poses");
  for (const auto& m : j) {
    if (!m.is_array() || m.size() != 16) throw_input(what + ": each pose must be 16 numbers (a 4x4 matrix row by row)");
    Pose q;
    for (int r = 0; r < 3; ++r) {
      q.p[r] = m[std::size_t(r * 4 + 3)].get<double>();
      q.t[r] = m[std::size_t(r * 4 + 2)].get<double>();
    }
    if (std::abs(q.t.norm() - 1.0) > 1e-3) throw_input(what + ": a pose's third column is not a unit direction");
    out.push_back(q);
  }
  return out;
}

}  // namespace

double Plan::needle_length() const { return path_length(needle); }
double Plan::tube_length() const { return path_length(tube); }

std::string_view to_string(PlanStatus s) {
  switch (s) {
    case PlanStatus::found:
      return "found";
    case PlanStatus::not_found:
      return "not_found";
    case PlanStatus::invalid_target:
      return "invalid_target";
  }
  return "not_found";
}

namespace {

PlanStatus status_from(const json& j, const std::string& src) {
  const json status = j.is_object() && j.contains("status") ? j["status"] : json();
  for (const PlanStatus s : {PlanStatus::found, PlanStatus::not_found, PlanStatus::invalid_target})
    if (status.is_string() && status.get<std::string>() == to_string(s)) return s;
  throw_input("'" + src + "': status " + (status.is_null() ? std::string("missing") : status.dump()) +
              "; a plan's status is found, not_found or invalid_target");
}

}  // namespace

json Plan::robot_json(const RobotSettings& robot) {
  return {{"bronchoscope_diameter_mm", robot.bronchoscope_diameter_mm},
          {"bronchoscope_min_radius_mm", robot.bronchoscope_min_radius_mm},
          {"tube_diameter_mm", robot.tube_diameter_mm},
          {"tube_max_length_mm", robot.tube_max_length_mm},
          {"tube_max_angle_deg", robot.tube_max_angle_deg},
          {"needle_diameter_mm", robot.needle_diameter_mm},
          {"needle_max_length_mm", robot.needle_max_length_mm},
          {"needle_min_radius_mm", robot.needle_min_radius_mm}};
}

json Plan::to_json(const RobotSettings& robot) const {
  json j{{"format", kPlanFormat},
         {"coordinate_system", "LPS"},
         {"id", id},
         {"target", lungplan::to_json(target)},
         {"status", to_string(status)},
         {"robot", robot_json(robot)},
         {"constraints",
          {{"tube_region", tube_rule.region},
           {"tube_avoids_fissures", tube_rule.fissures_blocked()},
           {"airway_wall_mm", tube_rule.airway_wall_mm}}},
         {"planning_time_s", planning_time_s}};
  if (given_start) {
    j["constraints"] = {{"needle_only", true},
                        {"start_clearance_waived_mm", given_start->clearance_waived_mm},
                        {"goal_tolerance_mm", given_start->goal_tolerance_mm}};
  }
  if (found()) {
    j["cost"] = cost;
    j["time_to_first_plan_s"] = time_to_first_plan_s;
    j["stages"] = json::object();
    for (const PlanStage& s : stages()) j["stages"][std::string(s.name)] = poses_json(*s.poses);
    j["lengths_mm"] = {{"needle", needle_length()}};
    if (!tube.empty()) j["lengths_mm"]["tube"] = tube_length();
    json h = json::array();
    for (const auto& p : history) h.push_back({{"time_s", p.time_s}, {"cost", p.cost}});
    j["history"] = h;
  }
  j["details"] = details;
  if (!found()) {
    j["details"]["miss"] = miss.reason;
    if (!miss.text.empty()) j["details"]["reason"] = miss.text;
  }
  return j;
}

namespace {

// A plan file's constraints: the tube rule it was planned under and, for a needle-only plan,
// what it waived at its start and how near the target it may end.
void read_constraints(const json& c, const std::string& src, Plan& p) {
  if (!c.is_object()) throw_input("'" + src + "': constraints must be an object");
  p.tube_rule.avoids_fissures = c.value("tube_avoids_fissures", false);
  if (c.contains("tube_region")) {
    const std::string r = c["tube_region"].get<std::string>();
    if (r != "lobe" && r != "vessels")
      throw_input("'" + src + "': constraints.tube_region '" + r + "' is not lobe or vessels");
    p.tube_rule.region = c["tube_region"].get<TubeRegion>();
  }
  p.tube_rule.airway_wall_mm = c.value("airway_wall_mm", kDefaultAirwayWallMm);
  GivenStart given{c.value("start_clearance_waived_mm", 0.0), c.value("goal_tolerance_mm", 0.0)};
  if (!std::isfinite(given.clearance_waived_mm) || given.clearance_waived_mm < 0 || given.clearance_waived_mm > 10)
    throw_input("'" + src + "': constraints.start_clearance_waived_mm must be between 0 and 10 mm");
  if (!std::isfinite(given.goal_tolerance_mm) || given.goal_tolerance_mm < 0 || given.goal_tolerance_mm > 5)
    throw_input("'" + src + "': constraints.goal_tolerance_mm must be between 0 and 5 mm");
  if (c.value("needle_only", false))
    p.given_start = given;
  else if (given.goal_tolerance_mm > 0)
    throw_input("'" + src + "': constraints.goal_tolerance_mm is for needle-only plans alone");
}

}  // namespace

Plan Plan::from_json(const json& j, const std::string& src) {
  if (!j.is_object() || !j.contains("format") || !j["format"].is_string() ||
      j["format"].get<std::string>() != kPlanFormat)
    throw_input("'" + src + "' is not a plan of format " + kPlanFormat + " (format " +
                (j.is_object() && j.contains("format") ? j["format"].dump() : std::string("missing")) + ")");
  Plan p;
  try {
    if (j.value("coordinate_system", "") != "LPS") throw_input("'" + src + "': coordinate_system must be LPS");
    p.id = j.value("id", "");
    p.target = vec3_from_json(j.at("target"), src + " target");
    p.status = status_from(j, src);
    // Files from before the tube rule were planned under `vessels`.
    p.tube_rule = {TubeRegion::vessels, false, kDefaultAirwayWallMm};
    if (j.contains("constraints")) read_constraints(j["constraints"], src, p);
    p.details = j.value("details", json::object());
    if (!p.found()) {
      p.miss = {p.details.value("miss", MissReason::none), p.details.value("reason", "")};
      return p;
    }
    p.cost = j.value("cost", 0.0);
    p.time_to_first_plan_s = j.value("time_to_first_plan_s", 0.0);
    const auto& st = j.at("stages");
    const std::vector<const char*> stages =
        p.given_start ? std::vector<const char*>{"needle"} : std::vector<const char*>{"bronchoscope", "tube", "needle"};
    for (const char* name : stages)
      if (!st.contains(name) || st[name].empty()) throw_input("'" + src + "': the plan has no " + name + " stage");
    if (p.given_start && (st.contains("bronchoscope") || st.contains("tube")))
      throw_input("'" + src + "': a needle-only plan has only the needle stage");
    if (!p.given_start) {
      p.bronchoscope = poses_from(st.at("bronchoscope"), src + " bronchoscope");
      p.tube = poses_from(st.at("tube"), src + " tube");
    }
    p.needle = poses_from(st.at("needle"), src + " needle");
    for (const auto& h : j.value("history", json::array()))
      p.history.push_back({h.at("time_s").get<double>(), h.at("cost").get<double>()});
  } catch (const json::exception& e) {
    throw_input("'" + src + "' is not a valid plan: " + e.what());
  }
  return p;
}

std::vector<PlanStage> Plan::stages() const {
  std::vector<PlanStage> out;
  if (!found()) return out;
  if (!bronchoscope.empty()) out.push_back({"bronchoscope", &bronchoscope});
  if (!tube.empty()) out.push_back({"tube", &tube});
  if (!needle.empty()) out.push_back({"needle", &needle});
  return out;
}

Plan Plan::read(const std::filesystem::path& path) { return from_json(read_json_file(path), path.string()); }

std::vector<Pose> resample(const std::vector<Pose>& poses, double max_step) {
  std::vector<Pose> out;
  if (poses.empty()) return out;
  out.push_back(poses.front());
  for (std::size_t i = 1; i < poses.size(); ++i) {
    const Pose& a = poses[i - 1];
    const Pose& b = poses[i];
    const double d = (b.p - a.p).norm();
    const int n = std::max(1, int(std::ceil(d / max_step - 1e-9)));
    for (int q = 1; q <= n; ++q) {
      const double s = double(q) / n;
      Vec3 t = ((1 - s) * a.t + s * b.t);
      t = t.norm() > 1e-9 ? Vec3(t.normalized()) : b.t;
      out.push_back({a.p + s * (b.p - a.p), t});
    }
  }
  return out;
}

}  // namespace lungplan::planner
