#include "planner/verify.hpp"

#include <algorithm>
#include <array>
#include <cmath>

#include "core/artifacts.hpp"
#include "core/error.hpp"
#include "planner/environment.hpp"
#include "planner/margin.hpp"
#include "skeleton/scope.hpp"

namespace lungplan::planner {

namespace {

// Points every `step` mm along a polyline of poses.
std::vector<Vec3> dense(const std::vector<Pose>& poses, double step) {
  std::vector<Vec3> out;
  if (poses.empty()) return out;
  out.push_back(poses.front().p);
  for (std::size_t i = 1; i < poses.size(); ++i) {
    const Vec3 a = poses[i - 1].p, b = poses[i].p;
    const int n = std::max(1, int(std::ceil((b - a).norm() / step)));
    for (int q = 1; q <= n; ++q) out.push_back(a + (b - a) * (double(q) / n));
  }
  return out;
}

// Distances from p to the nearest voxel centre of each of K kinds, looked for within `radius` in
// one scan (a value above radius when there is none that near). `kinds` gives a voxel's kinds as
// bits (bit k for kind k; the index is -1 outside the grid).
template <std::size_t K, class Kinds>
std::array<double, K> nearest_voxels(const Grid& g, const Vec3& p, double radius, Kinds kinds) {
  const Vec3 c = g.to_index(p);
  std::array<double, K> best;
  best.fill(radius + 1.0);
  std::int64_t r[3];
  for (int d = 0; d < 3; ++d) r[d] = std::int64_t(std::ceil(radius / g.spacing[d])) + 1;
  const auto ci = std::int64_t(std::llround(c.x())), cj = std::int64_t(std::llround(c.y())),
             ck = std::int64_t(std::llround(c.z()));
  for (std::int64_t k = ck - r[2]; k <= ck + r[2]; ++k)
    for (std::int64_t j = cj - r[1]; j <= cj + r[1]; ++j)
      for (std::int64_t i = ci - r[0]; i <= ci + r[0]; ++i) {
        const bool outside = !g.contains(i, j, k);
        const unsigned bits = kinds(outside ? std::size_t(-1) : g.linear(i, j, k));
        if (!bits) continue;
        const double d = (g.to_world(i, j, k) - p).norm();
        for (std::size_t q = 0; q < K; ++q)
          if (bits >> q & 1u) best[q] = std::min(best[q], d);
      }
  return best;
}

template <class Hit>
double nearest_voxel(const Grid& g, const Vec3& p, double radius, Hit hit) {
  return nearest_voxels<1>(g, p, radius, [&](std::size_t n) { return hit(n) ? 1u : 0u; })[0];
}

double angle_deg(const Vec3& a, const Vec3& b) {
  return std::acos(std::clamp(a.normalized().dot(b.normalized()), -1.0, 1.0)) * 180.0 / M_PI;
}

// The checks of one plan, each a method; the measures and violations gather in v.
class Checker {
 public:
  Checker(const Plan& p, const VerifyInputs& inputs)
      : plan(p),
        in(inputs),
        g(inputs.lungs->grid),
        rb(inputs.robot),
        r_voxel(g.half_diagonal() + 0.5 * rb.needle_diameter_mm),
        r_tube(g.half_diagonal() + 0.5 * rb.tube_diameter_mm),
        region(inputs.lungs->at_world(p.target, 0)) {}

  Verdict run() {
    if (!plan.found()) {
      fail("the plan has no stages (status " + std::string(to_string(plan.status)) + ")");
      return v;
    }
    if (plan.given_start) return run_needle_only();
    if (plan.bronchoscope.empty() || plan.tube.empty() || plan.needle.empty()) {
      fail("a stage is empty");
      return v;
    }
    tube_dir = plan.tube.back().p - plan.tube.front().p;
    if (!joints()) return v;
    lengths_and_angle();
    curvature();
    needle_clearance();
    if (in.depths) intrusions();
    tube();
    bronchoscope();
    pose_spacing();
    in_the_ct();
    return v;
  }

 private:
  void fail(const std::string& what) {
    v.ok = false;
    v.violations.push_back(what);
  }

  // A needle-only plan: the needle alone from its start pose, the same needle checks; the
  // obstacles the plan says it waived near its start (at most 10 mm, Plan::from_json) are left
  // out of the clearance.
  Verdict run_needle_only() {
    if (plan.needle.size() < 2) {
      fail("the needle stage has fewer than two poses");
      return v;
    }
    if (!plan.bronchoscope.empty() || !plan.tube.empty()) fail("a needle-only plan has a bronchoscope or tube stage");
    needle_end();
    needle_length();
    v.measures["start_clearance_waived_mm"] = plan.start_clearance_waived_mm();
    curvature();
    needle_clearance();
    if (in.depths) intrusions();
    pose_spacing();
    in_the_ct();
    return v;
  }

  // The needle ends at the target (within the goal tolerance of a needle-only plan).
  void needle_end() {
    const double off = (plan.needle.back().p - plan.target).norm(), allowed = std::max(1e-3, plan.goal_tolerance_mm());
    if (plan.given_start) v.measures["needle_end_from_target_mm"] = off;
    if (off > allowed)
      fail("the needle ends " + message_number(off) + " mm from the target" +
           (plan.goal_tolerance_mm() > 0
                ? ", beyond the goal tolerance of " + message_number(plan.goal_tolerance_mm()) + " mm"
                : ""));
  }

  // The needle's length against the robot's.
  void needle_length() {
    const double needle_len = plan.needle_length();
    v.measures["needle_length_mm"] = needle_len;
    if (needle_len > rb.needle_max_length_mm + 1e-6)
      fail("the needle is " + message_number(needle_len) + " mm long, more than " +
           message_number(rb.needle_max_length_mm));
  }

  // Ends and joints: the needle ends at the target, the stages meet, the tube is straight and
  // the needle leaves it tangentially. False when the tube has no length (nothing else can be
  // measured).
  bool joints() {
    needle_end();
    if ((plan.bronchoscope.back().p - plan.tube.front().p).norm() > 0.01)
      fail("the tube does not start at the bronchoscope's tip");
    if ((plan.tube.back().p - plan.needle.front().p).norm() > 0.01) fail("the needle does not start at the tube's tip");
    if (tube_dir.norm() < 1e-6) {
      fail("the tube has no length");
      return false;
    }
    if (angle_deg(plan.needle.front().t, tube_dir) > 1.0)
      fail("the needle does not leave the tube tangentially (" +
           message_number(angle_deg(plan.needle.front().t, tube_dir)) + " deg)");
    for (const auto& q : plan.tube) {
      const Vec3 w = q.p - plan.tube.front().p;
      if ((w - w.dot(tube_dir.normalized()) * tube_dir.normalized()).norm() > 0.01) {
        fail("the tube is not straight");
        break;
      }
    }
    return true;
  }

  // Lengths and the piercing angle against the robot's limits.
  void lengths_and_angle() {
    needle_length();
    const double tube_len = plan.tube_length();
    v.measures["tube_length_mm"] = tube_len;
    if (tube_len > rb.tube_max_length_mm + 1e-6)
      fail("the tube is " + message_number(tube_len) + " mm long, more than " + message_number(rb.tube_max_length_mm));
    const double pierce = angle_deg(plan.bronchoscope.back().t, tube_dir);
    v.measures["piercing_angle_deg"] = pierce;
    if (pierce > rb.tube_max_angle_deg + 1e-6)
      fail("the piercing angle is " + message_number(pierce) + " deg, more than " +
           message_number(rb.tube_max_angle_deg));
  }

  // Curvature: the turn of the direction per millimetre, and that the directions follow the path.
  void curvature() {
    double kappa = 0;
    for (std::size_t i = 1; i < plan.needle.size(); ++i) {
      const Pose& a = plan.needle[i - 1];
      const Pose& b = plan.needle[i];
      const double ds = (b.p - a.p).norm();
      if (ds < 1e-9) continue;
      kappa = std::max(kappa, angle_deg(a.t, b.t) * M_PI / 180.0 / ds);
      if (angle_deg(a.t, b.p - a.p) > 2.0 + angle_deg(a.t, b.t)) {
        fail("needle pose " + std::to_string(i - 1) + " does not point along the needle");
        break;
      }
    }
    v.measures["needle_min_radius_mm"] = kappa > 0 ? 1.0 / kappa : INFINITY;
    if (kappa > 1.0 / rb.needle_min_radius_mm * 1.02)
      fail("the needle bends with a radius of " + message_number(1.0 / kappa) + " mm, sharper than " +
           message_number(rb.needle_min_radius_mm));
  }

  // Needle clearance (Eq. 1), in the target's region.
  void needle_clearance() {
    if (region == 0) fail("the target lies outside the lungs");
    double min_clear = INFINITY;
    const Vec3 start = plan.needle.front().p;
    const double waived2 = plan.start_clearance_waived_mm() * plan.start_clearance_waived_mm();
    const auto nx = std::size_t(g.size[0]), nxy = nx * std::size_t(g.size[1]);
    const auto waived = [&](std::size_t n) {
      const Vec3 c = g.to_world(std::int64_t(n % nx), std::int64_t(n % nxy / nx), std::int64_t(n / nxy));
      return (c - start).squaredNorm() <= waived2;
    };
    // Only points this near the start have a waived voxel in their scan.
    const double waiver_reach = plan.start_clearance_waived_mm() + r_voxel + 2 * g.half_diagonal();
    for (const Vec3& p : dense(plan.needle, 0.1)) {
      const bool near_start = waived2 > 0 && (p - start).norm() <= waiver_reach;
      const double d = nearest_voxel(g, p, r_voxel, [&](std::size_t n) {
        if (near_start && n != std::size_t(-1) && waived(n)) return false;
        return n == std::size_t(-1) || in.lungs->data[n] != region || in.obstacles->data[n] != obstacle::free;
      });
      min_clear = std::min(min_clear, d);
      if (d <= r_voxel) {
        fail("the needle passes " + message_number(d) + " mm from an obstacle (" + nearest_kind(p, r_voxel) + ") at (" +
             message_number(p.x()) + ", " + message_number(p.y()) + ", " + message_number(p.z()) +
             "), within r_voxel " + message_number(r_voxel));
        break;
      }
    }
    v.measures["needle_clearance_mm"] = min_clear;
  }

  // What the needle's nearest obstacle voxel within `radius` of p is: "a large vessel", "an airway",
  // "a fissure", "the lung's edge", "another lobe" (region), "soft tissue the CT shows".
  std::string nearest_kind(const Vec3& p, double radius) const {
    static const char* const names[] = {
        "a large vessel",          "an airway", "a fissure", "the lung's edge", "another region (lobe or lung)",
        "soft tissue the CT shows"};
    const auto near = nearest_voxels<6>(g, p, radius, [&](std::size_t n) -> unsigned {
      if (n == std::size_t(-1)) return 8u;
      const std::uint8_t o = in.obstacles->data[n];
      const int label = in.lungs->data[n];
      unsigned bits = 0;
      if (o == obstacle::vessel || in.vessels->data[n]) bits |= 1u;
      if (o == obstacle::airway || in.airways->data[n]) bits |= 2u;
      if (o == obstacle::fissure) bits |= 4u;
      if (label == 0 && o != obstacle::airway) bits |= 8u;
      if (label != 0 && label != region) bits |= 16u;
      if (o == obstacle::unmasked_tissue) bits |= 32u;
      return bits;
    });
    const auto at = std::min_element(near.begin(), near.end());
    return names[at - near.begin()];
  }

  // The CT's word on the paths, when the plan came from a CT.
  void in_the_ct() {
    if (!in.ct) return;
    const CtVerdict c = check_ct(plan, *in.ct);
    for (const auto& what : c.violations) fail(what);
    v.measures.update(c.measures);
  }

  // How far the needle's axis runs inside each kind of obstacle (mm, at 0.1 mm), and the tube's
  // outside the lumen inside a large vessel: not a rule (the clearance above is), the depth of a
  // violation, which a reviewer of plans checked against another set of masks wants.
  void intrusions() {
    double vessel = 0, airway = 0, fissure = 0, outside = 0, other_region = 0;
    for (const Vec3& p : dense(plan.needle, 0.1)) {
      const int label = in.lungs->at_world(p, 0);
      const std::uint8_t o = in.obstacles->at_world(p, obstacle::outside_lung);
      if (o == obstacle::vessel || in.vessels->at_world(p, 0) != 0) vessel += 0.1;
      if (o == obstacle::airway || in.airways->at_world(p, 0) != 0) airway += 0.1;
      if (o == obstacle::fissure) fissure += 0.1;
      if (label == 0) outside += 0.1;
      if (label != 0 && label != region) other_region += 0.1;
    }
    v.measures["needle_in"] = {{"vessel_mm", vessel},
                               {"airway_mm", airway},
                               {"fissure_mm", fissure},
                               {"outside_lung_mm", outside},
                               {"other_region_mm", other_region}};
    double tube_vessel = 0;
    for (const Vec3& p : dense(plan.tube, 0.1))
      if (in.airways->at_world(p, 0) == 0 && in.vessels->at_world(p, 0) != 0) tube_vessel += 0.1;
    v.measures["tube_in_vessel_mm"] = tube_vessel;
  }

  // The tube: out of the airway once, free of vessels; under the lobe rule inside the target's
  // region beyond the airway wall and clear of the fissures.
  // Long because it is one walk along the tube carrying the state of every rule it checks (in the
  // airway yet, near a fissure, outside the region, reported once).
  void tube() {
    const bool lobe_rule = plan.tube_rule.region == TubeRegion::lobe || in.tube_region == TubeRegion::lobe;
    const bool fissures_blocked = lobe_rule || plan.tube_rule.fissures_blocked();
    const double wall = in.airway_wall_mm;
    v.measures["tube_region_rule"] = lobe_rule ? "lobe" : "vessels";
    int transitions = 0, fissure_crossings = 0;
    double outside_lung = 0, outside_region = 0;
    bool inside_airway = true, was_in = false, near_fissure = false, reported_region = false;
    for (const Vec3& p : dense(plan.tube, 0.1)) {
      const bool in_air = in.airways->at_world(p, 0) != 0;
      if (in_air && !inside_airway) {
        fail("the tube enters an airway again at (" + message_number(p.x()) + ", " + message_number(p.y()) + ", " +
             message_number(p.z()) + ")");
        break;
      }
      if (!in_air && inside_airway) {
        if (was_in || transitions == 0) ++transitions;
        inside_airway = false;
      }
      was_in = was_in || in_air;
      if (!in_air) {
        const int label = in.lungs->at_world(p, 0);
        if (label == 0) outside_lung += 0.1;
        // Large vessels (kind 0), fissures (kind 1) and the lumen (kind 2) round the tube, in one scan.
        const auto near = nearest_voxels<3>(g, p, std::max(r_tube, wall), [&](std::size_t n) {
          if (n == std::size_t(-1)) return 0u;
          return (in.vessels->data[n] != 0 ? 1u : 0u) | (in.obstacles->data[n] == obstacle::fissure ? 2u : 0u) |
                 (in.airways->data[n] != 0 ? 4u : 0u);
        });
        const double d = near[0], df = near[1], da = near[2];
        const std::string at =
            " at (" + message_number(p.x()) + ", " + message_number(p.y()) + ", " + message_number(p.z()) + ")";
        if (d <= r_tube) {
          fail("the tube passes " + message_number(d) + " mm from a large vessel" + at);
          break;
        }
        // Outside the target's region beyond the airway wall: the hilum, the mediastinum, another
        // lobe. Measured always; a violation under the lobe rule.
        if (label != region && da > wall) {
          outside_region += 0.1;
          if (lobe_rule && !reported_region) {
            reported_region = true;
            fail("the tube runs outside " + std::string(label == 0 ? "the lung" : "the target's lobe") + at +
                 ", more than " + message_number(wall) + " mm (the airway wall) from the lumen (tube_region lobe)");
          }
        }
        // Fissures: counted always (a reviewer sees a tube crossing into another lobe), a violation
        // when the rule keeps the tube clear of them.
        if (df <= r_tube && !near_fissure) {
          ++fissure_crossings;
          if (fissures_blocked)
            fail("the tube passes " + message_number(df) + " mm from a fissure" + at +
                 ", and the tube must keep clear of fissures (" +
                 (lobe_rule ? "tube_region lobe" : "the plan was made with the tube avoiding fissures") + ")");
        }
        near_fissure = df <= r_tube;
      }
    }
    v.measures["tube_fissure_crossings"] = fissure_crossings;
    if (!was_in) fail("the tube never starts in an airway");
    v.measures["tube_outside_lung_mm"] = outside_lung;
    v.measures["tube_outside_region_mm"] = outside_region;
  }

  // The bronchoscope (skeleton/scope.hpp): its tip in B along the axis of the cylinder it lies in,
  // every pose with the scope's radius of room to the airway wall (its voxels, scanned), and no
  // bend sharper than the scope's minimum radius.
  void bronchoscope() {
    const auto& poses = plan.bronchoscope;
    const Pose& tip = poses.back();
    const auto holds = [&](const skeleton::Cylinder& c) {
      return skeleton::inside(c, tip.p, 0.05) && angle_deg(c.direction, tip.t) <= 1.0;
    };
    if (std::none_of(in.reach->b.begin(), in.reach->b.end(), holds))
      fail("the bronchoscope's tip at " + point_text(tip.p) + " does not lie in B along the axis of a cylinder of B");
    const double radius = 0.5 * rb.bronchoscope_diameter_mm;
    const double need = radius - skeleton::scope_wall_tolerance(g);
    double room = INFINITY;
    std::size_t cramped = 0;
    for (std::size_t i = 0; i < poses.size(); ++i) {
      // The nearest voxel centre outside the lumen (beyond the volume's edge the lumen is open),
      // less half the smallest spacing: where the wall lies between the two centres.
      const double c = nearest_voxel(g, poses[i].p, radius + 1.0,
                                     [&](std::size_t n) { return n != std::size_t(-1) && !in.airways->data[n]; }) -
                       0.5 * g.spacing.minCoeff();
      if (c < room) room = c, cramped = i;
    }
    v.measures["bronchoscope_min_clearance_mm"] = room;
    if (room < need)
      fail("bronchoscope pose " + std::to_string(cramped) + " of " + std::to_string(poses.size()) + " at " +
           point_text(poses[cramped].p) + " has " + message_number(room) +
           " mm of room to the airway wall, under the " + message_number(need) + " mm the scope's radius needs");
    std::vector<Vec3> points;
    for (const auto& q : poses) points.push_back(q.p);
    const auto radii = skeleton::bend_radii(points, tip.t);
    const auto sharpest = std::min_element(radii.begin(), radii.end());
    v.measures["bronchoscope_min_bend_radius_mm"] = std::min(*sharpest, 1e6);  // a straight path: 1e6
    if (*sharpest < rb.bronchoscope_min_radius_mm * (1 - 1e-6))
      fail("the bronchoscope's path bends with a radius of " + message_number(*sharpest) + " mm at pose " +
           std::to_string(sharpest - radii.begin()) + " " + point_text(points[std::size_t(sharpest - radii.begin())]) +
           ", under the minimum " + message_number(rb.bronchoscope_min_radius_mm) +
           " mm (robot.bronchoscope_min_radius_mm)");
  }

  // Pose spacing promised by the plan format.
  void pose_spacing() {
    auto spacing = [](const std::vector<Pose>& ps) {
      double m = 0;
      for (std::size_t i = 1; i < ps.size(); ++i) m = std::max(m, (ps[i].p - ps[i - 1].p).norm());
      return m;
    };
    // The stages the plan has: a needle-only plan has neither tube nor bronchoscope.
    if (spacing(plan.needle) > 0.5 + 1e-6) fail("needle poses are more than 0.5 mm apart");
    if (spacing(plan.tube) > 1.0 + 1e-6) fail("tube poses are more than 1 mm apart");
    if (spacing(plan.bronchoscope) > 2.0 + 1e-6) fail("bronchoscope poses are more than 2 mm apart");
  }

  const Plan& plan;
  const VerifyInputs& in;
  const Grid& g;
  const RobotSettings& rb;
  const double r_voxel, r_tube;
  const int region;
  Vec3 tube_dir = Vec3::Zero();
  Verdict v;
};

}  // namespace

Verdict verify(const Plan& plan, const VerifyInputs& in) { return Checker(plan, in).run(); }

namespace {

// Why the witness of `kind` at `level` toward k does not count ("" when it does).
std::string witness_problem(const Plan& plan, const VerifyInputs& in, const std::vector<Witness>& witnesses,
                            const MarginModel& model, double level, int k) {
  const std::string which = std::string(model.name) + " " + message_number(level) + " " + std::string(model.unit) +
                            " toward direction " + std::to_string(k);
  const auto it = std::find_if(witnesses.begin(), witnesses.end(), [&](const Witness& w) {
    return w.kind == model.kind && std::abs(w.level - level) < 1e-9 && w.k == k;
  });
  if (it == witnesses.end()) return "no witness for " + which;
  const Pose expected = margin_start(plan, model.kind, level, k);
  const double off = (it->start.p - expected.p).norm();
  if (off > 1e-3 || angle_deg(it->start.t, expected.t) > 1e-3)
    return "the witness for " + which + " does not start where that error puts the needle (" + message_number(off) +
           " mm off)";
  const Verdict v = verify(witness_plan(*it, plan.target), in);
  if (v.ok) return "";
  std::string all;
  for (const auto& violation : v.violations) all += (all.empty() ? "" : "; ") + violation;
  return "the witness for " + which + ": " + all;
  return "";
}

}  // namespace

std::string MarginVerdict::summary() const {
  if (!claimed) return "none";
  if (!witnessed) return "unverified (no witnesses)";
  std::string out;
  for (const MarginModel& m : margin_models())
    if (verified.contains(m.field))
      out += (out.empty() ? "" : ", ") + std::string(m.name) + " " + message_number(verified[m.field].get<double>()) +
             " " + std::string(m.unit);
  return out;
}

MarginVerdict verify_margin(const Plan& plan, const VerifyInputs& in) {
  MarginVerdict mv;
  const json margin = plan.details.value("margin", json());
  if (!margin.is_object()) return mv;
  mv.claimed = true;
  if (!margin.contains("witnesses")) return mv;
  mv.witnessed = true;
  std::vector<Witness> witnesses;
  for (const json& w : margin["witnesses"]) witnesses.push_back(Witness::from_json(w, "plan '" + plan.id + "'"));
  for (const MarginModel& model : margin_models()) {
    if (!margin.contains(model.field)) continue;
    const double claim = margin[model.field].get<double>();
    double supported = 0;
    std::string why;
    for (const double level : margin_levels(model)) {
      if (level > claim + 1e-9 || !why.empty()) break;
      for (int k = 0; k < model.directions && why.empty(); ++k)
        why = witness_problem(plan, in, witnesses, model, level, k);
      if (why.empty()) supported = level;
    }
    mv.verified[model.field] = supported;
    if (claim > supported + 1e-9)
      mv.violations.push_back("the margin claims " + std::string(model.field) + " = " + message_number(claim) +
                              " but its witnesses support " + message_number(supported) + ": " + why);
  }
  return mv;
}

Verdict verify_in_env(const Environment& env, const Plan& plan) {
  VerifyInputs in{&env.lungs(), &env.airways(), &env.vessels(),         &env.obstacles(),
                  &env.reach(), env.robot(),    env.tube_rule().region, env.tube_rule().airway_wall_mm};
  const auto ct = env.ct_check();
  if (ct) in.ct = &*ct;
  return verify(plan, in);
}

}  // namespace lungplan::planner
