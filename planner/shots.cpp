#include "planner/shots.hpp"

#include <algorithm>
#include <cmath>

namespace lungplan::planner {

// Long because one shot is one sequence (pick an aim point, lean the tube, walk it, pick a start,
// check the arc, keep the miss) over shared scratch; its steps are marked below.
void Shots::shoot() {
  ++f_.counters.shots;
  const auto& env = f_.env;
  const auto& robot = env.robot();
  const Vec3& target = f_.req.target;
  std::size_t ai;
  Vec3 dir;
  if (!pool_.empty() && f_.uniform() < 0.5) {  // lean from one of the best shots so far
    const Shot& base = pool_[f_.pick(pool_.size())];
    const long k = long(base.aim) + long(std::floor(f_.uniform() * 7.0)) - 3;
    ai = std::size_t(std::clamp(k, 0L, long(aims_.points.size()) - 1));
    // (Three draws in one argument list, as the search always drew them: their order is the
    // compiler's, and the same for the same build.)
    dir = (base.dir + 0.03 * Vec3(f_.gaussian(), f_.gaussian(), f_.gaussian())).normalized();
    ++f_.counters.shots_near_best;
  } else {  // or from an aim point, leaning at random
    ai = aims_.shots[f_.pick(aims_.shots.size())];
    const Vec3 v = target - aims_.points[ai].x;
    const double lean = f_.uniform() * f_.max_lean(v.norm());
    dir = tilted(v.normalized(), std::cos(lean), std::sin(lean), 2.0 * M_PI * f_.uniform());
  }
  const AimPoint& a = aims_.points[ai];
  const double d0 = (target - a.x).norm();
  if (dir.dot(env.reach().b[std::size_t(a.cylinder)].direction) < std::cos(robot.tube_max_angle_deg * M_PI / 180.0)) {
    ++f_.counters.shot_angle;
    return;
  }
  // Walk the tube outward; where the needle could start along it.
  const double step = f_.s.tube_step_mm, max_len = std::min(robot.tube_max_length_mm, d0 - 1.0);
  starts_.clear();
  for (double len = step; len <= max_len + 1e-9; len += step) {
    const Vec3 x = a.x + len * dir;
    if (!env.tube_free(x)) break;
    // Under the lobe rule a tube that has left the region beyond the airway wall goes no further.
    if (!env.in_airway(x) && env.tube_block(f_.region, x) == TubeBlock::region) break;
    if (env.region_at(x) != f_.region || !env.needle_free(f_.region, x)) continue;
    const auto arc = arc_through(x, dir, target, f_.r_min);
    if (arc && arc->length >= 1.0 && arc->length <= robot.needle_max_length_mm) starts_.push_back(*arc);
  }
  if (starts_.empty()) {
    ++f_.counters.shot_no_start;
    return;
  }
  const Arc fwd = starts_[f_.pick(starts_.size())];
  // The cost integral is the same either way along the arc; from the tube's end, a collision
  // near the obstacle the shot goes round is found sooner.
  const ArcCheck chk = check_arc(env, f_.region, f_.kind, fwd, 0.0, fwd.length);
  if (!chk.free) {
    ++f_.counters.shot_collisions;
    keep({ai, dir, chk.free_to / fwd.length});
    return;
  }
  if (chk.cost >= f_.shared.bound()) return;
  // The needle from the target back to the tube's end, and the tube.
  const int root = f_.add_root(fwd.tangent(fwd.length));
  Extension how;
  how.checked = &chk;
  how.tubes = &f_.counters.shot_tubes;
  if (!f_.extend(root, reversed(fwd), fwd.start, dir, how).reached_b) keep({ai, dir, 1.0});
}

void Shots::keep(const Shot& s) {
  static constexpr std::size_t kPool = 8;
  if (pool_.size() < kPool) {
    pool_.push_back(s);
    return;
  }
  auto worst =
      std::min_element(pool_.begin(), pool_.end(), [](const Shot& x, const Shot& y) { return x.score < y.score; });
  if (s.score > worst->score) *worst = s;
}

}  // namespace lungplan::planner
