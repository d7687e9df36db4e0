#include "planner/search.hpp"

#include <algorithm>
#include <cmath>

#include "core/error.hpp"
#include "planner/verify.hpp"
#include "skeleton/reach.hpp"

namespace lungplan::planner {

CostKind cost_kind(const std::string& name) {
  if (name == "risk") return CostKind::risk;
  if (name == "clearance") return CostKind::clearance;
  if (name == "length") return CostKind::length;
  throw_usage("unknown cost '" + name + "'; use risk, clearance or length");
}

ArcCheck check_arc(const Environment& env, int region, CostKind kind, const Arc& arc, double s0, double s1) {
  ArcCheck r;
  const double step = std::min(0.5, 0.5 * env.r_voxel());
  const int n = std::max(1, int(std::ceil((s1 - s0) / step)));
  const double ds = (s1 - s0) / n;
  for (int q = 0; q <= n; ++q) {
    const Vec3 p = arc.point(s0 + q * ds);
    if (!env.needle_free(region, p)) return r;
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
  // Closest points of the segment a-b and the axis segment (Ericson, Real-Time Collision
  // Detection, 5.1.9), then the point of a-b nearest to a that lies inside, searched on the
  // sub-segment around the closest point.
  const Vec3 d1 = b - a, d2 = c.end - c.start, r = a - c.start;
  const double aa = d1.squaredNorm(), ee = d2.squaredNorm(), f = d2.dot(r);
  double s = 0, t = 0;
  if (aa < 1e-18) {
    t = ee > 1e-18 ? std::clamp(f / ee, 0.0, 1.0) : 0.0;
  } else {
    const double cc = d1.dot(r);
    if (ee < 1e-18) {
      s = std::clamp(-cc / aa, 0.0, 1.0);
    } else {
      const double bb = d1.dot(d2), den = aa * ee - bb * bb;
      s = den > 1e-18 ? std::clamp((bb * f - cc * ee) / den, 0.0, 1.0) : 0.0;
      t = (bb * s + f) / ee;
      if (t < 0) {
        t = 0, s = std::clamp(-cc / aa, 0.0, 1.0);
      } else if (t > 1) {
        t = 1, s = std::clamp((bb - cc) / aa, 0.0, 1.0);
      }
    }
  }
  const Vec3 near = a + s * d1;
  if ((near - (c.start + t * d2)).norm() > c.radius) return std::nullopt;
  // The first point inside along a-b: bisect between a (or the last point outside) and `near`.
  if (skeleton::inside(c, a)) return a;
  double lo = 0, hi = s;
  for (int i = 0; i < 30; ++i) {
    const double mid = 0.5 * (lo + hi);
    (skeleton::inside(c, a + mid * d1) ? hi : lo) = mid;
  }
  return a + hi * d1;
}

TubeResult extend_tube(const Environment& env, int region, CostKind kind, const Pose& start, double z) {
  TubeResult r;
  const auto& robot = env.robot();
  const double max_angle = robot.tube_max_angle_deg * M_PI / 180.0;
  const auto& b = env.reach().b;
  bool entered = false;
  r.failure = "no B";
  for (double s = z; s <= robot.tube_max_length_mm + 1e-9; s += z) {
    const Vec3 p = start.p - s * start.t;
    if (!env.in_airway(p)) {
      if (entered) {
        r.failure = "left airway";
        return r;
      }
      if (!env.tube_free(p)) {
        r.failure = s < 10 ? "vessel_near" : s < 25 ? "vessel_mid" : "vessel_far";
        return r;
      }
      // As in the paper, the tube is checked against the large vessels only; how much of it runs
      // outside the lung mask (around a central bronchus) is recorded.
      if (!env.in_lung(p) && !env.in_airway_wall(p)) r.outside_lung_mm += z;
      r.exterior_cost += z * env.cost_density(kind, region, p);
      continue;
    }
    entered = true;
    // B's cylinders are often thinner than the step (the bronchoscope's axis has little room), so
    // the step's whole segment is tested against each axis, not just its end.
    const Vec3 prev = start.p - (s - z) * start.t;
    for (std::size_t c = 0; c < b.size(); ++c) {
      const auto hit = segment_in_cylinder(b[c], prev, p);
      if (!hit) continue;
      // The tube leaves the bronchoscope along t; the bronchoscope points along the cylinder.
      if (std::acos(std::clamp(start.t.dot(b[c].direction), -1.0, 1.0)) > max_angle) {
        r.failure = "angle";
        continue;
      }
      r.ok = true;
      r.cylinder = int(c);
      r.base = *hit;
      r.failure.clear();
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
  plan.found = true;
  plan.tube_avoids_fissures = env.tube_avoids_fissures();
  plan.needle = resample(needle, 0.5);
  plan.needle.back().p = target;
  const Pose& n0 = plan.needle.front();
  plan.tube = resample({{tube.base, n0.t}, n0}, 1.0);
  const auto& cyl = env.reach().b[std::size_t(tube.cylinder)];
  const auto path = skeleton::bronchoscope_path(env.airway_tree(), env.reach(), tube.cylinder, tube.base, 2.0);
  for (std::size_t i = 0; i < path.size(); ++i) {
    Vec3 d = i + 1 < path.size() ? Vec3(path[i + 1] - path[i]) : cyl.direction;
    d = d.norm() > 1e-9 ? Vec3(d.normalized()) : cyl.direction;
    plan.bronchoscope.push_back({path[i], d});
  }
  // The tip points along its cylinder's axis.
  plan.bronchoscope.back().t = cyl.direction;
  plan.details["cylinder"] = tube.cylinder;
  plan.details["airway_edge"] = cyl.edge;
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

std::string diagnose_miss(const Environment& env, const Vec3& target, const json& counters, double tree_extent_mm,
                          const std::string& last_violation) {
  double nearest_p = 1e30;
  for (const auto& c : env.reach().p) nearest_p = std::min(nearest_p, std::max(0.0, skeleton::distance_to_axis(c, target) - c.radius));
  const double reach = env.robot().needle_max_length_mm;
  if (nearest_p > reach) return "nothing of P within the needle's reach (" + std::to_string(int(nearest_p)) + " mm away)";
  const int nodes = counters.value("nodes", 0);
  if (nodes < 20) return "walled in: the needle tree could not grow from the target (" + std::to_string(nodes) + " nodes)";
  const int in_p = counters.value("tube_attempts", 0);
  if (in_p == 0) return "the needle tree never reached P (obstacles, the lobe's boundary or the curvature limit)";
  // The tube failure seen most often, in words.
  const std::string obstacle = env.tube_avoids_fissures() ? "a large vessel or a fissure" : "a large vessel";
  const std::pair<const char*, std::string> kinds[] = {
      {"tube_vessel_near", obstacle + " within 10 mm"}, {"tube_vessel_mid", obstacle + " 10 to 25 mm back"},
      {"tube_vessel_far", obstacle + " beyond 25 mm"},  {"tube_left_airway", "it crossed an airway and left it again"},
      {"tube_angle", "a piercing angle above the maximum"}, {"tube_no_B", "it never reached B within its length"}};
  std::string worst = "none";
  long most = 0;
  for (const auto& [k, words] : kinds)
    if (counters.value(k, 0L) > most) most = counters.value(k, 0L), worst = words;
  double nearest_b = 1e30;
  for (const auto& c : env.reach().b) nearest_b = std::min(nearest_b, skeleton::distance_to_axis(c, target));
  const auto mm = [](double x) { return std::to_string(int(std::lround(x))); };
  const std::string where = "the needle trees got " + mm(tree_extent_mm) + " mm from the target, B's nearest axis is " +
                            mm(nearest_b) + " mm away";
  // Hemmed in: the trees stay near the target, well short of where a tube from B could start.
  if (tree_extent_mm < std::max(15.0, 0.5 * (nearest_b - env.robot().tube_max_length_mm)))
    return "walled in by obstacles (vessels, fissure, airway or the lobe's boundary): " + where + "; of " +
           std::to_string(in_p) + " tubes tried, most failed because " + worst;
  std::string out = "every piercing tube tried failed (" + std::to_string(in_p) + " tried), most often because " + worst + "; " + where;
  // Candidates the planner's own checks passed and the verifier's denser sampling did not.
  if (const long rejected = counters.value("plans_failing_verification", 0L); rejected > 0)
    out += "; " + std::to_string(rejected) + " plan(s) that reached B failed verification" +
           (last_violation.empty() ? "" : " (" + last_violation + ")");
  return out;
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
    for (std::uint64_t bits = occupied_[w]; bits; bits &= bits - 1) cells_[w * 64 + std::size_t(__builtin_ctzll(bits))].clear();
  std::fill(occupied_.begin(), occupied_.end(), 0);
  first_.clear();
  count_ = 0;
}

void BestPlan::offer(const Environment& env, const PlanRequest& req, const std::vector<Pose>& needle,
                     const TubeResult& tube, double candidate_cost, double now, std::map<std::string, long>& counters) {
  std::lock_guard<std::mutex> lock(mutex);
  if (candidate_cost >= cost.load()) return;
  Plan candidate = assemble(env, req.id, req.target, needle, tube);
  candidate.cost = candidate_cost;
  // Every plan is verified, by the independent checker, before it is kept.
  const Verdict verdict = verify_in_env(env, candidate);
  if (!verdict.ok) {
    ++counters["plans_failing_verification"];
    last_violation = verdict.violations.front();
    return;
  }
  candidate.details["verification"] = verdict.measures;
  plan = std::move(candidate);
  if (!found) first_time = now;
  found = true;
  cost = candidate_cost;
  history.push_back({now, candidate_cost});
  ++counters["plans"];
  if (req.settings.first_only) stop = true;
}

}  // namespace lungplan::planner
