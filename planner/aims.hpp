#pragma once
// Aimed tubes (planner.aim_tubes, not in the paper): the paper draws a piercing tube only along a
// node's own tangent, which must hit one of B's narrow cylinders by chance. With aiming, points on
// the axes of the cylinders of B that serve the target (1 mm apart) are aimed at: every other new
// root points straight back at one a straight line reaches within the piercing angle, and a
// straight needle and tube are tried along that line (straight_to_b); and from each new node in P
// the aim point reached by the shortest turn (then a straight tube) is tried (from_node).
#include <vector>

#include "planner/forest.hpp"

namespace lungplan::planner {

// A point of an axis of B.
struct AimPoint {
  Vec3 x;
  int cylinder;
};

struct AimPoints {
  std::vector<AimPoint> points;    // points of B's useful axes
  std::vector<std::size_t> roots;  // those a straight line from the target reaches
  std::vector<std::size_t> shots;  // those a shot (planner/shots.hpp) may reach
  bool empty() const { return points.empty(); }
};

// The aim points of the cylinders of B marked `useful` for the forest's target.
AimPoints make_aim_points(const Forest& forest, const std::vector<bool>& useful);

class AimedTubes {
 public:
  AimedTubes(Forest& forest, const AimPoints& aims) : f_(forest), aims_(aims) {}

  // A straight needle back from the target (root ri) toward aim point a, as long as it stays free
  // (at most the needle's length), then the tube from its end on to B.
  void straight_to_b(int ri, const AimPoint& a);
  // From a new node in P: the aim point of B reached by the shortest turn (then a straight tube)
  // within the piercing angle, the tube's length and the needle's, and a connection to it.
  void from_node(int ni);

 private:
  static constexpr std::size_t kAimTries = 3;
  Forest& f_;
  const AimPoints& aims_;
  std::vector<std::optional<Arc>> best_turn_;  // from_node's scratch: per cylinder
  std::vector<Arc> candidates_;
};

}  // namespace lungplan::planner
