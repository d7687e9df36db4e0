#pragma once
// The backward search's trees (Algorithm 1): needle configurations grown backward from the
// target, each node reached from its parent by an arc of at least the minimum radius, and the one
// extend step every way of growing them takes (planner/backward.cpp's steps toward samples and
// connections to B, planner/aims.cpp's aimed turns and straight needles, planner/shots.cpp's
// shots): make the node, check the region, the arc and the cost bound (and Fig. 6's constraints
// when asked), add it, and try a piercing tube from it; a tube that reaches B is a plan, offered
// to the searches' shared best.
#include <chrono>
#include <vector>

#include <ompl/util/RandomNumbers.h>

#include "planner/planner.hpp"
#include "planner/search.hpp"
#include "planner/sphere_index.hpp"

namespace lungplan::planner {

struct Node {
  Vec3 p, t;        // position and insertion direction (toward the target)
  int parent = -1;  // -1 for a target orientation (a root)
  double dist = 0;  // needle length from here to the target (DistRRT)
  double cost = 0;  // cost from here to the target
  Arc arc;          // from the parent backward to here (length = the step)
};

// How one extension is checked and counted (Forest::extend).
struct Extension {
  long* outside_region = nullptr;     // counts a node outside the region; nullptr: not checked
                                      // (the caller walked there in the region)
  long* collisions = nullptr;         // counts a blocked arc; nullptr: not counted
  bool geometric = false;             // Fig. 6's sample rejection (the tree's own steps)
  const ArcCheck* checked = nullptr;  // the arc checked already (a shot checks it from its far end)
  TubeCounts* tubes = nullptr;        // where the tube's outcome is also counted
  bool tube_only_in_p = false;        // a tube only from a node in P (Alg. 1, line 7); else always
};

struct Extended {
  int node = -1;  // the node added, -1 when none was
  bool tube_tried = false;
  bool reached_b = false;  // the tube reached B: a plan was offered
};

// One search thread's trees and what every strategy growing them shares: the problem, the
// random numbers, the counters and the searches' best plan.
class Forest {
 public:
  Forest(const Environment& env, const PlanRequest& req, int region, const SearchSeed& seed, BestPlan& shared,
         const SphereIndex& spheres);

  const Environment& env;
  const PlanRequest& req;
  const Settings& s;
  const int region;
  const CostKind kind;
  const double r_min;  // the needle's minimum radius of curvature
  BestPlan& shared;
  Counters counters;

  double uniform() { return rng_.uniform01(); }
  double gaussian() { return rng_.gaussian01(); }
  double uniform_real(double lo, double hi) { return rng_.uniformReal(lo, hi); }
  // A uniform index below n (n > 0).
  std::size_t pick(std::size_t n) { return std::min(n - 1, std::size_t(uniform() * double(n))); }
  Vec3 random_direction();
  // How far a tube from a point d mm from the target may lean off the line to it: what an arc of
  // the minimum radius can turn back (radians).
  double max_lean(double d) const { return std::asin(std::min(1.0, d / (2.0 * r_min))); }
  // The longest turn toward B tried from a node, by a connection or by aiming (mm).
  double max_turn_mm() const { return 4 * s.step_mm + 20.0; }

  const Node& node(int i) const { return nodes_[std::size_t(i)]; }
  int size() const { return int(nodes_.size()); }
  // A root at the target with insertion direction t (Alg. 2, line 4-5); its index.
  int add_root(const Vec3& t);
  void add_node(const Node& q);
  // The node that reaches x along the shortest arc (backward from it), within the needle's length.
  int nearest(const Vec3& x, Arc& arc_out) const;
  // The one extend step: the node at the end of `arc` (backward from node `parent`, with position
  // p and insertion direction t), the region's check, the arc's, the cost bound, Fig. 6's test
  // when asked, the node added (Alg. 1, line 6), and the piercing tube from it (lines 7-10).
  Extended extend(int parent, const Arc& arc, const Vec3& p, const Vec3& t, const Extension& how);
  // Alg. 1, lines 8-10: a piercing tube back from node qi (q); a plan when it reaches B. Its
  // outcome is counted, and for a tube of a shot or at the end of a turn toward B also there.
  bool try_tube(const Node& q, int qi, TubeCounts* also);
  // The turn `arc` from node ni as a new node, when it is free, and a tube from its end; whether
  // the tube reached B (a connection to a sample in B, or an aimed turn).
  bool connect_along(int ni, const Arc& arc, ConnectCounts& counts);

  // How far from the target the trees got (mm).
  double extent() const { return extent_; }
  // Seconds since the planner's solve() started (the clock of the plans' times).
  double elapsed_s() const;

 private:
  // Fig. 6: some sphere of B must be reachable backward from the sample (a), see the sample within
  // its own funnel of the piercing angle bent by the needle's curvature (b), and be near enough
  // for what is left of the needle and the tube (c).
  bool geometric_ok(const Vec3& p, const Vec3& t, double dist);
  // Alg. 1, line 10: a full plan; offered to the searches' best.
  void record(int qi, const TubeResult& tube, double cost);

  ompl::RNG rng_;
  const SphereIndex& spheres_;
  std::vector<Node> nodes_;
  PointGrid grid_;
  std::vector<int> near_;  // geometric_ok's scratch
  double extent_ = 0;
  std::chrono::steady_clock::time_point start_;
};

}  // namespace lungplan::planner
