#include "planner/aims.hpp"

#include <algorithm>
#include <cmath>

namespace lungplan::planner {

AimPoints make_aim_points(const Forest& f, const std::vector<bool>& useful) {
  AimPoints out;
  const auto& b = f.env.reach().b;
  const auto& robot = f.env.robot();
  const double max_angle = robot.tube_max_angle_deg * M_PI / 180.0, cos_max = std::cos(max_angle);
  for (std::size_t c = 0; c < b.size(); ++c) {
    if (!useful[c]) continue;
    const int n = std::max(1, int(std::ceil(b[c].length)));
    for (int k = 0; k <= n; ++k) {
      const Vec3 x = b[c].start + (b[c].length * k / n) * b[c].direction;
      const Vec3 v = f.req.target - x;
      const double d = v.norm();
      const bool in_range = d > 1e-6 && d <= robot.needle_max_length_mm + robot.tube_max_length_mm;
      if (in_range && v.dot(b[c].direction) >= cos_max * d) out.roots.push_back(out.points.size());
      // A shot's tube may lean from the line to the target by what the needle's bend allows.
      if (in_range && v.dot(b[c].direction) >= std::cos(std::min(M_PI, max_angle + f.max_lean(d))) * d)
        out.shots.push_back(out.points.size());
      out.points.push_back({x, int(c)});
    }
  }
  return out;
}

void AimedTubes::straight_to_b(int ri, const AimPoint& a) {
  const Node root = f_.node(ri);
  const auto& env = f_.env;
  const auto& robot = env.robot();
  const Vec3 d = -root.t;
  const double total = (a.x - root.p).norm();
  const double step = std::min(0.5, 0.5 * env.r_voxel());
  double free_to = 0;
  const double limit = std::min(robot.needle_max_length_mm, total);
  while (free_to + step <= limit) {
    const Vec3 p = root.p + (free_to + step) * d;
    if (env.region_at(p) != f_.region || !env.needle_free(f_.region, p)) break;
    free_to += step;
  }
  const double len = free_to - step;  // the needle ends a step short of the first collision
  // What stops it must be the airway the tube then pierces: a vessel would stop the tube too.
  const bool at_airway = free_to + step > limit || env.in_piercing_zone(root.p + (free_to + step) * d);
  if (len < 1.0 || total - len > robot.tube_max_length_mm || !at_airway) {
    ++f_.counters.aim_straight_blocked;
    return;
  }
  ++f_.counters.aim_straight;
  Arc arc;
  arc.start = root.p;
  arc.dir = d;
  arc.normal = perpendicular(d);
  arc.length = len;
  Extension how;  // the walk above kept to the region; a blocked arc is not counted
  how.tubes = &f_.counters.aim.tubes;
  f_.extend(ri, arc, arc.point(len), root.t, how);
}

void AimedTubes::from_node(int ni) {
  const Node n = f_.node(ni);
  const auto& robot = f_.env.robot();
  const double max_turn = std::min(robot.needle_max_length_mm - n.dist, f_.max_turn_mm());
  if (max_turn <= 0) return;
  const double cos_max = std::cos(robot.tube_max_angle_deg * M_PI / 180.0);
  const double reach2 = std::pow(robot.tube_max_length_mm + max_turn, 2);
  const auto& b = f_.env.reach().b;
  const Vec3 d = -n.t;
  // The shortest turn per cylinder; the few shortest of those are tried, since a turn that
  // collides often has a free neighbour toward another branch.
  best_turn_.assign(b.size(), std::nullopt);
  for (const AimPoint& a : aims_.points) {
    if ((a.x - n.p).squaredNorm() > reach2) continue;
    auto& best = best_turn_[std::size_t(a.cylinder)];
    const auto tts = turn_toward(n.p, d, a.x, f_.r_min);
    if (!tts || tts->straight > robot.tube_max_length_mm || tts->arc.length > max_turn) continue;
    if (best && tts->arc.length >= best->length) continue;
    if (-tts->arc.tangent(tts->arc.length).dot(b[std::size_t(a.cylinder)].direction) < cos_max) continue;
    best = tts->arc;
  }
  candidates_.clear();
  for (const auto& t : best_turn_)
    if (t) candidates_.push_back(*t);
  if (candidates_.empty()) return;
  const std::size_t tries = std::min<std::size_t>(candidates_.size(), kAimTries);
  std::partial_sort(candidates_.begin(), candidates_.begin() + std::ptrdiff_t(tries), candidates_.end(),
                    [](const Arc& x, const Arc& y) { return x.length < y.length; });
  for (std::size_t i = 0; i < tries; ++i) {
    ++f_.counters.aims;
    // A turn of zero: the node's own tube, tried already, points at B.
    if (candidates_[i].length >= 1e-6 && f_.connect_along(ni, candidates_[i], f_.counters.aim)) return;
  }
}

}  // namespace lungplan::planner
