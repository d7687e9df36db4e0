#include "planner/backward.hpp"

#include <atomic>
#include <cmath>
#include <map>
#include <mutex>
#include <thread>

#include <ompl/base/PlannerTerminationCondition.h>
#include <ompl/util/RandomNumbers.h>

#include "core/error.hpp"
#include "planner/search.hpp"
#include "planner/sphere_index.hpp"
#include "planner/sweep.hpp"
#include "planner/verify.hpp"

namespace lungplan::planner {

namespace {

struct Node {
  Vec3 p, t;        // position and insertion direction (toward the target)
  int parent = -1;  // -1 for a target orientation (a root)
  double dist = 0;  // needle length from here to the target (DistRRT)
  double cost = 0;  // cost from here to the target
  Arc arc;          // from the parent backward to here (length = the step)
};

class BackwardSearch final : public Search {
 public:
  BackwardSearch(const Environment& env, const PlanRequest& req, int region, const SearchSeed& seed, BestPlan& shared,
                 const SphereIndex& spheres)
      : env_(env),
        req_(req),
        s_(req.settings),
        region_(region),
        rng_(seed.seed),
        shared_(shared),
        spheres_(spheres),
        useful_(useful_cylinders(env, req.target)),
        cylinders_(env.reach(), useful_),
        kind_(req.settings.cost),
        r_min_(env.robot().needle_min_radius_mm),
        grid_(req.target, env.robot().needle_max_length_mm + 1.0, std::clamp(req.settings.step_mm, 4.0, 12.0)) {
    const auto& f = env.needle_field(region);
    box_lo_ = f.grid.to_world(0, 0, 0);
    box_hi_ = f.grid.to_world(f.grid.size[0] - 1, f.grid.size[1] - 1, f.grid.size[2] - 1);
    const Vec3 lo = box_lo_.cwiseMin(box_hi_), hi = box_lo_.cwiseMax(box_hi_);
    box_lo_ = lo, box_hi_ = hi;
    if (s_.aim_tubes) make_aim_points();
    start_ = seed.start;
  }

  void run(const ompl::base::PlannerTerminationCondition& ptc) override {
    add_root();
    while (!ptc() && !shared_.stop.load(std::memory_order_relaxed)) {
      if (out_of_iterations(s_, counters_)) break;
      const long iterations = ++counters_.iterations;
      step();
      // The first search (so that one thread stays deterministic) sweeps the tubes once when the
      // trees have found nothing after a while: counted in iterations, not seconds.
      if (sweeps_ && iterations == s_.sweep_after_iterations && !std::isfinite(shared_.cost.load())) sweep(ptc);
    }
  }

  // The tube sweep's findings, when it ran to the end.
  const std::optional<SweepResult>& sweep_result() const { return sweep_; }

  // Whether this search runs the tube sweep (one of them does).
  void set_sweeps(bool on) { sweeps_ = on; }

  // How far from the target the needle trees got (mm).
  double extent() const { return extent_; }
  Counters counters() const override {
    Counters c = counters_;
    c.nodes = long(nodes_.size());
    return c;
  }

 private:
  // A point of an axis of B (see make_aim_points).
  struct AimPoint {
    Vec3 x;
    int cylinder;
  };

  double uniform() { return rng_.uniform01(); }
  // A uniform index below n (n > 0).
  std::size_t pick(std::size_t n) { return std::min(n - 1, std::size_t(uniform() * double(n))); }
  // How far a tube from a point d mm from the target may lean off the line to it: what an arc of
  // the minimum radius can turn back (radians).
  double max_lean(double d) const { return std::asin(std::min(1.0, d / (2.0 * r_min_))); }

  Vec3 random_direction() {
    Vec3 v(rng_.gaussian01(), rng_.gaussian01(), rng_.gaussian01());
    while (v.norm() < 1e-9) v = Vec3(rng_.gaussian01(), rng_.gaussian01(), rng_.gaussian01());
    return v.normalized();
  }

  // Alg. 2, line 4-5: a new orientation of the needle at the target, the root of another tree.
  // With aiming, every other root instead points straight back at a point of B's axes from
  // which the tube's angle allows it, and a straight needle and tube along that line are tried.
  void add_root() {
    Node root;
    root.p = req_.target;
    const bool aimed = !root_aims_.empty() && uniform() < 0.5;
    const AimPoint* aim = nullptr;
    if (aimed) {
      aim = &aims_[root_aims_[pick(root_aims_.size())]];
      root.t = (req_.target - aim->x).normalized();
    } else {
      root.t = random_direction();
    }
    add_node(root);
    ++counters_.roots;
    if (aim) straight_to_b(int(nodes_.size()) - 1, *aim);
  }

  // The tube sweep (planner/sweep.hpp) as a last resort: the first verified plan it finds is
  // offered; the trees go on growing after it, toward cheaper plans.
  void sweep(const ompl::base::PlannerTerminationCondition& ptc) {
    ++counters_.sweeps;
    const auto t0 = std::chrono::steady_clock::now();
    SweepResult res = sweep_tubes(
        env_, region_, kind_, req_.target, s_.sweep_angle_deg,
        [&](const SweepCandidate& c) {
          ++counters_.sweep_candidates;
          // Which part of the sweep made it (1 one piece, 2 two arcs, 3 the search over pieces).
          ++counters_.sweep_candidates_part.at(std::size_t(c.part - 1));
          const double now = std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count();
          shared_.offer(env_, req_, c.needle, c.tube, c.cost, now, counters_);
          return std::isfinite(shared_.cost.load());
        },
        [&] { return ptc() || shared_.stop.load(std::memory_order_relaxed); });
    counters_.sweep_ms = long(std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count());
    if (res.complete) sweep_ = std::move(res);
  }

  // Better than the paper (Pr_shot): one needle arc from the target and a straight tube from its
  // end to a point of B's axes, for targets too far from B for a tree to wander to it. The tube
  // leaves the aim point leaning from the line to the target (by at most what the needle's bend
  // can make up) and is walked outward while it stays clear of vessels; one of the points where
  // the needle can start there (inside the target's region, clear, with an arc to the target of
  // at least the minimum radius) is picked. The ways round a fissure or a vessel are narrow, so
  // half the shots lean a little differently from one of the best shots so far: those whose arc
  // got farthest before it collided.
  struct Shot {
    std::size_t aim;  // index into aims_
    Vec3 dir;         // of the tube, from the aim point
    double score;     // the arc's free fraction (1 when only the tube failed)
  };
  // Long because one shot is one sequence (pick an aim point, lean the tube, walk it, pick a start,
  // check the arc, keep the miss) over shared scratch; its steps are marked below.
  void shoot() {
    ++counters_.shots;
    const auto& robot = env_.robot();
    std::size_t ai;
    Vec3 dir;
    if (!shot_pool_.empty() && uniform() < 0.5) {
      const Shot& base = shot_pool_[pick(shot_pool_.size())];
      const long k = long(base.aim) + long(std::floor(uniform() * 7.0)) - 3;
      ai = std::size_t(std::clamp(k, 0L, long(aims_.size()) - 1));
      dir = (base.dir + 0.03 * Vec3(rng_.gaussian01(), rng_.gaussian01(), rng_.gaussian01())).normalized();
      ++counters_.shots_near_best;
    } else {
      ai = shot_aims_[pick(shot_aims_.size())];
      const Vec3 v = req_.target - aims_[ai].x;
      const double lean = uniform() * max_lean(v.norm());
      dir = tilted(v.normalized(), std::cos(lean), std::sin(lean), 2.0 * M_PI * uniform());
    }
    const AimPoint& a = aims_[ai];
    const double d0 = (req_.target - a.x).norm();
    if (dir.dot(env_.reach().b[std::size_t(a.cylinder)].direction) <
        std::cos(robot.tube_max_angle_deg * M_PI / 180.0)) {
      ++counters_.shot_angle;
      return;
    }
    const double step = s_.tube_step_mm, max_len = std::min(robot.tube_max_length_mm, d0 - 1.0);
    shot_starts_.clear();
    for (double len = step; len <= max_len + 1e-9; len += step) {
      const Vec3 x = a.x + len * dir;
      if (!env_.tube_free(x)) break;
      // Under the lobe rule a tube that has left the region beyond the airway wall goes no further.
      if (!env_.in_airway(x) && env_.tube_block(region_, x) == TubeBlock::region) break;
      if (env_.region_at(x) != region_ || !env_.needle_free(region_, x)) continue;
      const auto arc = arc_through(x, dir, req_.target, r_min_);
      if (arc && arc->length >= 1.0 && arc->length <= robot.needle_max_length_mm) shot_starts_.push_back(*arc);
    }
    if (shot_starts_.empty()) {
      ++counters_.shot_no_start;
      return;
    }
    const Arc fwd = shot_starts_[pick(shot_starts_.size())];
    // The cost integral is the same either way along the arc; from the tube's end, a collision
    // near the obstacle the shot goes round is found sooner.
    const ArcCheck chk = check_arc(env_, region_, kind_, fwd, 0.0, fwd.length);
    if (!chk.free) {
      ++counters_.shot_collisions;
      keep_shot({ai, dir, chk.free_to / fwd.length});
      return;
    }
    if (chk.cost >= shared_.bound()) return;
    Node root;
    root.p = req_.target;
    root.t = fwd.tangent(fwd.length);
    add_node(root);
    ++counters_.roots;
    Extension how;
    how.checked = &chk;
    how.tubes = &counters_.shot_tubes;
    if (!extend(int(nodes_.size()) - 1, reversed(fwd), fwd.start, dir, how).reached_b) keep_shot({ai, dir, 1.0});
  }

  // The best few shots that missed, for shoot() to lean from.
  void keep_shot(const Shot& s) {
    static constexpr std::size_t kPool = 8;
    if (shot_pool_.size() < kPool) {
      shot_pool_.push_back(s);
      return;
    }
    auto worst = std::min_element(shot_pool_.begin(), shot_pool_.end(),
                                  [](const Shot& x, const Shot& y) { return x.score < y.score; });
    if (s.score > worst->score) *worst = s;
  }

  // Better than the paper: points on the axes of the cylinders of B that serve this target, 1 mm
  // apart, and those a straight line from the target reaches within the piercing angle.
  void make_aim_points() {
    const auto& b = env_.reach().b;
    const auto& robot = env_.robot();
    const double max_angle = robot.tube_max_angle_deg * M_PI / 180.0, cos_max = std::cos(max_angle);
    for (std::size_t c = 0; c < b.size(); ++c) {
      if (!useful_[c]) continue;
      const int n = std::max(1, int(std::ceil(b[c].length)));
      for (int k = 0; k <= n; ++k) {
        const Vec3 x = b[c].start + (b[c].length * k / n) * b[c].direction;
        const Vec3 v = req_.target - x;
        const double d = v.norm();
        const bool in_range = d > 1e-6 && d <= robot.needle_max_length_mm + robot.tube_max_length_mm;
        if (in_range && v.dot(b[c].direction) >= cos_max * d) root_aims_.push_back(aims_.size());
        // A shot's tube may lean from the line to the target by what the needle's bend allows.
        if (in_range && v.dot(b[c].direction) >= std::cos(std::min(M_PI, max_angle + max_lean(d))) * d)
          shot_aims_.push_back(aims_.size());
        aims_.push_back({x, int(c)});
      }
    }
  }

  // A straight needle back from the target (root ri) toward aim point a, as long as it stays free
  // (at most the needle's length), then the tube from its end on to B.
  void straight_to_b(int ri, const AimPoint& a) {
    const Node root = nodes_[std::size_t(ri)];
    const auto& robot = env_.robot();
    const Vec3 d = -root.t;
    const double total = (a.x - root.p).norm();
    const double step = std::min(0.5, 0.5 * env_.r_voxel());
    double free_to = 0;
    const double limit = std::min(robot.needle_max_length_mm, total);
    while (free_to + step <= limit) {
      const Vec3 p = root.p + (free_to + step) * d;
      if (env_.region_at(p) != region_ || !env_.needle_free(region_, p)) break;
      free_to += step;
    }
    const double len = free_to - step;  // the needle ends a step short of the first collision
    // What stops it must be the airway the tube then pierces: a vessel would stop the tube too.
    const bool at_airway = free_to + step > limit || env_.in_piercing_zone(root.p + (free_to + step) * d);
    if (len < 1.0 || total - len > robot.tube_max_length_mm || !at_airway) {
      ++counters_.aim_straight_blocked;
      return;
    }
    ++counters_.aim_straight;
    Arc arc;
    arc.start = root.p;
    arc.dir = d;
    arc.normal = perpendicular(d);
    arc.length = len;
    Extension how;  // the walk above kept to the region; a blocked arc is not counted
    how.tubes = &counters_.aim.tubes;
    extend(ri, arc, arc.point(len), root.t, how);
  }

  // Better than the paper: from a new node in P, the aim point of B reached by the shortest turn
  // (then a straight tube) within the piercing angle, the tube's length and the needle's, and a
  // connection to it. The paper only draws the tube along the node's own tangent, which must hit
  // one of B's cylinders by chance: they are narrow (the room left for the bronchoscope's axis).
  void aim_from(int ni) {
    const Node n = nodes_[std::size_t(ni)];
    const auto& robot = env_.robot();
    const double max_turn = std::min(robot.needle_max_length_mm - n.dist, max_turn_mm());
    if (max_turn <= 0) return;
    const double cos_max = std::cos(robot.tube_max_angle_deg * M_PI / 180.0);
    const double reach2 = std::pow(robot.tube_max_length_mm + max_turn, 2);
    const auto& b = env_.reach().b;
    const Vec3 d = -n.t;
    // The shortest turn per cylinder; the few shortest of those are tried, since a turn that
    // collides often has a free neighbour toward another branch.
    best_turn_.assign(b.size(), std::nullopt);
    for (const AimPoint& a : aims_) {
      if ((a.x - n.p).squaredNorm() > reach2) continue;
      auto& best = best_turn_[std::size_t(a.cylinder)];
      const auto tts = turn_toward(n.p, d, a.x, r_min_);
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
      ++counters_.aims;
      // A turn of zero: the node's own tube, tried already, points at B.
      if (candidates_[i].length >= 1e-6 && connect_along(ni, candidates_[i], counters_.aim)) return;
    }
  }
  static constexpr std::size_t kAimTries = 3;

  // The longest turn toward B tried from a node, by a connection or by aiming (mm).
  double max_turn_mm() const { return 4 * s_.step_mm + 20.0; }

  // Alg. 2, line 10: a point of the planning region -- within the needle's length of the target,
  // since no needle path reaches farther (the paper samples all of R^3).
  Vec3 sample_region() {
    const double reach = env_.robot().needle_max_length_mm;
    const Vec3 lo = box_lo_.cwiseMax(req_.target - Vec3::Constant(reach)),
               hi = box_hi_.cwiseMin(req_.target + Vec3::Constant(reach));
    for (int tries = 0; tries < 1000; ++tries) {
      const Vec3 x(rng_.uniformReal(lo.x(), hi.x()), rng_.uniformReal(lo.y(), hi.y()),
                   rng_.uniformReal(lo.z(), hi.z()));
      if ((x - req_.target).norm() <= reach && env_.region_at(x) == region_) return x;
    }
    return req_.target;
  }

  // The node that reaches x along the shortest arc (backward from it), within the needle's length.
  int nearest(const Vec3& x, Arc& arc_out) const {
    int best = -1;
    double best_len = INFINITY;
    const double max_len = env_.robot().needle_max_length_mm;
    const double bound = shared_.bound();
    grid_.search(
        x,
        [&](int i, double d) {
          if (d > best_len) return;
          const Node& n = nodes_[std::size_t(i)];
          // The lowest index wins ties, as a scan in order would.
          if (n.dist >= max_len || n.cost >= bound) return;
          const auto arc = arc_through(n.p, -n.t, x, r_min_);
          if (!arc || arc->length > best_len || (arc->length == best_len && i > best)) return;
          best_len = arc->length;
          best = i;
          arc_out = *arc;
        },
        [&] { return best_len; });
    return best;
  }

  void add_node(const Node& q) {
    nodes_.push_back(q);
    grid_.insert(int(nodes_.size()) - 1, q.p);
    extent_ = std::max(extent_, (q.p - req_.target).norm());
  }

  // Fig. 6: some sphere of B must be reachable backward from the sample (a), see the sample within
  // its own funnel of the piercing angle bent by the needle's curvature (b), and be near enough
  // for what is left of the needle and the tube (c).
  bool geometric_ok(const Vec3& p, const Vec3& t, double dist) {
    const auto& robot = env_.robot();
    const double budget = robot.needle_max_length_mm + robot.tube_max_length_mm - dist;
    if (budget <= 0) return false;
    spheres_.near(p, budget + spheres_.max_radius(), near_);
    const double theta = robot.tube_max_angle_deg * M_PI / 180.0;
    const auto& reach = env_.reach();
    for (int i : near_) {
      const auto& sp = reach.spheres[std::size_t(i)];
      const Vec3 v = p - sp.centre;
      const double len = v.norm();
      if (len - sp.radius > budget) continue;                                                    // (c)
      if (!in_funnel(p, -t, sp.centre, r_min_, sp.radius + robot.tube_max_length_mm)) continue;  // (a)
      const Vec3& axis = reach.b[std::size_t(sp.cylinder)].direction;
      const double angle = len > 1e-9 ? std::acos(std::clamp(v.dot(axis) / len, -1.0, 1.0)) : 0.0;
      const double allowed = theta + len / r_min_ + (len > sp.radius ? std::asin(sp.radius / len) : M_PI);
      if (angle > allowed) continue;  // (b)
      return true;
    }
    return false;
  }

  void step() {
    const double r = uniform();
    if (r < s_.pr_start) {  // Alg. 2, line 3
      add_root();
      return;
    }
    if (r < s_.pr_start + s_.pr_shot && !shot_aims_.empty()) {
      shoot();
      return;
    }
    const bool biased = r > 1.0 - s_.pr_bias && !cylinders_.empty();  // Alg. 2, line 6
    auto u01 = [this] { return uniform(); };
    const Vec3 x = biased ? cylinders_.sample(u01) : sample_region();
    Arc arc;
    const int ni = nearest(x, arc);
    if (ni < 0) {
      ++counters_.unreachable_samples;
      return;
    }
    if (biased && connect_to_b(ni, x)) return;
    const double len = std::min(s_.step_mm, arc.length);
    if (nodes_[std::size_t(ni)].dist + len > env_.robot().needle_max_length_mm) return;
    const Vec3 p = arc.point(len), t = -arc.tangent(len);
    arc.length = len;
    Extension how;  // Alg. 1, lines 5-10
    how.outside_region = &counters_.outside_region;
    how.collisions = &counters_.collisions;
    how.geometric = s_.geometric_constraints;
    how.tube_only_in_p = true;
    const Extended e = extend(ni, arc, p, t, how);
    if (e.tube_tried && !aims_.empty()) aim_from(e.node);
  }

  // How one extension is checked and counted (extend).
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

  // The one extend step of every way the trees grow (a step toward a sample, a connection or an
  // aimed turn toward B, a straight needle toward B, a shot): the node at the end of `arc`
  // (backward from node `parent`, with position p and insertion direction t), the region's
  // check, the arc's, the cost bound, Fig. 6's test when asked, the node added (Alg. 1, line 6),
  // and the piercing tube from it (lines 7-10).
  Extended extend(int parent, const Arc& arc, const Vec3& p, const Vec3& t, const Extension& how) {
    Extended out;
    const Node& n = nodes_[std::size_t(parent)];
    Node q;
    q.p = p;
    q.t = t;
    q.parent = parent;
    q.dist = n.dist + arc.length;
    q.arc = arc;
    if (how.outside_region != nullptr && env_.region_at(q.p) != region_) {
      ++*how.outside_region;
      return out;
    }
    const ArcCheck chk = how.checked ? *how.checked : check_arc(env_, region_, kind_, arc, 0.0, arc.length);
    if (!chk.free) {
      if (how.collisions != nullptr) ++*how.collisions;
      return out;
    }
    q.cost = n.cost + chk.cost;
    if (q.cost >= shared_.bound()) return out;
    if (how.geometric && !geometric_ok(q.p, q.t, q.dist)) {
      ++counters_.rejected_by_constraints;
      return out;
    }
    add_node(q);
    out.node = int(nodes_.size()) - 1;
    if (how.tube_only_in_p && !in_p(env_, q.p)) return out;
    out.tube_tried = true;
    out.reached_b = try_tube(nodes_.back(), out.node, how.tubes);
    return out;
  }

  // Alg. 1, lines 8-10: a piercing tube back from node qi (q); a plan when it reaches B. Its
  // outcome is counted, and for a tube of a shot or at the end of a turn toward B also there.
  bool try_tube(const Node& q, int qi, TubeCounts* also) {
    ++counters_.tube_attempts;
    const TubeResult tube = extend_tube(env_, region_, kind_, {q.p, q.t}, s_.tube_step_mm);
    counters_.tubes.add(tube.failure);
    if (also != nullptr) also->add(tube.failure);
    if (!tube.ok) return false;
    record(qi, tube, q.cost + tube.exterior_cost);
    return true;
  }

  // Better than the paper: for a sample x in B, turn from the node as sharply as the needle may
  // until its tangent points at x, and try a tube from there straight to x.
  bool connect_to_b(int ni, const Vec3& x) {
    const Node n = nodes_[std::size_t(ni)];
    const auto tts = turn_toward(n.p, -n.t, x, r_min_);
    const auto& robot = env_.robot();
    if (!tts || tts->straight > robot.tube_max_length_mm || tts->arc.length > max_turn_mm()) return false;
    if (n.dist + tts->arc.length > robot.needle_max_length_mm) return false;
    // A turn of zero adds no node (and the target itself cannot start the needle).
    if (tts->arc.length < 1e-6) return false;
    ++counters_.b_connections;
    connect_along(ni, tts->arc, counters_.connect);
    return true;
  }

  // The turn `arc` from node ni as a new node, when it is free, and a tube from its end; whether
  // the tube reached B.
  bool connect_along(int ni, const Arc& arc, ConnectCounts& counts) {
    Extension how;
    how.outside_region = &counts.outside_region;
    how.collisions = &counts.arc_collisions;
    how.tubes = &counts.tubes;
    return extend(ni, arc, arc.point(arc.length), -arc.tangent(arc.length), how).reached_b;
  }

  // Alg. 1, line 10: a full plan; keep it when it is the cheapest so far.
  void record(int qi, const TubeResult& tube, double cost) {
    std::vector<Pose> needle;
    for (int i = qi; nodes_[std::size_t(i)].parent >= 0; i = nodes_[std::size_t(i)].parent) {
      const Node& c = nodes_[std::size_t(i)];
      const auto samples = pose_samples(c.arc.length);
      for (auto s = samples.rbegin(); s != samples.rend(); ++s) needle.push_back({c.arc.point(*s), -c.arc.tangent(*s)});
    }
    const Node* root = &nodes_[std::size_t(qi)];
    while (root->parent >= 0) root = &nodes_[std::size_t(root->parent)];
    needle.push_back({req_.target, root->t});
    const double now = std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count();
    shared_.offer(env_, req_, needle, tube, cost, now, counters_);
  }

  const Environment& env_;
  const PlanRequest& req_;
  const Settings& s_;
  int region_;
  ompl::RNG rng_;
  BestPlan& shared_;
  const SphereIndex& spheres_;
  std::vector<bool> useful_;  // the cylinders of B that serve this target (before cylinders_)
  CylinderSampler cylinders_;
  CostKind kind_;
  double r_min_;
  Vec3 box_lo_, box_hi_;
  std::vector<Node> nodes_;
  PointGrid grid_;
  std::vector<int> near_;
  std::vector<AimPoint> aims_;                 // points of B's useful axes
  std::vector<std::size_t> root_aims_;         // those a straight line from the target reaches
  std::vector<std::size_t> shot_aims_;         // those a shot (shoot()) may reach
  std::vector<Arc> shot_starts_;               // shoot()'s scratch
  std::vector<Shot> shot_pool_;                // the best shots that missed
  std::vector<std::optional<Arc>> best_turn_;  // aim_from's scratch: per cylinder
  std::vector<Arc> candidates_;
  Counters counters_;
  bool sweeps_ = false;
  std::optional<SweepResult> sweep_;
  double extent_ = 0;
  std::chrono::steady_clock::time_point start_;
};

class BackwardPlanner final : public Planner {
 public:
  explicit BackwardPlanner(const Environment& env) : Planner(env, PlannerKind::backward) {}

  // The spheres of B indexed before the clock starts, with the region's distance field.
  void setup() override {
    Planner::setup();
    spheres_ = std::make_unique<SphereIndex>(env_.reach());
  }

 protected:
  std::unique_ptr<Search> make_search(const SearchSeed& seed, BestPlan& best) override {
    if (!spheres_) throw_internal("the backward planner's solve() was called before its setup()");
    auto search = std::make_unique<BackwardSearch>(env_, req_, region_, seed, best, *spheres_);
    // The first search runs the tube sweep (in iterations, so that one thread stays deterministic).
    if (seed.index == 0) search->set_sweeps(req_.settings.tube_sweep && req_.settings.aim_tubes);
    return search;
  }

  // The sweep's account when it ran to the end, the trees' otherwise.
  Miss explain_miss(const Counters& counters, const BestPlan& best) const override {
    const auto& swept = search(0).sweep_result();
    if (!swept) return diagnose_miss(env_, req_.target, counters, extent(), best.last_violation);
    return {swept->reason(),
            swept->explain(env_) +
                (best.last_violation.empty() ? "" : "; a plan failed verification (" + best.last_violation + ")")};
  }

  void add_details(Plan& out, const BestPlan& best) const override {
    if (!best.found && !best.last_violation.empty()) out.details["last_violation"] = best.last_violation;
    out.details["tree_extent_mm"] = extent();
  }

 private:
  const BackwardSearch& search(std::size_t i) const { return static_cast<const BackwardSearch&>(*searches()[i]); }
  // How far from the target the needle trees got (mm), over every thread.
  double extent() const {
    double e = 0;
    for (std::size_t i = 0; i < searches().size(); ++i) e = std::max(e, search(i).extent());
    return e;
  }

  std::unique_ptr<SphereIndex> spheres_;
};

}  // namespace

std::unique_ptr<Planner> make_backward_planner(const Environment& env) {
  return std::make_unique<BackwardPlanner>(env);
}

}  // namespace lungplan::planner
