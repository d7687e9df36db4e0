#pragma once
// What a planner's searches counted: one struct for every planner (each fills the fields it has),
// summed over the threads, and written to a plan file as details.counters, the fields that stayed
// zero left out. The names are those plan files have always had.
#include <array>
#include <cstddef>
#include <cstdint>
#include <string_view>

#include "core/json.hpp"

namespace lungplan::planner {

// Why a piercing tube from a needle's end did not reach B (extend_tube, planner/search.hpp).
enum class TubeFailure : std::uint8_t {
  none,         // it reached B
  no_b,         // it never reached B within its length
  left_airway,  // it crossed an airway and left it again
  vessel_near,  // a tube obstacle (large vessel, or fissure) within 10 mm of the needle's end
  vessel_mid,   // ... 10 to 25 mm back
  vessel_far,   // ... beyond 25 mm
  left_region,  // it left the lung or (tube_region lobe) the target's lobe beyond the airway wall
  angle,        // it reached B at a piercing angle above the maximum
};
inline constexpr std::size_t kTubeFailureCount = 8;
// The counter's name after "tube_": "ok", "no_B", "left_airway", ...
std::string_view counter_name(TubeFailure f);

// Tubes tried, by outcome.
struct TubeCounts {
  std::array<long, kTubeFailureCount> by_outcome{};  // indexed by TubeFailure (none: reached B)
  void add(TubeFailure f) { ++by_outcome[std::size_t(f)]; }
  long operator[](TubeFailure f) const { return by_outcome[std::size_t(f)]; }
};

// A turn from a node toward B and the tube from its end (connect_: toward a sample in B; aim_:
// toward a point of B's axes).
struct ConnectCounts {
  long outside_region = 0, arc_collisions = 0;
  TubeCounts tubes;
};

struct Counters {
  // Every planner.
  long iterations = 0, nodes = 0, collisions = 0, outside_region = 0;
  long plans = 0, plans_failing_verification = 0;  // candidates the verifier kept and refused
  // The backward planner: Alg. 2's roots and samples, the tubes of Alg. 1 and what the project adds
  // (connections to B, aiming, shots, the tube sweep).
  long roots = 0, unreachable_samples = 0, rejected_by_constraints = 0, tube_attempts = 0;
  TubeCounts tubes;
  long b_connections = 0;
  ConnectCounts connect, aim;
  long aims = 0, aim_straight = 0, aim_straight_blocked = 0;
  long shots = 0, shots_near_best = 0, shot_angle = 0, shot_no_start = 0, shot_collisions = 0;
  TubeCounts shot_tubes;
  long sweeps = 0, sweep_ms = 0, sweep_candidates = 0;
  // planner.local_optimisation: plans polished, their evaluations, polished plans kept.
  long polishes = 0, polish_evaluations = 0, polishes_kept = 0;
  std::array<long, 3> sweep_candidates_part{};  // by the sweep's part: one piece, two arcs, search
  // The forward planner.
  long starts = 0, start_samples = 0;
  TubeCounts start_tubes;

  Counters& operator+=(const Counters& o);
  json to_json() const;
};

}  // namespace lungplan::planner
