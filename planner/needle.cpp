#include "planner/needle.hpp"

#include <chrono>
#include <cmath>
#include <cstdlib>
#include <vector>

#include <ompl/base/PlannerTerminationCondition.h>
#include <ompl/util/RandomNumbers.h>

#include "core/artifacts.hpp"
#include "core/error.hpp"
#include "core/fs.hpp"
#include "planner/forward.hpp"
#include "planner/search.hpp"

namespace lungplan::planner {

namespace {

constexpr double kRigidTolerance = 1e-3;  // |R^T R - I| and |det R - 1|, and the last row
constexpr int kRadiusBisections = 40;
constexpr int kRimSamples = 720;  // the goal ball's rim, every half degree
constexpr int kRefinements = 40;
constexpr double kAimFraction = 0.9;  // the six aims round the target, this share of the tolerance from it

std::vector<double> numbers_in(const std::string& text, const std::string& where) {
  std::vector<double> out;
  std::string token;
  const auto flush = [&] {
    if (token.empty()) return;
    char* end = nullptr;
    const double v = std::strtod(token.c_str(), &end);
    if (end != token.c_str() + token.size() || !std::isfinite(v))
      throw_input(where + ": '" + token + "' is not a finite number");
    out.push_back(v);
    token.clear();
  };
  for (const char c : text) {
    if (c == ' ' || c == '\t' || c == '\n' || c == '\r' || c == ',')
      flush();
    else
      token.push_back(c);
  }
  flush();
  return out;
}

class NeedleSearch final : public Search {
 public:
  // aims: the points to plan to (the target, or points within the goal tolerance of it), the
  // tree grows toward the first.
  NeedleSearch(const Environment& env, const std::vector<PlanRequest>& aims, int region, const SearchSeed& seed,
               BestPlan& best, const Pose& start, bool reachable)
      : env_(env),
        aims_(aims),
        region_(region),
        index_(seed.index),
        rng_(seed.seed),
        best_(best),
        start_(start),
        reachable_(reachable),
        clock_(seed.start),
        tree_(env, aims.front(), region, rng_, best, counters_, seed.start) {}

  void run(const ompl::base::PlannerTerminationCondition& ptc) override {
    if (!reachable_) return;  // the reach bound is the certificate: nothing to search
    if (index_ == 0) shots();
    const TubeResult none;  // no tube: the tree's root is the start itself, at no cost
    const Settings& settings = aims_.front().settings;
    while (!ptc() && !best_.stop.load() && !out_of_iterations(settings, counters_)) tree_.grow(ptc, none, start_);
  }

  Counters counters() const override { return counters_; }

 private:
  // The tube sweep's needles from the start itself to each aim: the arc through it and the turn
  // then straight, then two arcs (a turn, then one of those), made only when the first two are
  // blocked.
  void shots() {
    const double r_min = env_.robot().needle_min_radius_mm, max_len = env_.robot().needle_max_length_mm;
    for (const PlanRequest& aim : aims_)
      for (const auto& pieces : one_piece_needles(start_, aim.target, r_min, max_len)) {
        try_shot(aim, pieces);
        if (best_.stop.load()) return;
      }
    for (const PlanRequest& aim : aims_)
      for (const auto& pieces : two_arc_needles(start_, aim.target, r_min, max_len)) {
        try_shot(aim, pieces);
        if (best_.stop.load()) return;
      }
  }

  // One shot: offered when every piece is free.
  void try_shot(const PlanRequest& aim, const std::vector<Arc>& pieces) {
    ++counters_.shots;
    double cost = 0;
    for (const Arc& piece : pieces) {
      if (piece.length <= 0) continue;
      const ArcCheck chk = check_arc(env_, region_, aim.settings.cost, piece, 0.0, piece.length);
      if (!chk.free) {
        ++counters_.shot_collisions;
        return;
      }
      cost += chk.cost;
    }
    std::vector<Pose> needle;
    for (const Arc& piece : pieces)
      if (piece.length > 0) append_arc(needle, piece);
    if (needle.empty()) return;
    needle.back().p = aim.target;
    const double now = std::chrono::duration<double>(std::chrono::steady_clock::now() - clock_).count();
    best_.offer(env_, aim, needle, TubeResult{}, cost, now, counters_);
  }

  const Environment& env_;
  const std::vector<PlanRequest>& aims_;
  int region_;
  int index_;
  ompl::RNG rng_;
  BestPlan& best_;
  Pose start_;
  bool reachable_;
  std::chrono::steady_clock::time_point clock_;
  Counters counters_;
  NeedleTree tree_;
};

class NeedleOnlyPlanner final : public Planner {
 public:
  explicit NeedleOnlyPlanner(const Environment& env) : Planner(env, PlannerKind::needle_only) {
    if (!env.needle_start()) throw_internal("the needle-only planner needs the environment's needle start");
  }

  void setup() override {
    Planner::setup();
    const auto& rb = env_.robot();
    const double tol = req_.settings.goal_tolerance_mm;
    bound_ = reach_bound(start(), req_.target, rb.needle_min_radius_mm, rb.needle_max_length_mm, tol);
    // The aims: the target when a needle reaches it, else the point of the goal ball the shortest
    // needle reaches; then, within the tolerance, six more round the target. Each in the
    // target's region, clear of obstacles and reached by a needle of the robot's length.
    aims_.clear();
    const auto aim_at = [&](const Vec3& p) {
      if (env_.region_at(p) != region_ || !env_.target_problem(p, req_.settings.target_margin_mm).empty()) return;
      if (shortest_needle(start(), p, rb.needle_min_radius_mm) > rb.needle_max_length_mm) return;
      for (const PlanRequest& a : aims_)
        if ((a.target - p).norm() < 1e-6) return;
      PlanRequest aim = req_;
      aim.target = p;
      aims_.push_back(std::move(aim));
    };
    aim_at(req_.target);
    if (tol > 0) {
      aim_at(bound_.nearest);
      for (int axis = 0; axis < 3; ++axis)
        for (const double side : {kAimFraction, -kAimFraction}) aim_at(req_.target + side * tol * Vec3::Unit(axis));
    }
    if (aims_.empty()) aims_.push_back(req_);  // nothing to aim at: the tree grows toward the target
  }

 protected:
  bool solves(const PlanRequest& request) const override { return request.start.has_value(); }
  std::string problem_with(const PlanRequest& request) const override {
    const double d = (request.target - start().p).norm(), max_len = env_.robot().needle_max_length_mm;
    if (d > max_len + request.settings.goal_tolerance_mm)
      return "it lies " + message_number(d) + " mm from the start pose, farther than the needle's " +
             message_number(max_len) + " mm" +
             (request.settings.goal_tolerance_mm > 0
                  ? " and the goal tolerance's " + message_number(request.settings.goal_tolerance_mm) + " mm"
                  : "");
    return {};
  }

  std::unique_ptr<Search> make_search(const SearchSeed& seed, BestPlan& best) override {
    return std::make_unique<NeedleSearch>(env_, aims_, region_, seed, best, start(),
                                          bound_.reachable(env_.robot().needle_max_length_mm));
  }

  Miss explain_miss(const Counters& counters, const BestPlan& best) const override {
    const auto& rb = env_.robot();
    if (!bound_.reachable(rb.needle_max_length_mm)) {
      const double tol = req_.settings.goal_tolerance_mm;
      std::string text =
          "outside the needle's reachable set from the start pose: the shortest needle of radius " +
          message_number(rb.needle_min_radius_mm) + " mm or more to it" +
          (tol > 0 ? " or to any point within " + message_number(tol) + " mm of it" : "") + " is " +
          (std::isfinite(bound_.shortest_mm) ? message_number(bound_.shortest_mm) + " mm" : "impossible") +
          ", the needle is " + message_number(rb.needle_max_length_mm) + " mm";
      text +=
          bound_.radius_that_reaches_mm > 0
              ? "; a needle of radius " + message_number(bound_.radius_that_reaches_mm) + " mm or less would reach it"
              : "; no radius reaches it (it lies behind the start)";
      return {MissReason::out_of_reach, text};
    }
    std::string text = "no needle from the start pose reached the target: the " + std::to_string(counters.shots) +
                       " one- and two-arc shots are blocked (" + std::to_string(counters.shot_collisions) +
                       "), and the needle trees grew " + std::to_string(counters.nodes) + " nodes in " +
                       std::to_string(counters.iterations) + " iterations (" + std::to_string(counters.collisions) +
                       " steps blocked)";
    if (!best.last_violation.empty()) text += "; a candidate failed verification: " + best.last_violation;
    return {MissReason::trees_missed, text};
  }

  void add_details(Plan& out, const BestPlan&) const override {
    // A found plan was assembled and verified ending at its aim; it is the target's plan.
    out.given_start = GivenStart{env_.start_clearance_waived_mm(), req_.settings.goal_tolerance_mm};
    if (out.found() && !out.needle.empty()) {
      out.details["goal"] = {{"tolerance_mm", out.given_start->goal_tolerance_mm},
                             {"needle_end", lungplan::to_json(out.needle.back().p)},
                             {"needle_end_from_target_mm", (out.needle.back().p - req_.target).norm()}};
    }
    out.target = req_.target;
    out.details["start_pose"] = {{"position", lungplan::to_json(start().p)},
                                 {"direction", lungplan::to_json(start().t)}};
    out.details["reach_bound"] = {
        {"shortest_needle_mm", std::isfinite(bound_.shortest_mm) ? json(bound_.shortest_mm) : json(nullptr)},
        {"largest_radius_that_reaches_mm", bound_.radius_that_reaches_mm}};
  }

 private:
  const Pose& start() const { return *env_.needle_start(); }
  ReachBound bound_;
  std::vector<PlanRequest> aims_;
};

}  // namespace

Pose read_start_pose(const std::filesystem::path& file, Frame frame) {
  const std::string where = "start pose '" + file.string() + "'";
  const std::vector<double> v = numbers_in(fs::read_text(file), where);
  if (v.size() != 16)
    throw_input(where + " holds " + std::to_string(v.size()) + " numbers, not the 16 of a 4 x 4 matrix");
  Mat3 r;
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) r(i, j) = v[std::size_t(4 * i + j)];
  const Vec3 t(v[3], v[7], v[11]);
  if (std::abs(v[12]) > kRigidTolerance || std::abs(v[13]) > kRigidTolerance || std::abs(v[14]) > kRigidTolerance ||
      std::abs(v[15] - 1) > kRigidTolerance)
    throw_input(where + " is not a rigid transform: its last row is not 0 0 0 1");
  const double off = (r.transpose() * r - Mat3::Identity()).cwiseAbs().maxCoeff();
  if (off > kRigidTolerance)
    throw_input(where + " is not a rigid transform: its rotation is not orthonormal (R^T R differs from I by " +
                message_number(off) + ")");
  if (std::abs(r.determinant() - 1) > kRigidTolerance)
    throw_input(where + " is not a rigid transform: its rotation's determinant is " + message_number(r.determinant()) +
                " (a reflection)");
  return {to_lps(t, frame), to_lps(r.col(2), frame).normalized()};
}

std::string start_problem(const Mask& lungs, const Mask& obstacles, const Pose& start) {
  const Grid& g = lungs.grid;
  const Index3 c = g.nearest_index(start.p);
  if (!g.contains(c[0], c[1], c[2])) return "it lies outside the volume";
  if (lungs(c[0], c[1], c[2]) == 0) return "it lies outside the lungs";
  if (obstacles.grid.same_as(g) && obstacles(c[0], c[1], c[2]) == obstacle::vessel)
    return "it lies inside a large vessel";
  return {};
}

BallPoint shortest_into_ball(const Pose& from, const Vec3& x, double tolerance, double r) {
  BallPoint best{x, shortest_needle(from, x, r)};
  if (tolerance <= 0) return best;
  // In the plane: a along the start's direction, h toward x (signed; e when x lies on the axis).
  const Vec3 v = x - from.p, w = v - v.dot(from.t) * from.t;
  const double a0 = v.dot(from.t), h0 = w.norm();
  const Vec3 e = h0 > 1e-9 ? Vec3(w / h0) : perpendicular(from.t);
  const double rim = tolerance * (1 - 1e-6);  // just inside the ball
  const auto consider = [&](double a, double h) {
    const Vec3 p = from.p + a * from.t + h * e;
    const double len = shortest_needle(from, p, r);
    if (len < best.shortest_mm) best = {p, len};
    return len;
  };
  const auto on_rim = [&](double phi) { return consider(a0 + rim * std::cos(phi), h0 + rim * std::sin(phi)); };
  // The rim, then a golden-section refinement round its best sample.
  const double step = 2 * M_PI / kRimSamples;
  int best_k = 0;
  double best_len = INFINITY;
  for (int k = 0; k < kRimSamples; ++k)
    if (const double len = on_rim(k * step); len < best_len) best_len = len, best_k = k;
  if (std::isfinite(best_len)) {
    const double golden = 0.5 * (std::sqrt(5.0) - 1);
    double lo = (best_k - 1) * step, hi = (best_k + 1) * step;
    for (int i = 0; i < kRefinements; ++i) {
      const double m1 = hi - golden * (hi - lo), m2 = lo + golden * (hi - lo);
      if (on_rim(m1) < on_rim(m2))
        hi = m2;
      else
        lo = m1;
    }
  }
  // Where each turning circle (centre (0, +-r), radius r) meets the rim, just outside the circle:
  // there the needle is a single arc, shorter than anything just inside.
  for (const double side : {1.0, -1.0}) {
    const double ca = -a0, ch = side * r - h0;  // the circle's centre from the disc's
    const double d = std::hypot(ca, ch);
    if (d < 1e-12) continue;
    const double c = (r * r + d * d - rim * rim) / (2 * r * d);
    if (c > 1 || c < -1) continue;
    const double toward = std::atan2(-ch, -ca), half = std::acos(c);  // from the circle's centre to the disc's
    for (const double psi : {toward - half, toward + half}) {
      const double out = r * (1 + 1e-9);
      const double a = out * std::cos(psi), h = side * r + out * std::sin(psi);
      if (std::hypot(a - a0, h - h0) <= tolerance) consider(a, h);
    }
  }
  return best;
}

ReachBound reach_bound(const Pose& from, const Vec3& x, double r_min, double max_length, double tolerance) {
  ReachBound b;
  const BallPoint ball = shortest_into_ball(from, x, tolerance, r_min);
  b.shortest_mm = ball.shortest_mm;
  b.nearest = ball.point;
  if (b.shortest_mm <= max_length) {
    b.radius_that_reaches_mm = r_min;
    return b;
  }
  // The shortest needle grows with the radius: bisect for the largest radius that still reaches.
  const auto reaches = [&](double radius) {
    return shortest_into_ball(from, x, tolerance, radius).shortest_mm <= max_length;
  };
  double lo = 1e-3, hi = r_min;
  if (!reaches(lo)) return b;
  for (int i = 0; i < kRadiusBisections; ++i) {
    const double mid = 0.5 * (lo + hi);
    (reaches(mid) ? lo : hi) = mid;
  }
  b.radius_that_reaches_mm = lo;
  return b;
}

std::optional<Pose> given_start_pose(const Settings& settings, Frame frame, const Mask& lungs, const Mask& obstacles) {
  if (!plans_from_given_start(settings.planner)) return std::nullopt;
  const std::string& file = settings.start_pose.value();  // planner::validate: needle_only has one
  const Pose start = read_start_pose(file, frame);
  if (const auto problem = start_problem(lungs, obstacles, start); !problem.empty())
    throw_input("start pose '" + file + "': " + problem);
  return start;
}

std::unique_ptr<Planner> make_needle_only_planner(const Environment& env) {
  return std::make_unique<NeedleOnlyPlanner>(env);
}

}  // namespace lungplan::planner
