#include "planner/sweep.hpp"

#include <algorithm>
#include <cmath>
#include <queue>
#include <random>
#include <unordered_set>

#include "core/artifacts.hpp"
#include "skeleton/reach.hpp"

namespace lungplan::planner {
namespace {

// Unit directions within `max_angle` of +z, about `step` apart (rings of equal polar angle).
std::vector<Vec3> cone_directions(double max_angle, double step) {
  std::vector<Vec3> out{Vec3::UnitZ()};
  for (double polar = step; polar <= max_angle + 1e-9; polar += step) {
    const int around = std::max(1, int(std::lround(2.0 * M_PI * std::sin(polar) / step)));
    for (int k = 0; k < around; ++k) {
      const double phi = 2.0 * M_PI * (k + 0.5 * (int(std::lround(polar / step)) % 2)) / around;
      out.emplace_back(std::sin(polar) * std::cos(phi), std::sin(polar) * std::sin(phi), std::cos(polar));
    }
  }
  return out;
}

// What a needle point p in collision is too near: the nearest offending voxel's kind.
std::string obstacle_near(const Environment& env, int region, const Vec3& p) {
  const Grid& g = env.grid();
  const Index3 c = g.nearest_index(p);
  const double reach = env.r_voxel() + g.half_diagonal();
  const Index3 n{std::int64_t(std::ceil(reach / g.spacing.x())), std::int64_t(std::ceil(reach / g.spacing.y())),
                 std::int64_t(std::ceil(reach / g.spacing.z()))};
  double best = INFINITY;
  std::string kind = "the lobe's boundary";
  for (std::int64_t k = c[2] - n[2]; k <= c[2] + n[2]; ++k)
    for (std::int64_t j = c[1] - n[1]; j <= c[1] + n[1]; ++j)
      for (std::int64_t i = c[0] - n[0]; i <= c[0] + n[0]; ++i) {
        if (!g.contains(i, j, k)) continue;
        const double d = (g.to_world(i, j, k) - p).norm();
        if (d >= best) continue;
        const std::uint8_t o = env.obstacles()(i, j, k);
        const int label = env.lungs()(i, j, k);
        const char* what = o == obstacle::unmasked_tissue ? "soft tissue the CT shows (no mask holds it)"
                           : o == obstacle::vessel        ? "a large vessel"
                           : o == obstacle::airway        ? "an airway"
                           : o == obstacle::fissure       ? "a fissure"
                           : label == 0                   ? "the lung's edge"
                           : label != region              ? "the lobe's boundary"
                                                          : nullptr;
        if (what) best = d, kind = what;
      }
  return kind;
}

// A quick test before check_arc: sphere tracing through the needle's clearance (no point within
// a free point's clearance of it can be in collision), so that most blocked needles cost a few
// lookups. Returns the arc length where it met an obstacle, or a negative value when free.
// The smallest step of the tracing: near an obstacle the clearance tends to 0, and steps of it
// would never arrive; check_arc, which follows, samples finer anyway.
constexpr double kMinTraceStepMm = 0.1;
// The finest tube-direction step the sweep takes (planner.sweep_angle_deg below it is raised to it).
constexpr double kMinSweepAngleDeg = 0.1;

double first_blocked(const Environment& env, int region, const Arc& a) {
  double s = 0;
  for (;;) {
    const double c = env.needle_clearance(region, a.point(s));
    if (c <= 0) return s;
    if (s >= a.length) return -1;
    s = std::min(a.length, s + std::max(c, kMinTraceStepMm));
  }
}

// Whether the tube from `tip` along d, past arc length s0 where the lobe rule stopped it, would
// reach a needle start in the region (clear of the tube's and the needle's obstacles, without
// entering an airway again) within l_tube: such a tube reaches the target's region only after
// leaving it.
bool reaches_region_later(const Environment& env, int region, const Vec3& tip, const Vec3& d, double s0, double l_tube,
                          double z) {
  for (double s = s0 + z; s <= l_tube + 1e-9; s += z) {
    const Vec3 p = tip + s * d;
    if (env.in_airway(p) || !env.tube_free(p)) return false;
    if (env.region_at(p) == region && env.needle_free(region, p)) return true;
  }
  return false;
}

// A fixed shuffle of 0..n-1 (its own generator, so that the sweep does not depend on the seed).
std::vector<std::size_t> shuffled(std::size_t n) {
  std::vector<std::size_t> order(n);
  for (std::size_t i = 0; i < n; ++i) order[i] = i;
  std::mt19937_64 rng(0x5eedULL);
  for (std::size_t i = n; i > 1; --i) std::swap(order[i - 1], order[rng() % i]);
  return order;
}

}  // namespace

namespace {

// The sweep's three parts over one target, sharing the lattice's tube ends and the result.
class Sweep {
 public:
  Sweep(const Environment& env, int region, CostKind kind, const Vec3& target, double angle_step_deg,
        const std::function<bool(const SweepCandidate&)>& found, const std::function<bool()>& stop)
      : env_(env),
        region_(region),
        kind_(kind),
        target_(target),
        found_(found),
        stop_(stop),
        r_min_(env.robot().needle_min_radius_mm),
        l_needle_(env.robot().needle_max_length_mm),
        l_tube_(env.robot().tube_max_length_mm),
        angle_step_deg_(angle_step_deg),
        cone_(cone_directions(env.robot().tube_max_angle_deg * M_PI / 180.0,
                              std::max(kMinSweepAngleDeg, angle_step_deg) * M_PI / 180.0)),
        useful_(useful_cylinders(env, target)) {}

  // The reach certificate (planner/sweep.hpp): part 1's tubes and tube ends without the needles,
  // each tube first bounded from its tip (L(x + s t) >= L(x) - s), walked only when that bound is
  // not enough; it stops at the first tube end that may be within reach.
  ReachCertificate certify() {
    ReachCertificate c;
    const double step = std::max(kMinSweepAngleDeg, angle_step_deg_) * M_PI / 180.0;
    // A direction off the lattice by up to a step moves the tube's end by l_tube * step, and
    // turning the needle's start onto the lattice's direction costs an arc of r_min * step.
    c.slack_mm = kTipSpacing + (l_tube_ + r_min_) * step;
    const double threshold = l_needle_ + c.slack_mm;
    // The tips nearest the target first: for a target within reach the first tubes tried end near it.
    struct Tip {
      double distance;
      Vec3 at, u;
    };
    std::vector<Tip> tips;
    const auto& b = env_.reach().b;
    for (std::size_t ci = 0; ci < b.size(); ++ci) {
      if (!useful_[ci]) continue;
      const auto& cyl = b[ci];
      const int n = std::max(1, int(std::ceil(cyl.length / kTipSpacing)));
      for (int q = 0; q <= n; ++q) {
        const Vec3 tip = cyl.start + (cyl.length * q / n) * cyl.direction;
        const double distance = (target_ - tip).norm();
        // Farther than the tube and a straight needle together (and the tips' spacing).
        if (distance <= l_needle_ + l_tube_ + kTipSpacing) tips.push_back({distance, tip, cyl.direction});
      }
    }
    std::sort(tips.begin(), tips.end(), [](const Tip& x, const Tip& y) { return x.distance < y.distance; });
    c.tips_near = long(tips.size());
    for (const Tip& t : tips) {
      const Vec3 e1 = perpendicular(t.u), e2 = t.u.cross(e1), to_target = target_ - t.at;
      for (const Vec3& k : cone_) {
        const Vec3 d = k.x() * e1 + k.y() * e2 + k.z() * t.u;
        if (to_target.dot(d) < 0) continue;  // the target behind the tube (part 1's rule)
        ++c.tubes;
        if (tube_may_reach(t.at, d, to_target, threshold, c)) return c;  // no certificate
      }
    }
    c.certified = true;
    return c;
  }

  // Whether the tube from `tip` along d may end within `threshold` of a needle's reach of the
  // target (the certificate's test of one tube); c keeps the least bound seen.
  bool tube_may_reach(const Vec3& tip, const Vec3& d, const Vec3& to_target, double threshold, ReachCertificate& c) {
    // No point of the tube within a straight needle's length of the target.
    const double along = std::clamp(to_target.dot(d), 0.0, l_tube_);
    if ((to_target - along * d).norm() > threshold) return false;
    // From the tip: L(s) >= L(0) - s.
    if (const double at_tip = shortest_needle({tip, d}, target_, r_min_);
        std::isfinite(at_tip) && at_tip - l_tube_ > threshold) {
      c.shortest_needle_mm = std::min(c.shortest_needle_mm, at_tip - l_tube_);
      return false;
    }
    // Then from points kCoarse apart, each bounding the kCoarse after it (an unbounded L at a
    // point is not trusted for the piece after it), before any mask is looked at: the tube is
    // walked only as far as a piece may hold an end within reach.
    double coarse = INFINITY, until = 0;
    for (double s = 0; s < l_tube_; s += kCoarse) {
      const double at = shortest_needle({tip + s * d, d}, target_, r_min_);
      const double piece = std::isfinite(at) ? at - kCoarse : -INFINITY;
      coarse = std::min(coarse, piece);
      if (piece <= threshold) until = std::min(l_tube_, s + kCoarse);
    }
    if (coarse > threshold) {
      c.shortest_needle_mm = std::min(c.shortest_needle_mm, coarse);
      return false;
    }
    bool near = false;
    const TubeWalk walk = walk_ends(
        tip, d,
        [&](const Vec3& p) {
          const double bound = shortest_needle({p, d}, target_, r_min_);
          c.shortest_needle_mm = std::min(c.shortest_needle_mm, bound);
          return near = bound <= threshold;
        },
        until);
    if (walk.left_region_at > 0) ++c.tubes_stopped_by_region;
    return near;
  }

  // Each part ends the sweep when it was stopped or a needle was taken; otherwise it says it
  // finished, and the next part runs.
  SweepResult run() {
    if (one_piece_part()) return r_;
    r_.complete = true;
    if (two_arc_part()) return r_;
    r_.two_arcs_complete = true;
    if (lattice_part()) return r_;
    r_.lattice_complete = !r_.lattice_capped;
    return r_;
  }

 private:
  // Tube ends are walked every z mm; needles are checked at tube ends 2 mm apart along a tube
  // (every kCheckEvery-th): neighbouring ends give nearly the same needle.
  static constexpr double kZ = 0.5;
  static constexpr double kTipSpacing = 1.0;  // mm: the most between neighbouring tips on an axis
  static constexpr double kCoarse = 5.0;      // mm: the certificate's first bound along a tube
  static constexpr int kCheckEvery = 4;
  // The search over pieces: pieces kPiece mm long, straight or of the minimum radius in kPlanes
  // planes round the tangent; a pose in the same cell as one seen before (kCell mm, and kBin in
  // each component of its direction, about 5 degrees) is dropped; at most kMaxStates poses (about
  // 250 MB with the queue and the cells).
  static constexpr double kPiece = 5.0, kCell = 1.0, kBin = 0.09;
  static constexpr int kPlanes = 16;
  static constexpr std::size_t kMaxStates = 2'000'000;

  struct State {
    Pose pose;
    double used = 0;
    int parent = -1;
    int plane = -1;  // of the piece from the parent's pose to this one (-1 straight)
  };

  // Checks a needle of one or more pieces from tube end `start`; true when `found` takes it.
  // `blocked` counts what the blocked ones ran into. The first `traced` pieces have passed
  // first_blocked already (the search over pieces traces each piece as it adds it).
  bool try_needle(const Pose& start, const std::vector<Arc>& pieces, std::map<std::string, long>& blocked, int part,
                  std::size_t traced = 0) {
    for (std::size_t i = traced; i < pieces.size(); ++i) {
      const Arc& piece = pieces[i];
      if (piece.length <= 0) continue;
      if (const double s = first_blocked(env_, region_, piece); s >= 0) {
        ++blocked[obstacle_near(env_, region_, piece.point(s))];
        return false;
      }
    }
    double cost = 0;
    for (const auto& piece : pieces) {
      if (piece.length <= 0) continue;
      const ArcCheck chk = check_arc(env_, region_, kind_, piece, 0.0, piece.length);
      if (!chk.free) {
        ++blocked[obstacle_near(env_, region_, piece.point(std::min(piece.length, chk.free_to + 0.5)))];
        return false;
      }
      cost += chk.cost;
    }
    SweepCandidate cand;
    cand.tube = extend_tube(env_, region_, kind_, start, kZ);
    if (!cand.tube.ok) {
      ++blocked["the tube's recheck"];
      return false;
    }
    needle_.clear();
    for (const auto& piece : pieces)
      if (piece.length > 0) append_arc(needle_, piece);
    needle_.back().p = target_;
    cand.needle = needle_;
    cand.cost = cost + cand.tube.exterior_cost;
    cand.part = part;
    return found_(cand);
  }

  // Part 1: every tube from every tip on B's useful axes (1 mm apart) in the cone of the piercing
  // angle, walked outward; at its ends within reach, the two one-piece needles. The tube ends
  // within reach are kept for parts 2 and 3.
  bool one_piece_part() {
    const auto& b = env_.reach().b;
    for (std::size_t ci = 0; ci < b.size(); ++ci) {
      if (!useful_[ci]) continue;
      const auto& cyl = b[ci];
      const Vec3 u = cyl.direction, e1 = perpendicular(u), e2 = u.cross(e1);
      const int n = std::max(1, int(std::ceil(cyl.length / kTipSpacing)));
      for (int q = 0; q <= n; ++q) {
        if (stop_()) return true;
        const Vec3 tip = cyl.start + (cyl.length * q / n) * u;
        ++r_.tips;
        const Vec3 to_target = target_ - tip;
        if (to_target.norm() > l_needle_ + l_tube_) continue;
        for (const Vec3& c : cone_) {
          const Vec3 d = c.x() * e1 + c.y() * e2 + c.z() * u;
          // No tube end along d comes within l_needle of the target, or the target lies behind.
          const double along = std::clamp(to_target.dot(d), 0.0, l_tube_);
          if ((to_target - along * d).norm() > l_needle_ || to_target.dot(d) < 0) continue;
          ++r_.tubes;
          if (walk_tube(tip, d)) return true;
        }
      }
    }
    return false;
  }

  // One tube of part 1, from `tip` along d; true when a needle from one of its ends was taken.
  bool walk_tube(const Vec3& tip, const Vec3& d) {
    int ends_on_tube = 0, reachable_on_tube = 0;
    const TubeWalk walk = walk_ends(tip, d, [&](const Vec3& p) {
      ++r_.tube_ends;
      // The shortest needle with no obstacles at all (turning away and back when the target lies
      // inside the turning circle) says whether the target is within reach from here.
      const double bound = shortest_needle({p, d}, target_, r_min_);
      r_.shortest_needle_mm = std::min(r_.shortest_needle_mm, bound);
      if (bound > l_needle_) return false;
      ++r_.within_reach;
      if (reachable_on_tube++ % kCheckEvery == 0) two_arc_starts_.push_back({p, d});
      if (!turn_toward(p, d, target_, r_min_)) {
        ++r_.two_arcs_only;
        return false;
      }
      if (ends_on_tube++ % kCheckEvery != 0) return false;
      // The two one-piece needles: an arc tangent to the tube, or the turn then straight.
      for (const auto& pieces : one_piece_needles({p, d}, target_, r_min_, l_needle_)) {
        ++r_.needles_checked;
        if (try_needle({p, d}, pieces, r_.blocked_by, 1)) return true;
      }
      return false;
    });
    // The lobe rule ended this tube; whether it would have reached the region later says what the
    // rule cost.
    if (walk.left_region_at > 0 && ends_on_tube == 0 &&
        reaches_region_later(env_, region_, tip, d, walk.left_region_at, l_tube_, kZ))
      ++r_.tubes_leaving_lung_first;
    return walk.taken;
  }

  struct TubeWalk {
    bool taken = false;         // `end` returned true
    double left_region_at = 0;  // where the lobe rule ended the tube (0: it did not)
  };
  // Walks the tube from `tip` along d out of the airway, kZ at a time, while the tube rule holds
  // (clear of the tube's obstacles, not entering an airway again, not leaving the region beyond
  // the airway wall), and calls end(p) at each point where it may end and the needle start (in the
  // target's region, clear of the needle's obstacles) until end returns true; no farther than
  // `until` along it.
  template <class End>
  TubeWalk walk_ends(const Vec3& tip, const Vec3& d, End&& end, double until = INFINITY) {
    TubeWalk out;
    bool out_of_airway = false;
    const double length = std::min(l_tube_, until);
    for (double s = kZ; s <= length + 1e-9; s += kZ) {
      const Vec3 p = tip + s * d;
      if (env_.in_airway(p)) {
        if (out_of_airway) break;  // it would enter an airway again
        continue;
      }
      out_of_airway = true;
      if (!env_.tube_free(p)) break;
      if (env_.tube_leaves_region(region_, p - kZ * d, p)) {
        out.left_region_at = s;
        break;
      }
      if (env_.region_at(p) != region_ || !env_.needle_free(region_, p)) continue;
      if (end(p)) {
        out.taken = true;
        break;
      }
    }
    return out;
  }

  // Part 2: needles of two arcs (two_arc_needles) from the kept tube ends, taken in a fixed
  // shuffled order so that a stop part way leaves them sampled across the whole lattice rather
  // than from the first cylinders only.
  bool two_arc_part() {
    r_.two_arc_starts = long(two_arc_starts_.size());
    for (const std::size_t i : shuffled(two_arc_starts_.size())) {
      if (stop_()) return true;
      ++r_.two_arc_starts_tried;
      for (const auto& pieces : two_arc_needles(two_arc_starts_[i], target_, r_min_, l_needle_)) {
        ++r_.two_arc_needles_checked;
        if (try_needle(two_arc_starts_[i], pieces, r_.two_arc_blocked_by, 2)) return true;
      }
    }
    return false;
  }

  // Part 3: needles of many pieces, a best-first search over pieces from the same tube ends,
  // ordered by the length so far plus the shortest needle from there to the target with no
  // obstacles (a bound that never overestimates, so no needle within l_needle is pruned), each
  // piece free of obstacles. From every pose taken from the queue a needle is tried: its pieces,
  // then a one-piece needle to the target. The search ends when no new pose is within reach.
  bool lattice_part() {
    for (const Pose& start : two_arc_starts_) {
      if (!seen_.insert(cell_key(start)).second) continue;
      states_.push_back({start, 0.0, -1, -1});
      open_.push({shortest_needle(start, target_, r_min_), int(states_.size()) - 1});
    }
    while (!open_.empty()) {
      if (stop_()) return true;
      const int at = open_.top().second;
      open_.pop();
      ++r_.lattice_states;
      const State st = states_[std::size_t(at)];
      if (st.parent >= 0 && try_chain(st, at)) return true;
      if (states_.size() >= kMaxStates) {
        r_.lattice_capped = true;
        continue;
      }
      expand(st, at);
    }
    return false;
  }

  // The needle of state `at`'s chain of pieces, finished by a one-piece needle to the target.
  bool try_chain(const State& st, int at) {
    chain_.clear();
    int root = at;  // the tube end the chain of pieces starts from
    for (; states_[std::size_t(root)].parent >= 0; root = states_[std::size_t(root)].parent)
      chain_.push_back(
          piece_from(states_[std::size_t(states_[std::size_t(root)].parent)].pose, states_[std::size_t(root)].plane));
    std::reverse(chain_.begin(), chain_.end());
    for (auto& rest : one_piece_needles(st.pose, target_, r_min_, l_needle_ - st.used)) {
      rest.insert(rest.begin(), chain_.begin(), chain_.end());
      ++r_.lattice_needles_checked;
      if (try_needle(states_[std::size_t(root)].pose, rest, r_.lattice_blocked_by, 3, chain_.size())) return true;
    }
    return false;
  }

  // The free pieces from state `at` whose ends are new and still within reach, queued.
  void expand(const State& st, int at) {
    for (int k = -1; k < kPlanes; ++k) {
      const Arc piece = piece_from(st.pose, k);
      const Pose next{piece.point(kPiece), piece.tangent(kPiece)};
      const double bound = st.used + kPiece + shortest_needle(next, target_, r_min_);
      if (bound > l_needle_) continue;
      if (!seen_.insert(cell_key(next)).second) continue;
      if (first_blocked(env_, region_, piece) >= 0) continue;
      states_.push_back({next, st.used + kPiece, at, k});
      open_.push({bound, int(states_.size()) - 1});
    }
  }

  Arc piece_from(const Pose& from, int plane) const {
    Arc piece;
    piece.start = from.p;
    piece.dir = from.t;
    piece.length = kPiece;
    if (plane >= 0) {
      const Vec3 away = perpendicular(from.t), side = from.t.cross(away);
      piece.radius = r_min_;
      piece.normal = std::cos(2 * M_PI * plane / kPlanes) * away + std::sin(2 * M_PI * plane / kPlanes) * side;
    }
    return piece;
  }

  static std::uint64_t cell_key(const Pose& q) {
    const auto c = [](double x, double unit) { return std::uint64_t(std::int64_t(std::floor(x / unit)) & 0xfff); };
    return c(q.p.x(), kCell) | c(q.p.y(), kCell) << 12 | c(q.p.z(), kCell) << 24 | c(q.t.x() + 1.0, kBin) << 36 |
           c(q.t.y() + 1.0, kBin) << 44 | c(q.t.z() + 1.0, kBin) << 52;
  }

  const Environment& env_;
  int region_;
  CostKind kind_;
  Vec3 target_;
  const std::function<bool(const SweepCandidate&)>& found_;
  const std::function<bool()>& stop_;
  double r_min_, l_needle_, l_tube_;
  double angle_step_deg_;
  std::vector<Vec3> cone_;
  std::vector<bool> useful_;
  SweepResult r_;
  std::vector<Pose> needle_;             // try_needle's scratch
  std::vector<Pose> two_arc_starts_;     // tube ends within reach, 2 mm apart along each tube
  std::vector<State> states_;            // the search over pieces
  using Entry = std::pair<double, int>;  // (bound, state)
  std::priority_queue<Entry, std::vector<Entry>, std::greater<>> open_;
  std::unordered_set<std::uint64_t> seen_;
  std::vector<Arc> chain_;
};

}  // namespace

SweepResult sweep_tubes(const Environment& env, int region, CostKind kind, const Vec3& target, double angle_step_deg,
                        const std::function<bool(const SweepCandidate&)>& found, const std::function<bool()>& stop) {
  return Sweep(env, region, kind, target, angle_step_deg, found, stop).run();
}

ReachCertificate reach_certificate(const Environment& env, int region, const Vec3& target, double angle_step_deg) {
  const std::function<bool(const SweepCandidate&)> no_needles;  // certify() takes none
  const std::function<bool()> no_stop;
  return Sweep(env, region, CostKind::risk, target, angle_step_deg, no_needles, no_stop).certify();
}

std::string ReachCertificate::explain(const Environment& env) const {
  if (!certified) return {};
  const auto& robot = env.robot();
  const auto mm = [](double x) { return std::to_string(int(std::lround(x))); };
  if (tips_near == 0)
    return "certified out of reach: no bronchoscope tip on B comes within l_needle + l_tube (" +
           mm(robot.needle_max_length_mm + robot.tube_max_length_mm) + " mm) of the target";
  if (tubes == 0)
    return "certified out of reach: every piercing tube from the " + std::to_string(tips_near) +
           " bronchoscope tips within l_needle + l_tube of the target points away from it";
  // Under the lobe rule the tube's own limits are part of the proof: say so, and how many tubes it ended.
  const std::string rule =
      env.tube_rule().region == TubeRegion::lobe
          ? "; the tube kept inside the target's region beyond the airway wall and clear of the fissures "
            "(tube_region lobe), which ended " +
                std::to_string(tubes_stopped_by_region) + " of the tubes walked"
          : std::string();
  return "certified out of reach: from no piercing tube of B (" + std::to_string(tubes) + " directions from " +
         std::to_string(tips_near) + " tips) does a needle reach the target even with no obstacles: it would be " +
         (std::isfinite(shortest_needle_mm) ? "at least " + mm(shortest_needle_mm) + " mm long"
                                            : std::string("longer than half a circle of the minimum radius")) +
         " (l_needle " + mm(robot.needle_max_length_mm) + " mm)" + rule;
}

// Long because it writes the miss's account from the sweep's counts part by part, in the order a
// reader needs them; each part is one sentence.
MissReason SweepResult::reason() const {
  if (tips == 0) return MissReason::out_of_reach;
  if (tube_ends == 0) return tubes_leaving_lung_first > 0 ? MissReason::tube_leaves_lobe : MissReason::no_tube_end;
  if (within_reach == 0) return MissReason::out_of_reach;
  return MissReason::walled_in;
}

std::string SweepResult::walled_in() const {
  const auto most_often = [](const std::map<std::string, long>& blocked) {
    std::string worst;
    long most = 0;
    for (const auto& [k, v] : blocked)
      if (v > most) most = v, worst = k;
    return worst.empty() ? std::string("none") : worst + " (" + std::to_string(most) + ")";
  };
  std::string out = "walled in: " + std::to_string(within_reach) + " tube ends are within the needle's reach";
  if (within_reach == two_arcs_only)
    out +=
        ", all with the target inside the needle's turning circle, so that only a needle of two or more arcs (turning "
        "away, then back) reaches it";
  else
    out += (two_arcs_only ? " (" + std::to_string(two_arcs_only) + " of them only for a needle of two or more arcs)"
                          : std::string()) +
           ", and every one-piece needle from them (" + std::to_string(needles_checked) +
           " checked) runs into an obstacle, most often " + most_often(blocked_by);
  if (two_arc_starts_tried > 0) {
    out += "; every needle of two arcs (" + std::to_string(two_arc_needles_checked) + " checked, from " +
           (two_arcs_complete ? "all " + std::to_string(two_arc_starts) + " tube ends 2 mm apart"
                              : std::to_string(two_arc_starts_tried) + " of " + std::to_string(two_arc_starts) +
                                    " tube ends 2 mm apart before the time ran out") +
           ") runs into an obstacle, most often " + most_often(two_arc_blocked_by);
  }
  if (lattice_states > 0)
    out += "; a search over needles of 5 mm pieces from those ends " +
           std::string(lattice_complete ? "ran out of poses within reach"
                       : lattice_capped ? "reached its cap of poses"
                                        : "was stopped by the time limit") +
           " after " + std::to_string(lattice_states) + " poses, and every needle it tried (" +
           std::to_string(lattice_needles_checked) + ") runs into an obstacle, most often " +
           most_often(lattice_blocked_by);
  return out;
}

std::string SweepResult::explain(const Environment& env) const {
  const auto& robot = env.robot();
  const auto mm = [](double x) { return std::to_string(int(std::lround(x))); };
  const bool lobe_rule = env.tube_rule().region == TubeRegion::lobe;
  const std::string lattice = "tubes swept from " + std::to_string(tips) + " bronchoscope tips on B's axes, " +
                              std::to_string(tubes) + " directions in all, clear of " +
                              (env.tube_avoids_fissures() ? "large vessels and fissures" : "large vessels") +
                              (lobe_rule ? " and inside the target's region beyond the airway wall" : "");
  // What the lobe rule cost (tube_region lobe): tubes that reach the region only from outside it.
  const std::string left_first = std::to_string(tubes_leaving_lung_first) +
                                 " tube(s) reach it only after leaving the "
                                 "lung or the target's lobe beyond the airway wall (tube_region lobe)";
  if (tips == 0)
    return "no cylinder of B that lies against the lung comes within l_needle + l_tube (" +
           mm(robot.needle_max_length_mm + robot.tube_max_length_mm) + " mm) of the target";
  if (tube_ends == 0 && tubes_leaving_lung_first > 0)
    return "every tube that reaches the target's lobe from B leaves the lung first: " + left_first +
           ", and no other "
           "tube ends inside the target's region clear of obstacles (" +
           lattice + ")";
  if (tube_ends == 0)
    return "no piercing tube from B ends inside the target's region clear of obstacles (" + lattice + ")";
  if (within_reach == 0)
    return "no tube end lies within the needle's reach even with no obstacles: the shortest needle would be " +
           (std::isfinite(shortest_needle_mm) ? "at least " + mm(shortest_needle_mm) + " mm"
                                              : std::string("longer than half a circle of the minimum radius")) +
           " (l_needle " + mm(robot.needle_max_length_mm) + " mm; " + std::to_string(tube_ends) + " tube ends" +
           (tubes_leaving_lung_first > 0 ? "; " + left_first : std::string()) + ", " + lattice + ")";
  std::string out = walled_in();
  if (tubes_leaving_lung_first > 0) out += "; " + left_first;
  return out + " (" + lattice + ")";
}

}  // namespace lungplan::planner
