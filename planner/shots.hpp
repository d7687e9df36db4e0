#pragma once
// Shots (planner.pr_shot, with aim_tubes; not in the paper): one needle arc from the target and a
// straight tube from its end to a point of B's axes, for targets too far from B for a tree to
// wander to it. The tube leaves the aim point leaning from the line to the target (by at most
// what the needle's bend can make up) and is walked outward while it stays clear of vessels; one
// of the points where the needle can start there (inside the target's region, clear, with an arc
// to the target of at least the minimum radius) is picked. The ways round a fissure or a vessel
// are narrow, so half the shots lean a little differently from one of the best shots so far:
// those whose arc got farthest before it collided.
#include <vector>

#include "planner/aims.hpp"
#include "planner/forest.hpp"

namespace lungplan::planner {

class Shots {
 public:
  Shots(Forest& forest, const AimPoints& aims) : f_(forest), aims_(aims) {}
  // Whether there is anything to shoot at.
  bool any() const { return !aims_.shots.empty(); }
  // One shot; a plan is offered when its tube reaches B.
  void shoot();

 private:
  struct Shot {
    std::size_t aim;  // index into the aim points
    Vec3 dir;         // of the tube, from the aim point
    double score;     // the arc's free fraction (1 when only the tube failed)
  };
  // The best few shots that missed, for shoot() to lean from.
  void keep(const Shot& s);

  Forest& f_;
  const AimPoints& aims_;
  std::vector<Arc> starts_;  // shoot()'s scratch
  std::vector<Shot> pool_;   // the best shots that missed
};

}  // namespace lungplan::planner
