#include "planner/margin.hpp"

#include <chrono>
#include <cmath>

#include "planner/kinematics.hpp"
#include "planner/search.hpp"

namespace lungplan::planner {

namespace {

bool pieces_free(const Environment& env, int region, const std::vector<Arc>& pieces) {
  for (const Arc& piece : pieces)
    if (piece.length > 0 && !check_arc(env, region, CostKind::length, piece, 0.0, piece.length).free) return false;
  return true;
}

// The largest level every one of kMarginDirections starts survives; `start(level, k)` gives the k-th
// moved start. Stops at the first failure, or when `out_of_time()`.
template <std::size_t N, class Start, class Clock>
double survived(const double (&levels)[N], Start start, const Environment& env, int region, const Vec3& target,
                Margin& m, Clock out_of_time) {
  double kept = 0;
  for (const double level : levels) {
    for (int k = 0; k < kMarginDirections; ++k) {
      if (out_of_time()) {
        m.complete = false;
        return kept;
      }
      ++m.starts_planned;
      if (!needle_to(env, region, start(level, k), target)) return kept;
    }
    kept = level;
  }
  return kept;
}

}  // namespace

double margin_weighted(double risk, const Margin& m) { return (risk + 1) / (1 + m.base_mm + 0.5 * m.direction_deg); }

json Margin::to_json() const {
  return {{"base_mm", base_mm},          {"direction_deg", direction_deg},
          {"own_start_shot", own_start}, {"starts_planned", starts_planned},
          {"complete", complete},        {"time_s", time_s}};
}

std::optional<std::vector<Arc>> needle_to(const Environment& env, int region, const Pose& start, const Vec3& target) {
  const RobotSettings& rb = env.robot();
  if (!env.needle_free(region, start.p)) return std::nullopt;
  if (shortest_needle(start, target, rb.needle_min_radius_mm) > rb.needle_max_length_mm) return std::nullopt;
  for (auto& pieces : one_piece_needles(start, target, rb.needle_min_radius_mm, rb.needle_max_length_mm))
    if (pieces_free(env, region, pieces)) return pieces;
  for (auto& pieces : two_arc_needles(start, target, rb.needle_min_radius_mm, rb.needle_max_length_mm))
    if (pieces_free(env, region, pieces)) return pieces;
  return std::nullopt;
}

namespace {

struct TubeAxis {
  Vec3 base, start, u;
  double length;
};

TubeAxis tube_axis(const Plan& plan) {
  const Vec3 base = plan.tube.front().p, start = plan.needle.front().p;
  const double length = (start - base).norm();
  return {base, start, length > 1e-9 ? Vec3((start - base) / length) : plan.needle.front().t, length};
}

}  // namespace

Pose moved_start(const Plan& plan, double mm, int k) {
  const TubeAxis a = tube_axis(plan);
  const Vec3 e1 = perpendicular(a.u), e2 = a.u.cross(e1);
  const Vec3 shifts[kMarginDirections] = {a.u, -a.u, e1, -e1, e2, -e2};
  return {a.start + mm * shifts[k % kMarginDirections], a.u};
}

Pose turned_start(const Plan& plan, double deg, int k) {
  const TubeAxis a = tube_axis(plan);
  const double angle = deg * M_PI / 180.0;
  const Vec3 d = tilted(a.u, std::cos(angle), std::sin(angle), 2.0 * M_PI * k / kMarginDirections);
  return {a.base + a.length * d, d};
}

Margin robustness_margin(const Environment& env, int region, const Plan& plan, double budget_s) {
  Margin m;
  if (!plan.found() || plan.tube.empty() || plan.needle.empty()) return m;
  const auto t0 = std::chrono::steady_clock::now();
  const auto elapsed = [&] { return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count(); };
  const auto out_of_time = [&] { return elapsed() > budget_s; };
  m.own_start = needle_to(env, region, plan.needle.front(), plan.target).has_value();
  const auto moved = [&](double mm, int k) { return moved_start(plan, mm, k); };
  const auto turned = [&](double deg, int k) { return turned_start(plan, deg, k); };
  m.base_mm = survived(kLevelsMm, moved, env, region, plan.target, m, out_of_time);
  m.direction_deg = survived(kLevelsDeg, turned, env, region, plan.target, m, out_of_time);
  m.time_s = elapsed();
  return m;
}

}  // namespace lungplan::planner
