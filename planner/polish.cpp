#include "planner/polish.hpp"

#include <chrono>
#include <cmath>

namespace lungplan::planner {

namespace {

// Arcs that are exactly of the minimum radius come back from arc_through a hair sharper after
// rounding; the verifier allows 2 %.
constexpr double kRadiusSlack = 1 - 1e-7;

}  // namespace

std::vector<Vec3> fit_waypoints(const std::vector<Pose>& needle, double r_min, double tolerance) {
  const std::size_t n = needle.size();
  if (n < 2) return {};
  std::vector<double> along(n, 0.0);  // chord length from the start: an arc's length within 1e-6 mm
  for (std::size_t i = 1; i < n; ++i) along[i] = along[i - 1] + (needle[i].p - needle[i - 1].p).norm();
  std::vector<Vec3> out;
  Pose at = needle.front();
  for (std::size_t i = 0; i + 1 < n;) {
    std::size_t reach = i;
    Arc kept;
    for (std::size_t j = i + 1; j < n; ++j) {
      const auto arc = arc_through(at.p, at.t, needle[j].p, r_min * kRadiusSlack);
      if (!arc) break;
      bool close = true;
      for (std::size_t m = i + 1; m < j && close; ++m)
        close = (arc->point(along[m] - along[i]) - needle[m].p).norm() <= tolerance;
      if (!close) break;
      reach = j, kept = *arc;
    }
    if (reach == i) return {};
    out.push_back(needle[reach].p);
    at = {needle[reach].p, kept.tangent(kept.length)};
    i = reach;
  }
  return out;
}

std::optional<std::vector<Arc>> arcs_through(const Pose& start, const std::vector<Vec3>& waypoints, double r_min) {
  std::vector<Arc> out;
  Pose at = start;
  for (const Vec3& w : waypoints) {
    const auto arc = arc_through(at.p, at.t, w, r_min * kRadiusSlack);
    if (!arc) return std::nullopt;
    out.push_back(*arc);
    at = {w, arc->tangent(arc->length)};
  }
  return out;
}

std::vector<Vec3> split_long_arcs(const Pose& start, const std::vector<Vec3>& waypoints, double r_min, double piece) {
  const auto arcs = arcs_through(start, waypoints, r_min);
  if (!arcs) return waypoints;
  std::vector<Vec3> out;
  for (std::size_t i = 0; i < arcs->size(); ++i) {
    const Arc& a = (*arcs)[i];
    const int n = std::max(1, int(std::ceil(a.length / piece)));
    for (int k = 1; k < n; ++k) out.push_back(a.point(a.length * k / n));
    out.push_back(waypoints[i]);
  }
  return out;
}

json Polished::to_json() const {
  return {{"cost_before", cost_before},
          {"cost", cost},
          {"needle_clearance_before_mm", clearance_before_mm},
          {"needle_clearance_mm", clearance_mm},
          {"pieces_before", pieces_before},
          {"pieces", pieces},
          {"evaluations", evaluations},
          {"time_s", time_s}};
}

namespace {

// A candidate: the needle's start pose and its waypoints, the target last (never moved).
struct State {
  Pose start;
  std::vector<Vec3> waypoints;
};

struct Score {
  double cost = INFINITY, clearance = -INFINITY;
  std::vector<Arc> arcs;
  TubeResult tube;
};

// Lower cost at no less clearance, or more clearance at no more cost.
bool better(const Score& a, const Score& b) {
  const double eps = 1e-9 * std::max(1.0, std::abs(b.cost));
  return (a.cost < b.cost - eps && a.clearance >= b.clearance - 1e-9) ||
         (a.cost <= b.cost + eps && a.clearance > b.clearance + 1e-6);
}

class Polisher {
 public:
  Polisher(const Environment& env, int region, CostKind kind, double tube_step, const std::function<bool()>& stop)
      : env_(env), region_(region), kind_(kind), tube_step_(tube_step), stop_(stop) {}

  // The plan's score with every constraint checked; nullopt when one fails or when the cost
  // already exceeds `cap` (no move that costs more is kept).
  std::optional<Score> evaluate(const State& s, double cap = INFINITY) {
    ++evaluations_;
    const RobotSettings& rb = env_.robot();
    auto arcs = arcs_through(s.start, s.waypoints, rb.needle_min_radius_mm);
    if (!arcs) return std::nullopt;
    double length = 0;
    for (const Arc& a : *arcs) length += a.length;
    if (length > rb.needle_max_length_mm || length < 1.0) return std::nullopt;
    Score out;
    out.cost = 0;
    out.clearance = INFINITY;
    for (const Arc& a : *arcs) {
      double nearest = INFINITY;
      const ArcCheck chk = check_arc(env_, region_, kind_, a, 0.0, a.length, &nearest);
      if (!chk.free) return std::nullopt;
      out.cost += chk.cost;
      out.clearance = std::min(out.clearance, nearest);
      if (out.cost > cap) return std::nullopt;
    }
    out.tube = extend_tube(env_, region_, kind_, s.start, tube_step_);
    if (!out.tube.ok) return std::nullopt;
    out.cost += out.tube.exterior_cost;
    if (out.cost > cap) return std::nullopt;
    out.arcs = std::move(*arcs);
    return out;
  }

  // One try: kept (into s and score) when better.
  bool attempt(State& s, Score& score, const State& moved) {
    auto got = evaluate(moved, score.cost + 1e-9 * std::max(1.0, std::abs(score.cost)));
    if (!got || !better(*got, score)) return false;
    s = moved, score = std::move(*got);
    return true;
  }

  // Every move at step `h` (mm, and degrees for the direction), each kept at once when it helps;
  // whether one did.
  bool poll(State& s, Score& score, double h) {
    bool moved = false;
    const Vec3 axes[3] = {Vec3::UnitX(), Vec3::UnitY(), Vec3::UnitZ()};
    for (std::size_t w = s.waypoints.size() - 1; w-- > 0 && !done();) {
      State fewer = s;
      fewer.waypoints.erase(fewer.waypoints.begin() + std::ptrdiff_t(w));
      moved |= attempt(s, score, fewer);
    }
    for (int k = 0; k < 6 && !done(); ++k) {
      State t = s;
      t.start.p += (k % 2 ? -h : h) * axes[k / 2];
      moved |= attempt(s, score, t);
    }
    const double a = h * M_PI / 180.0;
    for (int k = 0; k < 4 && !done(); ++k) {
      State t = s;
      t.start.t = tilted(s.start.t, std::cos(a), std::sin(a), k * M_PI / 2).normalized();
      moved |= attempt(s, score, t);
    }
    for (std::size_t w = 0; w + 1 < s.waypoints.size(); ++w)
      for (int k = 0; k < 6 && !done(); ++k) {
        State t = s;
        t.waypoints[w] += (k % 2 ? -h : h) * axes[k / 2];
        moved |= attempt(s, score, t);
      }
    return moved;
  }

  bool done() { return evaluations_ >= kPolishEvaluations || ((evaluations_ & 15) == 0 && stop_ && stop_()); }
  long evaluations() const { return evaluations_; }

 private:
  const Environment& env_;
  int region_;
  CostKind kind_;
  double tube_step_;
  const std::function<bool()>& stop_;
  long evaluations_ = 0;
};

}  // namespace

std::optional<Polished> polish(const Environment& env, int region, CostKind kind, double tube_step_mm,
                               const std::vector<Pose>& needle, const std::function<bool()>& stop) {
  const auto t0 = std::chrono::steady_clock::now();
  const double r_min = env.robot().needle_min_radius_mm;
  State s{needle.empty() ? Pose{} : needle.front(), fit_waypoints(needle, r_min)};
  if (s.waypoints.empty()) return std::nullopt;
  const int fitted = int(s.waypoints.size());
  s.waypoints = split_long_arcs(s.start, s.waypoints, r_min, kPieceMm);
  Polisher p(env, region, kind, tube_step_mm, stop);
  auto score = p.evaluate(s);
  if (!score) return std::nullopt;
  Polished out;
  out.cost_before = score->cost;
  out.clearance_before_mm = score->clearance;
  out.pieces_before = fitted;
  for (double h = kFirstStepMm; h >= kLastStepMm && !p.done();)
    if (!p.poll(s, *score, h)) h *= 0.5;
  out.cost = score->cost;
  out.clearance_mm = score->clearance;
  out.pieces = int(s.waypoints.size());
  out.tube = score->tube;
  for (const Arc& a : score->arcs) append_arc(out.needle, a);
  out.needle.back().p = needle.back().p;
  out.evaluations = p.evaluations();
  out.time_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return out;
}

}  // namespace lungplan::planner
