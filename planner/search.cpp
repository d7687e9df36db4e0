#include "planner/search.hpp"

#include <algorithm>
#include <cmath>

#include "core/error.hpp"
#include "planner/polish.hpp"
#include "planner/verify.hpp"
#include "skeleton/reach.hpp"

namespace lungplan::planner {

ArcCheck check_arc(const Environment& env, int region, CostKind kind, const Arc& arc, double s0, double s1,
                   double* nearest) {
  ArcCheck r;
  const double step = std::min(0.5, 0.5 * env.r_voxel());
  const int n = std::max(1, int(std::ceil((s1 - s0) / step)));
  const double ds = (s1 - s0) / n;
  for (int q = 0; q <= n; ++q) {
    const Vec3 p = arc.point(s0 + q * ds);
    if (!env.needle_free(region, p)) return r;
    if (nearest) *nearest = std::min(*nearest, env.needle_field(region).lower_bound(p));
    r.free_to = s0 + q * ds;
    const double w = (q == 0 || q == n) ? 0.5 : 1.0;
    r.cost += w * ds * env.cost_density(kind, region, p);
  }
  r.free = true;
  return r;
}

bool in_p(const Environment& env, const Vec3& p) {
  for (const auto& c : env.reach().p)
    if (skeleton::inside(c, p)) return true;
  return false;
}

std::optional<Vec3> segment_in_cylinder(const skeleton::Cylinder& c, const Vec3& a, const Vec3& b) {
  // The segment a + s (b - a), s in [0, 1]: the part between the cylinder's two end planes, then
  // the part within its radius of the axis line (a quadratic in s); the first s of both.
  const Vec3 d = b - a, w = a - c.start, u = c.direction;
  double lo = 0, hi = 1;
  const double w_u = w.dot(u), d_u = d.dot(u);
  if (std::abs(d_u) < 1e-12) {
    if (w_u < 0 || w_u > c.length) return std::nullopt;
  } else {
    double s0 = -w_u / d_u, s1 = (c.length - w_u) / d_u;
    if (s0 > s1) std::swap(s0, s1);
    lo = std::max(lo, s0), hi = std::min(hi, s1);
  }
  if (lo > hi) return std::nullopt;
  const Vec3 wp = w - w_u * u, dp = d - d_u * u;
  const double qa = dp.squaredNorm(), qb = wp.dot(dp), qc = wp.squaredNorm() - c.radius * c.radius;
  if (qa < 1e-18) {
    if (qc > 0) return std::nullopt;
  } else {
    const double disc = qb * qb - qa * qc;
    if (disc < 0) return std::nullopt;
    const double root = std::sqrt(disc);
    lo = std::max(lo, (-qb - root) / qa), hi = std::min(hi, (-qb + root) / qa);
    if (lo > hi) return std::nullopt;
  }
  return a + lo * d;
}

// Long because it is one walk along the tube whose state (in the airway yet, the last free step,
// the exterior cost) every step reads; the verifier checks the same rules independently.
TubeResult extend_tube(const Environment& env, int region, CostKind kind, const Pose& start, double z) {
  TubeResult r;
  const auto& robot = env.robot();
  const double max_angle = robot.tube_max_angle_deg * M_PI / 180.0;
  const auto& b = env.reach().b;
  bool entered = false;
  r.failure = TubeFailure::no_b;
  // Steps of z, but finer where an airway voxel is within reach of the step before the tube has
  // entered the airway: a small airway it clips between two samples z apart is found here rather
  // than by the verifier.
  const double h = env.grid().half_diagonal(), fine = std::min(z, 0.05);
  double prev_s = 0;
  bool in_lumen = false;  // a sample of the lumen seen at the fine spacing
  for (double s = 0; s < robot.tube_max_length_mm - 1e-9;) {
    const double dz = entered || env.airway_distance(start.p - s * start.t) > z + h ? z : fine;
    prev_s = s;
    s = std::min(s + dz, robot.tube_max_length_mm);
    const double step = s - prev_s;
    const Vec3 p = start.p - s * start.t;
    if (!env.in_airway(p)) {
      if (entered) {
        r.failure = TubeFailure::left_airway;
        return r;
      }
      if (!env.tube_free(p)) {
        r.failure = s < 10 ? TubeFailure::vessel_near : s < 25 ? TubeFailure::vessel_mid : TubeFailure::vessel_far;
        return r;
      }
      // The tube rule: under `lobe` the whole stretch up to here stays in the target's region
      // (or the airway wall); under `vessels` (the paper) the large vessels alone stop it.
      if (env.tube_leaves_region(region, start.p - prev_s * start.t, p)) {
        r.failure = TubeFailure::left_region;
        return r;
      }
      r.exterior_cost += step * env.cost_density(kind, region, p);
      continue;
    }
    entered = true;
    // B's cylinders are often thinner than the step (the bronchoscope's axis has little room), so
    // the step's whole segment is tested against each axis, not just its end.
    const Vec3 prev = start.p - prev_s * start.t;
    int chosen = -1;
    Vec3 base;
    for (std::size_t c = 0; c < b.size() && chosen < 0; ++c) {
      const auto hit = segment_in_cylinder(b[c], prev, p);
      if (!hit) continue;
      // The tube leaves the bronchoscope along t; the bronchoscope points along the cylinder.
      if (std::acos(std::clamp(start.t.dot(b[c].direction), -1.0, 1.0)) > max_angle) {
        r.failure = TubeFailure::angle;
        continue;
      }
      chosen = int(c), base = *hit;
    }
    // Inside the airway the tube must stay in the lumen up to its base: a wall it slips through
    // between two samples (where a bronchus bends, or between two branches) is looked for every
    // 0.05 mm, as far as the base when there is one.
    const Vec3 to = chosen >= 0 ? base : p;
    const int sub = std::max(1, int(std::ceil((to - prev).norm() / fine)));
    for (int k = 1; k <= sub; ++k) {
      const bool in = env.in_airway(prev + (double(k) / sub) * (to - prev));
      if (in)
        in_lumen = true;
      else if (in_lumen) {
        r.failure = TubeFailure::left_airway;
        return r;
      }
    }
    if (chosen >= 0) {
      r.ok = true;
      r.cylinder = chosen;
      r.base = base;
      r.failure = TubeFailure::none;
      return r;
    }
  }
  return r;
}

Plan assemble(const Environment& env, const std::string& id, const Vec3& target, const std::vector<Pose>& needle,
              const TubeResult& tube) {
  Plan plan;
  plan.id = id;
  plan.target = target;
  plan.status = PlanStatus::found;
  plan.tube_rule = env.tube_rule();
  plan.needle = resample(needle, 0.5);
  plan.needle.back().p = target;
  const Pose& n0 = plan.needle.front();
  plan.tube = resample({{tube.base, n0.t}, n0}, 1.0);
  const auto& cyl = env.reach().b[std::size_t(tube.cylinder)];
  // The centreline smoothed to the scope's bend (skeleton/scope.hpp); where the smoother cannot
  // meet it, its best try goes in and the verifier says why the plan fails.
  const auto centreline = skeleton::bronchoscope_path(env.airway_tree(), env.reach(), tube.cylinder, tube.base, 1.0);
  const skeleton::ScopePath scope = skeleton::smooth_scope_path(centreline, cyl.direction, env.lumen(), env.robot());
  // Every point of the smoothed path (at most 1 mm apart), so that the verifier measures its
  // bends where the smoother did.
  const auto& path = scope.points;
  for (std::size_t i = 0; i < path.size(); ++i) {
    const Vec3 d = i + 1 < path.size() ? Vec3(path[i + 1] - path[i]) : cyl.direction;
    plan.bronchoscope.push_back({path[i], d.norm() > 1e-9 ? Vec3(d.normalized()) : cyl.direction});
  }
  // The tip points along its cylinder's axis.
  plan.bronchoscope.back().t = cyl.direction;
  plan.details["cylinder"] = tube.cylinder;
  plan.details["airway_edge"] = cyl.edge;
  return plan;
}

Plan assemble_needle_only(const Environment& env, const std::string& id, const Vec3& target,
                          const std::vector<Pose>& needle) {
  Plan plan;
  plan.id = id;
  plan.target = target;
  plan.status = PlanStatus::found;
  plan.tube_rule = env.tube_rule();
  plan.given_start = GivenStart{env.start_clearance_waived_mm(), 0.0};
  plan.needle = resample(needle, 0.5);
  plan.needle.back().p = target;
  return plan;
}

CylinderSampler::CylinderSampler(const skeleton::Reach& reach, const std::vector<bool>& only) : reach_(reach) {
  double acc = 0;
  for (std::size_t i = 0; i < reach.b.size(); ++i) {
    const double r = std::max(reach.b[i].radius, 0.25);
    if (only.empty() || only[i]) acc += M_PI * r * r * reach.b[i].length;
    cumulative_.push_back(acc);
  }
}

std::vector<bool> useful_cylinders(const Environment& env, const Vec3& target) {
  const double range = env.robot().needle_max_length_mm + env.robot().tube_max_length_mm;
  const auto& b = env.reach().b;
  std::vector<bool> out(b.size(), false);
  for (std::size_t i = 0; i < b.size(); ++i) {
    const auto& c = b[i];
    if (skeleton::distance_to_axis(c, target) > range) continue;
    // Lung within a few millimetres of the cylinder's wall somewhere along it.
    bool lung = false;
    const Vec3 a = perpendicular(c.direction), e = c.direction.cross(a);
    const double off = c.radius + 0.5 * env.robot().bronchoscope_diameter_mm + 5.0;
    for (double t = 0; t <= c.length && !lung; t += std::max(1.0, 0.25 * c.length))
      for (int k = 0; k < 8 && !lung; ++k) {
        const double ang = k * M_PI / 4;
        lung = env.in_lung(c.start + t * c.direction + off * (std::cos(ang) * a + std::sin(ang) * e));
      }
    out[i] = lung;
  }
  return out;
}

std::string bend_note(const Environment& env, const Vec3& target) {
  const auto& r = env.reach();
  const double range = env.robot().needle_max_length_mm + env.robot().tube_max_length_mm;
  double best = INFINITY;
  std::size_t at = 0;
  int near = 0;
  for (std::size_t i = 0; i < r.bend_excluded.size(); ++i) {
    const double d = skeleton::distance_to_axis(r.bend_excluded[i], target);
    near += d <= range;
    if (d < best) best = d, at = i;
  }
  if (near == 0) return "";
  return "; the bronchoscope's bend (robot.bronchoscope_min_radius_mm " +
         message_number(env.robot().bronchoscope_min_radius_mm) + " mm) keeps its tip out of " + std::to_string(near) +
         " piece(s) of B within the needle's and the tube's reach, the nearest " +
         std::to_string(int(std::lround(best))) + " mm from the target: " + r.bend_excluded_why[at];
}

Miss diagnose_miss(const Environment& env, const Vec3& target, const Counters& counters, double tree_extent_mm,
                   const std::string& last_violation) {
  double nearest_p = 1e30;
  for (const auto& c : env.reach().p)
    nearest_p = std::min(nearest_p, std::max(0.0, skeleton::distance_to_axis(c, target) - c.radius));
  const double reach = env.robot().needle_max_length_mm;
  if (nearest_p > reach)
    return {MissReason::out_of_reach,
            "nothing of P within the needle's reach (" + std::to_string(int(nearest_p)) + " mm away)"};
  const long nodes = counters.nodes;
  if (nodes < 20)
    return {MissReason::walled_in,
            "walled in: the needle tree could not grow from the target (" + std::to_string(nodes) + " nodes)"};
  const long in_p = counters.tube_attempts;
  if (in_p == 0)
    return {MissReason::never_reached_p,
            "the needle tree never reached P (obstacles, the lobe's boundary or the curvature limit)"};
  // The tube failure seen most often, in words.
  const std::string obstacle = env.tube_avoids_fissures() ? "a large vessel or a fissure" : "a large vessel";
  const std::pair<TubeFailure, std::string> kinds[] = {
      {TubeFailure::vessel_near, obstacle + " within 10 mm"},
      {TubeFailure::vessel_mid, obstacle + " 10 to 25 mm back"},
      {TubeFailure::vessel_far, obstacle + " beyond 25 mm"},
      {TubeFailure::left_airway, "it crossed an airway and left it again"},
      {TubeFailure::angle, "a piercing angle above the maximum"},
      {TubeFailure::no_b, "it never reached B within its length"},
      {TubeFailure::left_region, "it left the lung or the target's lobe beyond the airway wall (tube_region lobe)"}};
  std::string worst = "none";
  long most = 0;
  for (const auto& [k, words] : kinds)
    if (counters.tubes[k] > most) most = counters.tubes[k], worst = words;
  double nearest_b = 1e30;
  for (const auto& c : env.reach().b) nearest_b = std::min(nearest_b, skeleton::distance_to_axis(c, target));
  const auto mm = [](double x) { return std::to_string(int(std::lround(x))); };
  const std::string where = "the needle trees got " + mm(tree_extent_mm) + " mm from the target, B's nearest axis is " +
                            mm(nearest_b) + " mm away";
  // Hemmed in: the trees stay near the target, well short of where a tube from B could start.
  if (tree_extent_mm < std::max(15.0, 0.5 * (nearest_b - env.robot().tube_max_length_mm)))
    return {MissReason::walled_in,
            "walled in by obstacles (vessels, fissure, airway or the lobe's boundary): " + where + "; of " +
                std::to_string(in_p) + " tubes tried, most failed because " + worst};
  std::string out = "every piercing tube tried failed (" + std::to_string(in_p) + " tried), most often because " +
                    worst + "; " + where;
  // Candidates the planner's own checks passed and the verifier's denser sampling did not.
  if (const long rejected = counters.plans_failing_verification; rejected > 0)
    out += "; " + std::to_string(rejected) + " plan(s) that reached B failed verification" +
           (last_violation.empty() ? "" : " (" + last_violation + ")");
  return {MissReason::tubes_failed, out};
}

PointGrid::PointGrid(const Vec3& centre, double half_width, double cell)
    : lo_(centre - Vec3::Constant(half_width)), cell_(cell), n_(std::max(1, int(std::ceil(2 * half_width / cell)))) {
  const std::size_t cells = std::size_t(n_) * std::size_t(n_) * std::size_t(n_);
  cells_.resize(cells);
  occupied_.assign((cells + 63) / 64, 0);
}

std::array<int, 3> PointGrid::cell_of(const Vec3& p) const {
  std::array<int, 3> c{};
  for (int a = 0; a < 3; ++a) c[std::size_t(a)] = std::clamp(int(std::floor((p[a] - lo_[a]) / cell_)), 0, n_ - 1);
  return c;
}

void PointGrid::insert(int id, const Vec3& p) {
  const auto c = cell_of(p);
  const std::size_t ci = index(c[0], c[1], c[2]);
  cells_[ci].push_back({p, id});
  if (count_ < kScanBelow) first_.push_back({p, id});
  occupied_[ci >> 6] |= std::uint64_t(1) << (ci & 63);
  ++count_;
}

void PointGrid::clear() {
  for (std::size_t w = 0; w < occupied_.size(); ++w)
    for (std::uint64_t bits = occupied_[w]; bits; bits &= bits - 1)
      cells_[w * 64 + std::size_t(__builtin_ctzll(bits))].clear();
  std::fill(occupied_.begin(), occupied_.end(), 0);
  first_.clear();
  count_ = 0;
}

void BestPlan::offer(const Environment& env, const PlanRequest& req, const std::vector<Pose>& needle,
                     const TubeResult& tube, double candidate_cost, double now, Counters& counters) {
  if (!consider(env, req, needle, tube, candidate_cost, now, counters)) return;
  const Settings& s = req.settings;
  if (!polishing) return;
  ++counters.polishes;
  const auto polished = polish(env, env.region_at(req.target), s.cost, s.tube_step_mm, needle, out_of_time);
  if (!polished) return;
  counters.polish_evaluations += polished->evaluations;
  if (!polished->improved()) return;
  const double at = std::chrono::duration<double>(std::chrono::steady_clock::now() - started).count();
  if (consider(env, req, polished->needle, polished->tube, polished->cost, at, counters, true,
               {{"local_optimisation", polished->to_json()}}))
    ++counters.polishes_kept;
}

bool BestPlan::consider(const Environment& env, const PlanRequest& req, const std::vector<Pose>& needle,
                        const TubeResult& tube, double candidate_cost, double now, Counters& counters, bool polished,
                        const json& extra) {
  std::lock_guard<std::mutex> lock(mutex);
  const double risk_cost = candidate_cost;  // before any weighting by the margin
  // With first_only the first plan is kept whatever it costs: its margin is computed once, after
  // (Planner::solve), and the first plan comes as fast as under risk.
  if (weighs_margin(req.settings.cost) && !req.settings.first_only) {
    // The risk's integral weighted by the robustness margin (margin: (risk + 1) / (1 + base mm +
    // direction deg / 2); robust: (risk + 1) x (1 + penalty x shortfall) - 1), computed only when
    // even the best margin could make the candidate the cheapest.
    if (candidate_cost >= bound()) return false;
    Plan probe;
    probe.status = PlanStatus::found;
    probe.target = req.target;
    probe.tube = {{tube.base, needle.front().t}};
    probe.needle = {needle.front()};
    // The bronchoscope's tip lies along its cylinder of B: the tip's errors move along that axis.
    if (tube.cylinder >= 0 && std::size_t(tube.cylinder) < env.reach().b.size())
      probe.bronchoscope = {{tube.base, env.reach().b[std::size_t(tube.cylinder)].direction}};
    const Margin m = robustness_margin(env, env.region_at(req.target), probe, req.settings.margin_time_limit);
    candidate_cost = req.settings.cost == CostKind::margin
                         ? planner::margin_weighted(candidate_cost, m)
                         : robust_cost(candidate_cost, m, req.settings.min_margin_mm, req.settings.min_margin_deg);
  }
  // A search's candidate competes with the searches' best; a polished one with the best of all,
  // and may tie it (the polish keeps a move at no more cost only when it is clearer).
  const bool from_search = !polished;
  const double against = (polishing && from_search ? search_cost : cost).load();
  if (polished ? candidate_cost > against : candidate_cost >= against) return false;
  Plan candidate = req.start ? assemble_needle_only(env, req.id, req.target, needle)
                             : assemble(env, req.id, req.target, needle, tube);
  candidate.cost = candidate_cost;
  // Every plan is verified, by the independent checker, before it is kept.
  const Verdict verdict = verify_in_env(env, candidate);
  if (!verdict.ok) {
    ++counters.plans_failing_verification;
    last_violation = verdict.violations.front();
    return false;
  }
  candidate.details["verification"] = verdict.measures;
  if (weighs_margin(req.settings.cost)) candidate.details["risk_cost"] = risk_cost;
  if (extra.is_object()) candidate.details.update(extra);
  if (polishing && from_search) {
    search_cost = candidate_cost;
    if (candidate_cost >= cost.load()) return true;  // a polished plan is cheaper: polish this one too
  }
  plan = std::move(candidate);
  if (!found) first_time = now;
  found = true;
  cost = candidate_cost;
  history.push_back({now, candidate_cost});
  ++counters.plans;
  if (req.on_kept) req.on_kept(plan);
  if (req.settings.first_only) stop = true;
  return true;
}

}  // namespace lungplan::planner
