#include "planner/forest.hpp"

#include <algorithm>
#include <cmath>

namespace lungplan::planner {

Forest::Forest(const Environment& env_in, const PlanRequest& req_in, int region_in, const SearchSeed& seed,
               BestPlan& shared_in, const SphereIndex& spheres)
    : env(env_in),
      req(req_in),
      s(req_in.settings),
      region(region_in),
      kind(req_in.settings.cost),
      r_min(env_in.robot().needle_min_radius_mm),
      shared(shared_in),
      rng_(seed.seed),
      spheres_(spheres),
      grid_(req_in.target, env_in.robot().needle_max_length_mm + 1.0, std::clamp(req_in.settings.step_mm, 4.0, 12.0)),
      start_(seed.start) {}

Vec3 Forest::random_direction() {
  Vec3 v(rng_.gaussian01(), rng_.gaussian01(), rng_.gaussian01());
  while (v.norm() < 1e-9) v = Vec3(rng_.gaussian01(), rng_.gaussian01(), rng_.gaussian01());
  return v.normalized();
}

int Forest::add_root(const Vec3& t) {
  Node root;
  root.p = req.target;
  root.t = t;
  add_node(root);
  ++counters.roots;
  return size() - 1;
}

void Forest::add_node(const Node& q) {
  nodes_.push_back(q);
  grid_.insert(int(nodes_.size()) - 1, q.p);
  extent_ = std::max(extent_, (q.p - req.target).norm());
}

int Forest::nearest(const Vec3& x, Arc& arc_out) const {
  int best = -1;
  double best_len = INFINITY;
  const double max_len = env.robot().needle_max_length_mm;
  const double bound = shared.bound();
  grid_.search(
      x,
      [&](int i, double d) {
        if (d > best_len) return;
        const Node& n = nodes_[std::size_t(i)];
        // The lowest index wins ties, as a scan in order would.
        if (n.dist >= max_len || n.cost >= bound) return;
        const auto arc = arc_through(n.p, -n.t, x, r_min);
        if (!arc || arc->length > best_len || (arc->length == best_len && i > best)) return;
        best_len = arc->length;
        best = i;
        arc_out = *arc;
      },
      [&] { return best_len; });
  return best;
}

Extended Forest::extend(int parent, const Arc& arc, const Vec3& p, const Vec3& t, const Extension& how) {
  Extended out;
  const Node& n = nodes_[std::size_t(parent)];
  Node q;
  q.p = p;
  q.t = t;
  q.parent = parent;
  q.dist = n.dist + arc.length;
  q.arc = arc;
  if (how.outside_region != nullptr && env.region_at(q.p) != region) {
    ++*how.outside_region;
    return out;
  }
  const ArcCheck chk = how.checked ? *how.checked : check_arc(env, region, kind, arc, 0.0, arc.length);
  if (!chk.free) {
    if (how.collisions != nullptr) ++*how.collisions;
    return out;
  }
  q.cost = n.cost + chk.cost;
  if (q.cost >= shared.bound()) return out;
  if (how.geometric && !geometric_ok(q.p, q.t, q.dist)) {
    ++counters.rejected_by_constraints;
    return out;
  }
  add_node(q);
  out.node = size() - 1;
  if (how.tube_only_in_p && !in_p(env, q.p)) return out;
  out.tube_tried = true;
  out.reached_b = try_tube(nodes_.back(), out.node, how.tubes);
  return out;
}

bool Forest::try_tube(const Node& q, int qi, TubeCounts* also) {
  ++counters.tube_attempts;
  const TubeResult tube = extend_tube(env, region, kind, {q.p, q.t}, s.tube_step_mm);
  counters.tubes.add(tube.failure);
  if (also != nullptr) also->add(tube.failure);
  if (!tube.ok) return false;
  record(qi, tube, q.cost + tube.exterior_cost);
  return true;
}

bool Forest::connect_along(int ni, const Arc& arc, ConnectCounts& counts) {
  Extension how;
  how.outside_region = &counts.outside_region;
  how.collisions = &counts.arc_collisions;
  how.tubes = &counts.tubes;
  return extend(ni, arc, arc.point(arc.length), -arc.tangent(arc.length), how).reached_b;
}

double Forest::elapsed_s() const {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count();
}

bool Forest::geometric_ok(const Vec3& p, const Vec3& t, double dist) {
  const auto& robot = env.robot();
  const double budget = robot.needle_max_length_mm + robot.tube_max_length_mm - dist;
  if (budget <= 0) return false;
  spheres_.near(p, budget + spheres_.max_radius(), near_);
  const double theta = robot.tube_max_angle_deg * M_PI / 180.0;
  const auto& reach = env.reach();
  for (int i : near_) {
    const auto& sp = reach.spheres[std::size_t(i)];
    const Vec3 v = p - sp.centre;
    const double len = v.norm();
    if (len - sp.radius > budget) continue;                                                   // (c)
    if (!in_funnel(p, -t, sp.centre, r_min, sp.radius + robot.tube_max_length_mm)) continue;  // (a)
    const Vec3& axis = reach.b[std::size_t(sp.cylinder)].direction;
    const double angle = len > 1e-9 ? std::acos(std::clamp(v.dot(axis) / len, -1.0, 1.0)) : 0.0;
    const double allowed = theta + len / r_min + (len > sp.radius ? std::asin(sp.radius / len) : M_PI);
    if (angle > allowed) continue;  // (b)
    return true;
  }
  return false;
}

void Forest::record(int qi, const TubeResult& tube, double cost) {
  std::vector<Pose> needle;
  for (int i = qi; nodes_[std::size_t(i)].parent >= 0; i = nodes_[std::size_t(i)].parent) {
    const Node& c = nodes_[std::size_t(i)];
    const auto samples = pose_samples(c.arc.length);
    for (auto sm = samples.rbegin(); sm != samples.rend(); ++sm)
      needle.push_back({c.arc.point(*sm), -c.arc.tangent(*sm)});
  }
  const Node* root = &nodes_[std::size_t(qi)];
  while (root->parent >= 0) root = &nodes_[std::size_t(root->parent)];
  needle.push_back({req.target, root->t});
  shared.offer(env, req, needle, tube, cost, elapsed_s(), counters);
}

}  // namespace lungplan::planner
