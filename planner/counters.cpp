#include "planner/counters.hpp"

#include <string>
#include <utility>

namespace lungplan::planner {

std::string_view counter_name(TubeFailure f) {
  static constexpr std::array<std::string_view, kTubeFailureCount> kNames = {
      "ok", "no_B", "left_airway", "vessel_near", "vessel_mid", "vessel_far", "left_region", "angle"};
  return kNames[std::size_t(f)];
}

namespace {

// The plain counters by name: the one list that summing and writing both walk.
using Field = std::pair<const char*, long Counters::*>;
constexpr Field kFields[] = {
    {"iterations", &Counters::iterations},
    {"nodes", &Counters::nodes},
    {"collisions", &Counters::collisions},
    {"outside_region", &Counters::outside_region},
    {"plans", &Counters::plans},
    {"plans_failing_verification", &Counters::plans_failing_verification},
    {"roots", &Counters::roots},
    {"unreachable_samples", &Counters::unreachable_samples},
    {"rejected_by_constraints", &Counters::rejected_by_constraints},
    {"tube_attempts", &Counters::tube_attempts},
    {"b_connections", &Counters::b_connections},
    {"aims", &Counters::aims},
    {"aim_straight", &Counters::aim_straight},
    {"aim_straight_blocked", &Counters::aim_straight_blocked},
    {"shots", &Counters::shots},
    {"shots_near_best", &Counters::shots_near_best},
    {"shot_angle", &Counters::shot_angle},
    {"shot_no_start", &Counters::shot_no_start},
    {"shot_collisions", &Counters::shot_collisions},
    {"sweeps", &Counters::sweeps},
    {"sweep_ms", &Counters::sweep_ms},
    {"sweep_candidates", &Counters::sweep_candidates},
    {"polishes", &Counters::polishes},
    {"polish_evaluations", &Counters::polish_evaluations},
    {"polishes_kept", &Counters::polishes_kept},
    {"starts", &Counters::starts},
    {"start_samples", &Counters::start_samples},
};

// The tube counters with their prefixes, likewise.
using TubeField = std::pair<const char*, TubeCounts Counters::*>;
constexpr TubeField kTubeFields[] = {
    {"", &Counters::tubes}, {"shot_", &Counters::shot_tubes}, {"start_", &Counters::start_tubes}};
using ConnectField = std::pair<const char*, ConnectCounts Counters::*>;
constexpr ConnectField kConnectFields[] = {{"connect_", &Counters::connect}, {"aim_", &Counters::aim}};

void add(TubeCounts& a, const TubeCounts& b) {
  for (std::size_t i = 0; i < kTubeFailureCount; ++i) a.by_outcome[i] += b.by_outcome[i];
}

void put(json& j, const std::string& name, long v) {
  if (v != 0) j[name] = v;
}

void put(json& j, const std::string& prefix, const TubeCounts& t) {
  for (std::size_t i = 0; i < kTubeFailureCount; ++i)
    put(j, prefix + "tube_" + std::string(counter_name(TubeFailure(i))), t.by_outcome[i]);
}

}  // namespace

Counters& Counters::operator+=(const Counters& o) {
  for (const auto& [name, field] : kFields) this->*field += o.*field;
  for (const auto& [prefix, field] : kTubeFields) add(this->*field, o.*field);
  for (const auto& [prefix, field] : kConnectFields) {
    (this->*field).outside_region += (o.*field).outside_region;
    (this->*field).arc_collisions += (o.*field).arc_collisions;
    add((this->*field).tubes, (o.*field).tubes);
  }
  for (std::size_t i = 0; i < sweep_candidates_part.size(); ++i) sweep_candidates_part[i] += o.sweep_candidates_part[i];
  return *this;
}

json Counters::to_json() const {
  json j = json::object();
  for (const auto& [name, field] : kFields) put(j, name, this->*field);
  for (const auto& [prefix, field] : kTubeFields) put(j, prefix, this->*field);
  for (const auto& [prefix, field] : kConnectFields) {
    const ConnectCounts& c = this->*field;
    put(j, std::string(prefix) + "outside_region", c.outside_region);
    put(j, std::string(prefix) + "arc_collisions", c.arc_collisions);
    put(j, prefix, c.tubes);
  }
  for (std::size_t i = 0; i < sweep_candidates_part.size(); ++i)
    put(j, "sweep_candidates_part" + std::to_string(i + 1), sweep_candidates_part[i]);
  return j;
}

}  // namespace lungplan::planner
