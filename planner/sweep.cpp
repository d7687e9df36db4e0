#include "planner/sweep.hpp"

#include <algorithm>
#include <cmath>

#include "segmentation/segment.hpp"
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
        const char* what = o == segmentation::kObstacleVessel    ? "a large vessel"
                           : o == segmentation::kObstacleAirway  ? "an airway"
                           : o == segmentation::kObstacleFissure ? "a fissure"
                           : label == 0                          ? "the lung's edge"
                           : label != region                     ? "the lobe's boundary"
                                                                 : nullptr;
        if (what) best = d, kind = what;
      }
  return kind;
}

void append_arc(std::vector<Pose>& out, const Arc& a) {
  const int steps = std::max(1, int(std::ceil(a.length / 0.25)));
  for (int k = out.empty() ? 0 : 1; k <= steps; ++k) {
    const double s = a.length * k / steps;
    out.push_back({a.point(s), a.tangent(s)});
  }
}

}  // namespace

SweepResult sweep_tubes(const Environment& env, int region, CostKind kind, const Vec3& target, double angle_step_deg,
                        const std::function<bool(const SweepCandidate&)>& found, const std::function<bool()>& stop) {
  SweepResult r;
  const auto& robot = env.robot();
  const double r_min = robot.needle_min_radius_mm, l_needle = robot.needle_max_length_mm, l_tube = robot.tube_max_length_mm;
  const double max_angle = robot.tube_max_angle_deg * M_PI / 180.0;
  const std::vector<Vec3> cone = cone_directions(max_angle, std::max(0.1, angle_step_deg) * M_PI / 180.0);
  const std::vector<bool> useful = useful_cylinders(env, target);
  const auto& b = env.reach().b;
  const double z = 0.5;
  // Needles are checked at tube ends 2 mm apart along a tube: neighbouring ends give nearly the
  // same needle.
  constexpr int kCheckEvery = 4;
  std::vector<Pose> needle;
  for (std::size_t ci = 0; ci < b.size(); ++ci) {
    if (!useful[ci]) continue;
    const auto& cyl = b[ci];
    const Vec3 u = cyl.direction, e1 = perpendicular(u), e2 = u.cross(e1);
    const int n = std::max(1, int(std::ceil(cyl.length)));
    for (int q = 0; q <= n; ++q) {
      if (stop()) return r;
      const Vec3 tip = cyl.start + (cyl.length * q / n) * u;
      ++r.tips;
      const Vec3 to_target = target - tip;
      if (to_target.norm() > l_needle + l_tube) continue;
      for (const Vec3& c : cone) {
        const Vec3 d = c.x() * e1 + c.y() * e2 + c.z() * u;
        // No tube end along d comes within l_needle of the target, or the target lies behind.
        const double along = std::clamp(to_target.dot(d), 0.0, l_tube);
        if ((to_target - along * d).norm() > l_needle || to_target.dot(d) < 0) continue;
        ++r.tubes;
        bool out_of_airway = false;
        int ends_on_tube = 0;
        for (double s = z; s <= l_tube + 1e-9; s += z) {
          const Vec3 p = tip + s * d;
          if (env.in_airway(p)) {
            if (out_of_airway) break;  // it would enter an airway again
            continue;
          }
          out_of_airway = true;
          if (!env.tube_free(p)) break;
          if (env.region_at(p) != region || !env.needle_free(region, p)) continue;
          ++r.tube_ends;
          const auto tts = turn_toward(p, d, target, r_min);
          if (!tts) {
            // Inside the turning circle on the target's side the shortest needle turns away and
            // back (two arcs), at least as long as the straight distance; elsewhere (behind, a
            // turn of more than half a circle) it is longer than any needle.
            const Vec3 v = target - p, w = v - v.dot(d) * d;
            const bool inside = w.norm() > 1e-9 && (target - (p + r_min * w.normalized())).norm() < r_min;
            if (!inside) continue;
            r.shortest_needle_mm = std::min(r.shortest_needle_mm, v.norm());
            if (v.norm() > l_needle) continue;
            ++r.within_reach;
            ++r.two_arcs_only;  // no one-piece needle reaches it; the sweep does not try two arcs
            continue;
          }
          const double bound = tts->arc.length + tts->straight;
          r.shortest_needle_mm = std::min(r.shortest_needle_mm, bound);
          if (bound > l_needle) continue;
          ++r.within_reach;
          if (ends_on_tube++ % kCheckEvery != 0) continue;
          // The two one-piece needles: an arc tangent to the tube, or the turn then straight.
          std::optional<Arc> arcs[2][2];
          if (const auto one = arc_through(p, d, target, r_min); one && one->length <= l_needle && one->length >= 1.0) arcs[0][0] = *one;
          if (bound >= 1.0) {
            Arc straight;
            straight.start = tts->arc.point(tts->arc.length);
            straight.dir = tts->arc.tangent(tts->arc.length);
            straight.length = tts->straight;
            if (tts->arc.length > 1e-9) arcs[1][0] = tts->arc;
            arcs[1][1] = straight;
          }
          for (const auto& pieces : arcs) {
            if (!pieces[0] && !pieces[1]) continue;
            ++r.needles_checked;
            double cost = 0;
            bool free = true;
            for (const auto& piece : pieces) {
              if (!piece || piece->length <= 0) continue;
              const ArcCheck chk = check_arc(env, region, kind, *piece, 0.0, piece->length);
              if (!chk.free) {
                ++r.blocked_by[obstacle_near(env, region, piece->point(std::min(piece->length, chk.free_to + 0.5)))];
                free = false;
                break;
              }
              cost += chk.cost;
            }
            if (!free) continue;
            SweepCandidate cand;
            cand.tube = extend_tube(env, region, kind, {p, d}, z);
            if (!cand.tube.ok) {
              ++r.blocked_by["the tube's recheck"];
              continue;
            }
            needle.clear();
            for (const auto& piece : pieces)
              if (piece && piece->length > 0) append_arc(needle, *piece);
            needle.back().p = target;
            cand.needle = needle;
            cand.cost = cost + cand.tube.exterior_cost;
            if (found(cand)) return r;
          }
        }
      }
    }
  }
  r.complete = true;
  return r;
}

std::string SweepResult::explain(const Environment& env) const {
  const auto& robot = env.robot();
  const auto mm = [](double x) { return std::to_string(int(std::lround(x))); };
  const std::string lattice = "tubes swept from " + std::to_string(tips) + " bronchoscope tips on B's axes, " +
                              std::to_string(tubes) + " directions in all, clear of " +
                              (env.tube_avoids_fissures() ? "large vessels and fissures" : "large vessels");
  if (tips == 0)
    return "no cylinder of B that lies against the lung comes within l_needle + l_tube (" +
           mm(robot.needle_max_length_mm + robot.tube_max_length_mm) + " mm) of the target";
  if (tube_ends == 0) return "no piercing tube from B ends inside the target's region clear of obstacles (" + lattice + ")";
  if (within_reach == 0)
    return "no tube end lies within the needle's reach even with no obstacles: the shortest needle would be " +
           (std::isfinite(shortest_needle_mm) ? "at least " + mm(shortest_needle_mm) + " mm"
                                            : std::string("longer than half a circle of the minimum radius")) +
           " (l_needle " + mm(robot.needle_max_length_mm) + " mm; " + std::to_string(tube_ends) + " tube ends, " + lattice + ")";
  if (within_reach == two_arcs_only)
    return "every one of the " + std::to_string(within_reach) +
           " tube ends within the needle's reach has the target inside the needle's turning circle: only a needle of two "
           "or more arcs (turning away, then back) could reach it, which the sweep does not try (" + lattice + ")";
  std::string worst;
  long most = 0;
  for (const auto& [k, v] : blocked_by)
    if (v > most) most = v, worst = k;
  const std::string two = two_arcs_only ? " (" + std::to_string(two_arcs_only) + " of them only for a needle of two or more arcs)" : "";
  return "walled in: " + std::to_string(within_reach) + " tube ends are within the needle's reach" + two + ", and every one-piece needle from them (" +
         std::to_string(needles_checked) + " checked) runs into an obstacle, most often " + (worst.empty() ? "none" : worst) +
         " (" + std::to_string(most) + "; " + lattice + ")";
}

}  // namespace lungplan::planner
