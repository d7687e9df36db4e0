// Planner: kinematics, plan files, the verifier against broken plans, and planning on real data.
#include <chrono>
#include <cmath>
#include <random>
#include <string>

#include <gtest/gtest.h>

#include "core/artifacts.hpp"
#include "core/error.hpp"
#include "planner/counters.hpp"
#include "planner/environment.hpp"
#include "planner/kinematics.hpp"
#include "planner/margin.hpp"
#include "planner/needle.hpp"
#include "planner/plan.hpp"
#include "planner/planner.hpp"
#include "planner/polish.hpp"
#include "planner/search.hpp"
#include "planner/sweep.hpp"
#include "planner/verify.hpp"
#include "tests/helpers.hpp"

using namespace lungplan;
using namespace lungplan::planner;

TEST(Kinematics, ArcThroughReachesThePointWithTheRightRadius) {
  std::mt19937 rng(3);
  std::normal_distribution<double> n(0, 1);
  int checked = 0;
  for (int i = 0; i < 2000; ++i) {
    const Vec3 p(n(rng), n(rng), n(rng)), d = Vec3(n(rng), n(rng), n(rng)).normalized();
    // Points roughly ahead (the funnel is narrow): within 25 degrees of the direction.
    const Vec3 side = perpendicular(d);
    const double ang = 0.43 * std::abs(n(rng)), rot = 6.283 * std::abs(n(rng));
    const Vec3 w = std::cos(rot) * side + std::sin(rot) * d.cross(side);
    const Vec3 x = p + 40.0 * (std::cos(ang) * d + std::sin(ang) * w);
    const auto arc = arc_through(p, d, x, 100.0);
    if (!arc) continue;
    ++checked;
    EXPECT_LT((arc->point(arc->length) - x).norm(), 1e-6);
    EXPECT_GE(arc->radius, 100.0);
    EXPECT_NEAR(arc->tangent(0).dot(d), 1.0, 1e-9);
    EXPECT_TRUE(in_funnel(p, d, x, 100.0));
    // Run backward, the same arc goes from x to p, its tangents reversed.
    const Arc back = reversed(*arc);
    EXPECT_LT((back.point(0) - x).norm(), 1e-9);
    EXPECT_LT((back.point(back.length) - p).norm(), 1e-6);
    EXPECT_NEAR(back.tangent(back.length).dot(-d), 1.0, 1e-9);
    const double mid = 0.3 * arc->length;
    EXPECT_LT((back.point(arc->length - mid) - arc->point(mid)).norm(), 1e-6);
  }
  EXPECT_GT(checked, 300);
  // Behind the needle or too sharp: no arc.
  EXPECT_FALSE(arc_through(Vec3::Zero(), Vec3::UnitZ(), Vec3(0, 0, -10), 100.0));
  EXPECT_FALSE(arc_through(Vec3::Zero(), Vec3::UnitZ(), Vec3(30, 0, 5), 100.0));
  EXPECT_FALSE(in_funnel(Vec3::Zero(), Vec3::UnitZ(), Vec3(30, 0, 5), 100.0));
}

// The local optimisation's parameters: a needle of three tangential arcs (100, 60 and 400 mm radii)
// sampled into poses is fitted back to its three joints; the arcs through them are the needle
// again; splitting its long arcs keeps the shape; a kink sharper than the minimum radius fits no
// arcs at all.
TEST(Polish, FittedWaypointsAreTheNeedlesJointsAndRebuildIt) {
  const double r_min = 50;
  std::vector<Pose> needle;
  std::vector<Vec3> joints;
  Pose at{Vec3(1, 2, 3), Vec3(0.2, 0.1, 1).normalized()};
  const double radii[] = {100, 60, 400}, lengths[] = {30, 25, 45};
  for (int i = 0; i < 3; ++i) {
    const Vec3 normal = tilted(at.t, 0, 1, 1.3 * i);
    const Arc a{at.p, at.t, normal, radii[i], lengths[i]};
    append_arc(needle, a);
    at = {a.point(a.length), a.tangent(a.length)};
    joints.push_back(at.p);
  }
  const auto fitted = fit_waypoints(needle, r_min);
  ASSERT_EQ(fitted.size(), 3u);
  for (std::size_t i = 0; i < 3; ++i) EXPECT_LT((fitted[i] - joints[i]).norm(), 1e-9) << i;
  const auto check_shape = [&](const std::vector<Vec3>& waypoints) {
    const auto arcs = arcs_through(needle.front(), waypoints, r_min);
    ASSERT_TRUE(arcs.has_value());
    std::vector<Pose> rebuilt;
    for (const Arc& a : *arcs) append_arc(rebuilt, a);
    double worst = 0;
    for (const Pose& q : needle) {
      double nearest = INFINITY;
      for (const Pose& r : rebuilt) nearest = std::min(nearest, (q.p - r.p).norm());
      worst = std::max(worst, nearest);
    }
    EXPECT_LT(worst, 0.2);  // within half the 0.25 mm pose spacing, and then some
  };
  check_shape(fitted);
  const auto split = split_long_arcs(needle.front(), fitted, r_min, 10.0);
  EXPECT_EQ(split.size(), 3u + 2u + 2u + 4u);  // 30 mm in 3 pieces, 25 in 3, 45 in 5
  check_shape(split);
  // A kink: a straight needle whose direction turns by 30 degrees at once.
  std::vector<Pose> kinked;
  for (int i = 0; i <= 40; ++i) kinked.push_back({Vec3(0, 0, 0.25 * i), Vec3::UnitZ()});
  const Vec3 d(0.5, 0, std::sqrt(0.75));
  for (int i = 1; i <= 40; ++i) kinked.push_back({Vec3(0, 0, 10) + 0.25 * i * d, d});
  EXPECT_TRUE(fit_waypoints(kinked, r_min).empty());
}

TEST(Kinematics, TurnThenStraightPointsAtTheTarget) {
  std::mt19937 rng(4);
  std::normal_distribution<double> n(0, 1);
  int checked = 0;
  for (int i = 0; i < 2000; ++i) {
    const Vec3 p(n(rng), n(rng), n(rng)), d = Vec3(n(rng), n(rng), n(rng)).normalized();
    const Vec3 side = perpendicular(d);
    const double ang = 0.6 * std::abs(n(rng)), rot = 6.283 * std::abs(n(rng));
    const Vec3 w = std::cos(rot) * side + std::sin(rot) * d.cross(side);
    const Vec3 x = p + 60.0 * (std::cos(ang) * d + std::sin(ang) * w);
    const auto tts = turn_toward(p, d, x, 100.0);
    if (!tts) continue;
    ++checked;
    const Vec3 end = tts->arc.point(tts->arc.length), t = tts->arc.tangent(tts->arc.length);
    EXPECT_LT((end + tts->straight * t - x).norm(), 1e-6) << i;
  }
  EXPECT_GT(checked, 500);
}

// Needles of two arcs and the shortest needle to a point: every piece joins the last one
// tangentially with a radius of at least r_min and the needle ends at the point; the shortest
// needle is no longer than any of them, agrees with a fine search over the first turn, and for a
// point inside the turning circle (no one-piece needle) two arcs reach it within a few mm of it.
TEST(Kinematics, TwoArcNeedlesReachPointsInsideTheTurningCircle) {
  std::mt19937 rng(5);
  std::normal_distribution<double> n(0, 1);
  const double r = 100.0, l_max = 120.0;
  int inside = 0, outside = 0;
  for (int i = 0; i < 400; ++i) {
    const Pose from{Vec3(n(rng), n(rng), n(rng)), Vec3(n(rng), n(rng), n(rng)).normalized()};
    const Vec3 side = perpendicular(from.t);
    const double ang = 0.8 * std::abs(n(rng)), rot = 6.283 * std::abs(n(rng)), dist = 10.0 + 50.0 * std::abs(n(rng));
    const Vec3 w = std::cos(rot) * side + std::sin(rot) * from.t.cross(side);
    const Vec3 x = from.p + dist * (std::cos(ang) * from.t + std::sin(ang) * w);
    const double best = shortest_needle(from, x, r);
    const bool in_circle = !turn_toward(from.p, from.t, x, r) && std::isfinite(best);
    (in_circle ? inside : outside) += 1;
    const auto two = two_arc_needles(from, x, r, l_max);
    double shortest_two = INFINITY;
    for (const auto& pieces : two) {
      ASSERT_EQ(pieces.size() >= 2, true);
      double length = 0;
      Pose at = from;
      for (const auto& piece : pieces) {
        EXPECT_LT((piece.start - at.p).norm(), 1e-6) << i;
        EXPECT_NEAR(piece.dir.dot(at.t), 1.0, 1e-9) << i;
        EXPECT_GE(piece.radius, r - 1e-9);
        at = {piece.point(piece.length), piece.tangent(piece.length)};
        length += piece.length;
      }
      EXPECT_LT((at.p - x).norm(), 1e-6) << i;
      EXPECT_LE(length, l_max + 1e-9);
      EXPECT_GE(length, best - 1e-6) << i;
      shortest_two = std::min(shortest_two, length);
    }
    for (const auto& pieces : one_piece_needles(from, x, r, l_max)) {
      double length = 0;
      for (const auto& piece : pieces) length += piece.length;
      EXPECT_GE(length, best - 1e-6) << i;
    }
    if (!in_circle) continue;
    EXPECT_TRUE(one_piece_needles(from, x, r, l_max).empty());
    // A fine search over the first turn away (in the plane of the tangent and x).
    const Vec3 v = x - from.p, away = -(v - v.dot(from.t) * from.t).normalized();
    double fine = INFINITY;
    for (double q = 0.0005; q < M_PI; q += 0.0005) {
      Arc first{from.p, from.t, away, r, r * q};
      if (const auto tts = turn_toward(first.point(first.length), first.tangent(first.length), x, r))
        fine = std::min(fine, first.length + tts->arc.length + tts->straight);
    }
    // (Needles of interest are short; a long way round may turn more than the search does.)
    if (std::min(best, fine) < 2.0 * l_max) {
      EXPECT_NEAR(best, fine, 0.2) << i;
    }
    if (best < l_max - 15.0) {
      EXPECT_LT(shortest_two, best + 10.0) << i;
    }
  }
  EXPECT_GT(inside, 50);
  EXPECT_GT(outside, 50);
  // A point straight behind is out of any needle's reach.
  EXPECT_FALSE(std::isfinite(shortest_needle({Vec3::Zero(), Vec3::UnitZ()}, Vec3(0, 0, -10), r)));
}

namespace {

// B's cylinder down the z axis from `start` (tree edge 0), `length` long and `radius` wide.
skeleton::Cylinder down_cylinder(const Vec3& start, double length, double radius) {
  skeleton::Cylinder c;
  c.edge = 0;
  c.start = start;
  c.direction = -Vec3::UnitZ();
  c.length = length;
  c.end = c.start + c.length * c.direction;
  c.radius = radius;
  return c;
}

// A small world: a vertical airway, one vessel, a B cylinder in the airway, and a valid plan
// leaving it through the wall at 30 degrees and curving (radius 200 mm) to a target.
struct World {
  Mask lungs, airways, vessels, obstacles;
  skeleton::Reach reach;
  RobotSettings robot;
  Plan plan;

  World() {
    Grid g;
    g.size = {100, 100, 160};
    lungs = Mask(g, 1);
    airways = Mask(g, 0);
    vessels = Mask(g, 0);
    for (std::int64_t k = 80; k < 160; ++k)
      for (std::int64_t j = 0; j < 100; ++j)
        for (std::int64_t i = 0; i < 100; ++i)
          if (std::hypot(double(i) - 50, double(j) - 50) <= 6) airways(i, j, k) = 1;
    add_vessel(Vec3(20, 50, 40));
    reach.b = {down_cylinder(Vec3(50, 50, 159), 70, 3)};
    robot = RobotSettings{};
    robot.needle_min_radius_mm = 100;
    // Bronchoscope down the axis to z = 95.
    for (double z = 159; z >= 95; z -= 1.0) plan.bronchoscope.push_back({Vec3(50, 50, z), -Vec3::UnitZ()});
    // Tube 20 mm long, 30 degrees off the axis; needle an arc of radius 200 mm, 40 mm long.
    set_tube(20);
    plan.status = planner::PlanStatus::found;
    plan.id = "t";
    rebuild_obstacles();
  }
  void add_vessel(const Vec3& c) {
    for (std::int64_t k = 0; k < 160; ++k)
      for (std::int64_t j = 0; j < 100; ++j)
        for (std::int64_t i = 0; i < 100; ++i)
          if ((Vec3(double(i), double(j), double(k)) - c).norm() <= 4) vessels(i, j, k) = 1;
    rebuild_obstacles();
  }
  void rebuild_obstacles() {
    obstacles = Mask(lungs.grid, obstacle::free);
    for (std::size_t n = 0; n < obstacles.data.size(); ++n)
      obstacles.data[n] = airways.data[n] ? obstacle::airway : vessels.data[n] ? obstacle::vessel : obstacle::free;
  }
  Verdict check(const Plan& p, TubeRegion rule = TubeRegion::lobe) const {
    return verify(p, {&lungs, &airways, &vessels, &obstacles, &reach, robot, rule});
  }
  // A straight tube of `length` mm from the bronchoscope's tip, 30 degrees off its axis, and the
  // needle's 40 mm arc from its end.
  void set_tube(double length) {
    const double a = 30.0 * M_PI / 180.0;
    const Vec3 d = Vec3(std::sin(a), 0, -std::cos(a)), tip0 = Vec3(50, 50, 95);
    plan.tube.clear();
    plan.needle.clear();
    for (double s = 0; s <= length + 1e-9; s += 0.5) plan.tube.push_back({tip0 + s * d, d});
    Arc arc;
    arc.start = plan.tube.back().p, arc.dir = d, arc.normal = Vec3(std::cos(a), 0, std::sin(a)), arc.radius = 200,
    arc.length = 40;
    for (double s = 0; s <= 40 + 1e-9; s += 0.25) plan.needle.push_back({arc.point(s), arc.tangent(s)});
    plan.target = plan.needle.back().p;
  }
  // Tissue that is not lung (label 0) in a sleeve round the bronchus, radii r0 to r1 from its axis.
  void sleeve(double r0, double r1) {
    for (std::int64_t k = 0; k < 160; ++k)
      for (std::int64_t j = 0; j < 100; ++j)
        for (std::int64_t i = 0; i < 100; ++i) {
          const double r = std::hypot(double(i) - 50, double(j) - 50);
          if (r > r0 && r <= r1 && !airways(i, j, k)) lungs(i, j, k) = 0;
        }
  }
};

bool mentions(const Verdict& v, const std::string& what) {
  for (const auto& m : v.violations)
    if (m.find(what) != std::string::npos) return true;
  return false;
}

}  // namespace

// The tube reaches B where its segment first enters a flat-ended cylinder, as the verifier's
// skeleton::inside sees it: checked against dense sampling, and beyond the end planes (where a
// capsule would still count) nothing is found.
TEST(Counters, SumOverThreadsAndNameEachCounterAsPlanFilesDo) {
  Counters a, b;
  a.iterations = 10, b.iterations = 5;
  a.tubes.add(TubeFailure::no_b), a.tubes.add(TubeFailure::no_b), b.tubes.add(TubeFailure::none);
  b.connect.tubes.add(TubeFailure::none), b.aim.arc_collisions = 2;
  b.sweep_candidates_part[1] = 3;
  b.start_tubes.add(TubeFailure::left_airway);
  a += b;
  EXPECT_EQ(a.iterations, 15);
  EXPECT_EQ(a.tubes[TubeFailure::no_b], 2);
  const json j = a.to_json();
  EXPECT_EQ(j.at("iterations"), 15);
  EXPECT_EQ(j.at("tube_no_B"), 2);
  EXPECT_EQ(j.at("tube_ok"), 1);
  EXPECT_EQ(j.at("connect_tube_ok"), 1);
  EXPECT_EQ(j.at("aim_arc_collisions"), 2);
  EXPECT_EQ(j.at("sweep_candidates_part2"), 3);
  EXPECT_EQ(j.at("start_tube_left_airway"), 1);
  // What stayed zero is left out.
  EXPECT_FALSE(j.contains("roots"));
  EXPECT_FALSE(j.contains("tube_angle"));
  EXPECT_EQ(j.size(), 7u) << j.dump();
}

TEST(PlanFile, StatusAndMissSurviveTheFileAndAnOddStatusIsRefused) {
  Plan p;
  p.id = "t1";
  p.status = PlanStatus::invalid_target;
  p.miss = {MissReason::invalid_target, "the target lies inside an airway"};
  const json j = p.to_json(RobotSettings{});
  EXPECT_EQ(j.at("status"), "invalid_target");
  EXPECT_EQ(j.at("details").at("miss"), "invalid_target");
  const Plan back = Plan::from_json(j, "t1.json");
  EXPECT_EQ(back.status, PlanStatus::invalid_target);
  EXPECT_EQ(back.miss.reason, MissReason::invalid_target);
  EXPECT_EQ(back.miss.text, "the target lies inside an airway");
  json odd = j;
  odd["status"] = "Found";
  try {
    (void)Plan::from_json(odd, "odd.json");
    ADD_FAILURE() << "an odd status was read";
  } catch (const Error& e) {
    EXPECT_EQ(e.code(), ExitCode::input);
    EXPECT_NE(std::string(e.what()).find("odd.json"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("\"Found\""), std::string::npos) << e.what();
  }
}

TEST(Search, SegmentInCylinderMatchesDenseSampling) {
  skeleton::Cylinder c;
  c.start = Vec3(1, 2, 3);
  c.direction = Vec3(1, 1, 0).normalized();
  c.length = 3.5;
  c.end = c.start + c.length * c.direction;
  c.radius = 0.45;
  std::mt19937 rng(11);
  std::normal_distribution<double> n(0, 1);
  int hits = 0, misses = 0;
  for (int i = 0; i < 3000; ++i) {
    const Vec3 mid = c.start + (c.length * 0.5 + 2.5 * n(rng)) * c.direction + 0.6 * Vec3(n(rng), n(rng), n(rng));
    const Vec3 d = Vec3(n(rng), n(rng), n(rng)).normalized();
    const Vec3 a = mid - 1.5 * d, b = mid + 1.5 * d;
    std::optional<double> first;
    for (int k = 0; k <= 30000 && !first; ++k)
      if (skeleton::inside(c, a + (k / 30000.0) * (b - a))) first = k / 30000.0;
    const auto hit = segment_in_cylinder(c, a, b);
    if (!first) {
      // A graze thinner than the sampling may be found exactly; it must lie on the cylinder.
      if (hit) {
        EXPECT_TRUE(skeleton::inside(c, *hit, 1e-6));
      }
      ++misses;
      continue;
    }
    ++hits;
    ASSERT_TRUE(hit) << "segment " << i;
    EXPECT_TRUE(skeleton::inside(c, *hit, 1e-6));
    EXPECT_LT(((*hit - a).norm() / 3.0) - *first, 1e-4);
    EXPECT_GT(((*hit - a).norm() / 3.0) - *first, -1.0 / 30000.0 - 1e-9);
  }
  EXPECT_GT(hits, 300);
  EXPECT_GT(misses, 300);
  // Past the end plane, within the radius of the end point: outside the flat end.
  const Vec3 beyond = c.end + 0.17 * c.direction;
  EXPECT_FALSE(segment_in_cylinder(c, beyond + Vec3(0, 0, -1), beyond + Vec3(0, 0, 1)));
  // Starting inside: the start itself.
  const Vec3 in = c.start + 1.0 * c.direction;
  EXPECT_LT((*segment_in_cylinder(c, in, in + Vec3(0, 0, 2)) - in).norm(), 1e-12);
}

TEST(Verify, AcceptsAValidPlanAndRejectsBrokenOnes) {
  World w;
  const Verdict ok = w.check(w.plan);
  ASSERT_TRUE(ok.ok) << (ok.violations.empty() ? "" : ok.violations.front());
  EXPECT_NEAR(ok.measures["piercing_angle_deg"].get<double>(), 30.0, 0.01);

  // A kink sharper than the minimum radius: the needle turns 10 degrees at once.
  Plan kink = w.plan;
  const std::size_t half = kink.needle.size() / 2;
  const Eigen::AngleAxisd turn(10.0 * M_PI / 180.0, Vec3::UnitY());
  for (std::size_t i = half + 1; i < kink.needle.size(); ++i) {
    kink.needle[i].p = kink.needle[half].p + turn * (w.plan.needle[i].p - w.plan.needle[half].p);
    kink.needle[i].t = turn * w.plan.needle[i].t;
  }
  kink.target = kink.needle.back().p;
  EXPECT_TRUE(mentions(w.check(kink), "sharper than")) << w.check(kink).violations.size();

  // A needle through a vessel.
  World wv;
  wv.add_vessel(w.plan.needle[w.plan.needle.size() / 2].p);
  EXPECT_TRUE(mentions(wv.check(wv.plan), "from an obstacle"));

  // A tube 60 mm long.
  Plan long_tube = w.plan;
  const Vec3 d = long_tube.tube.back().t;
  long_tube.tube.clear();
  const Vec3 base = w.plan.tube.back().p - 60.0 * d;
  for (double s = 0; s <= 60 + 1e-9; s += 0.5) long_tube.tube.push_back({base + s * d, d});
  long_tube.bronchoscope.back().p = base;
  EXPECT_TRUE(mentions(w.check(long_tube), "mm long, more than 50"));

  // A piercing angle of 50 degrees: the bronchoscope's tip turned away by 20 more degrees.
  Plan steep = w.plan;
  steep.bronchoscope.back().t = Eigen::AngleAxisd(20.0 * M_PI / 180.0, Vec3::UnitY()) * Vec3(-Vec3::UnitZ());
  const Verdict vs = w.check(steep);
  EXPECT_TRUE(mentions(vs, "piercing angle is 50")) << (vs.violations.empty() ? "" : vs.violations.front());

  // A bronchoscope pose in the airway's wall, and one whose tip is not in B.
  Plan outside = w.plan;
  outside.bronchoscope.front().p = Vec3(50, 58, 159);
  EXPECT_TRUE(mentions(w.check(outside), "room to the airway wall"));
  Plan off_b = w.plan;
  off_b.bronchoscope.back().t = Eigen::AngleAxisd(5.0 * M_PI / 180.0, Vec3::UnitY()) * Vec3(-Vec3::UnitZ());
  EXPECT_TRUE(mentions(w.check(off_b), "does not lie in B along the axis"));
}

// The bronchoscope's bend: a path that jogs 2.5 mm sideways within 1 mm, well inside the lumen,
// is refused for its bend, and the same jog eased over 30 mm passes.
TEST(Verify, RejectsABronchoscopeKinkSharperThanItsMinimumRadius) {
  World w;
  const auto jogged = [&](double over) {
    Plan p = w.plan;
    for (auto& q : p.bronchoscope) {
      const double z = q.p.z();
      // 0 above z = 140, 2.5 mm to +x below 140 - over, back to 0 between 115 and 115 - over.
      const auto ramp = [&](double from) { return std::clamp((from - z) / over, 0.0, 1.0); };
      const double x = 2.5 * (ramp(140) - ramp(115));
      q.p.x() = 50 + 0.5 * (1 - std::cos(M_PI * x / 2.5)) * 2.5;
    }
    return p;
  };
  const Verdict kinked = w.check(jogged(1.0));
  EXPECT_TRUE(mentions(kinked, "bends with a radius of"))
      << (kinked.violations.empty() ? "" : kinked.violations.front());
  EXPECT_LT(kinked.measures["bronchoscope_min_bend_radius_mm"].get<double>(), 5.0);
  const Verdict eased = w.check(jogged(12.0));
  EXPECT_TRUE(eased.ok) << (eased.violations.empty() ? "" : eased.violations.front());
  EXPECT_GE(eased.measures["bronchoscope_min_bend_radius_mm"].get<double>(), w.robot.bronchoscope_min_radius_mm);
  EXPECT_GE(eased.measures["bronchoscope_min_clearance_mm"].get<double>(), 3.0);
  // A stiffer scope refuses the eased jog too.
  World stiff;
  stiff.robot.bronchoscope_min_radius_mm = 100;
  EXPECT_TRUE(mentions(stiff.check(jogged(12.0)), "robot.bronchoscope_min_radius_mm"));
}

TEST(Verify, CountsFissureCrossingsAndRejectsThemWhenTheTubeAvoidsFissures) {
  World w;
  EXPECT_EQ(w.check(w.plan).measures["tube_fissure_crossings"].get<int>(), 0);
  // A fissure sheet at x = 57 across the tube (which crosses it 14 mm out, at z = 83, outside the
  // airway), three millimetres short of the needle's start.
  for (std::int64_t k = 70; k < 95; ++k)
    for (std::int64_t j = 0; j < 100; ++j)
      if (!w.airways(57, j, k)) w.obstacles(57, j, k) = obstacle::fissure;
  // Under the paper's rule (vessels) a crossing is counted, not rejected; under lobe (the
  // verifier's default) it is rejected whatever the plan says.
  w.plan.tube_rule = {TubeRegion::vessels, false};
  const Verdict crossing = w.check(w.plan, TubeRegion::vessels);
  EXPECT_TRUE(crossing.ok) << (crossing.violations.empty() ? "" : crossing.violations.front());
  EXPECT_EQ(crossing.measures["tube_fissure_crossings"].get<int>(), 1);
  EXPECT_TRUE(mentions(w.check(w.plan), "from a fissure"));
  Plan avoiding = w.plan;
  avoiding.tube_rule.avoids_fissures = true;
  EXPECT_TRUE(mentions(w.check(avoiding, TubeRegion::vessels), "from a fissure"));
  // The constraint travels with the plan file.
  const Plan reread = Plan::from_json(avoiding.to_json(w.robot), "test");
  EXPECT_TRUE(reread.tube_rule.fissures_blocked());
  EXPECT_EQ(reread.tube_rule.region, TubeRegion::vessels);
  EXPECT_FALSE(Plan::from_json(w.plan.to_json(w.robot), "test").tube_rule.fissures_blocked());
  Plan lobe = w.plan;
  lobe.tube_rule = {};
  const Plan lobe_read = Plan::from_json(lobe.to_json(w.robot), "test");
  EXPECT_EQ(lobe_read.tube_rule.region, TubeRegion::lobe);
  EXPECT_TRUE(lobe_read.tube_rule.fissures_blocked());
  // A plan file from before the rule was planned under vessels.
  json old = w.plan.to_json(w.robot);
  old.erase("constraints");
  EXPECT_EQ(Plan::from_json(old, "old").tube_rule.region, TubeRegion::vessels);
  old["constraints"] = {{"tube_region", "hilum"}};
  EXPECT_THROW(Plan::from_json(old, "bad"), lungplan::Error);
}

// The tube rule (planner.tube_region): a tube that runs 10 mm through tissue outside the lung
// (the hilum: a sleeve round the bronchus beyond its wall) is rejected under lobe and accepted
// under vessels; a tube outside the lung mask only within the airway wall is accepted under both.
TEST(Verify, TubeThroughTheHilumIsRejectedUnderTheLobeRule) {
  World w;
  w.set_tube(40);
  // The tube leaves the lumen (radius 6) 12 mm from its base; the sleeve from 7.6 to 12.6 mm off
  // the axis holds 10 mm of it (the radius grows by sin 30 = 0.5 mm per mm of tube).
  w.sleeve(7.6, 12.6);
  w.plan.tube_rule = {TubeRegion::vessels, false};
  const Verdict vessels = w.check(w.plan, TubeRegion::vessels);
  ASSERT_TRUE(vessels.ok) << (vessels.violations.empty() ? "" : vessels.violations.front());
  // (Nearest-voxel labels widen the 5 mm sleeve by up to a voxel, 2 mm along the tube.)
  EXPECT_NEAR(vessels.measures["tube_outside_region_mm"].get<double>(), 10.0, 2.0);
  EXPECT_NEAR(vessels.measures["tube_outside_lung_mm"].get<double>(), 10.0, 2.0);
  EXPECT_EQ(vessels.measures["tube_region_rule"], "vessels");
  const Verdict lobe = w.check(w.plan);
  EXPECT_FALSE(lobe.ok);
  EXPECT_TRUE(mentions(lobe, "the tube runs outside the lung"))
      << (lobe.violations.empty() ? "" : lobe.violations.front());
  EXPECT_EQ(lobe.measures["tube_region_rule"], "lobe");
  // A plan made under lobe is held to it even by a verifier told vessels.
  Plan strict = w.plan;
  strict.tube_rule = {};
  EXPECT_TRUE(mentions(w.check(strict, TubeRegion::vessels), "the tube runs outside the lung"));
  // Another lobe beyond the wall is outside the target's region too.
  World w2;
  w2.set_tube(40);
  for (std::size_t n = 0; n < w2.lungs.data.size(); ++n) {
    const auto ijk = w2.lungs.grid.unlinear(n);
    const double r = std::hypot(double(ijk[0]) - 50, double(ijk[1]) - 50);
    if (r > 7.6 && r <= 12.6) w2.lungs.data[n] = 2;
  }
  EXPECT_TRUE(mentions(w2.check(w2.plan), "outside the target's lobe"));
  // Outside the lung mask only within the wall (one voxel beyond the lumen, under 1.5 mm from the
  // nearest lumen voxel's centre): allowed under both.
  World w3;
  w3.set_tube(40);
  w3.sleeve(6.0, 7.0);
  const Verdict wall = w3.check(w3.plan);
  EXPECT_TRUE(wall.ok) << (wall.violations.empty() ? "" : wall.violations.front());
  EXPECT_GT(wall.measures["tube_outside_lung_mm"].get<double>(), 0.0);
  EXPECT_EQ(wall.measures["tube_outside_region_mm"].get<double>(), 0.0);
}

// A needle-only plan: the needle alone, checked as the needle of a full plan is, with only the
// obstacles its file says it waived round its start left out.
// Long because each waiver case and the plan file's round trip change one plan in turn.
TEST(Verify, NeedleOnlyPlansWaiveObstaclesNearTheStartAndNothingElse) {
  World w;
  Plan p;
  p.id = "n";
  p.status = PlanStatus::found;
  p.given_start = GivenStart{3.0, 0.0};
  p.needle = w.plan.needle;
  p.target = w.plan.target;
  Verdict v = w.check(p);
  ASSERT_TRUE(v.ok) << (v.violations.empty() ? "" : v.violations.front());
  // A vessel voxel about 1 mm beside the start: waived within 3 mm, an obstacle without the waiver.
  const Vec3 start = p.needle.front().p, side = perpendicular(p.needle.front().t);
  const Index3 near = w.lungs.grid.nearest_index(start + 1.0 * side);
  w.vessels(near[0], near[1], near[2]) = 1;
  w.rebuild_obstacles();
  v = w.check(p);
  EXPECT_TRUE(v.ok) << (v.violations.empty() ? "" : v.violations.front());
  Plan strict = p;
  strict.given_start->clearance_waived_mm = 0;
  EXPECT_TRUE(mentions(w.check(strict), "from an obstacle"));
  // The same voxel beside the needle's middle is an obstacle however much the start waives.
  World mid;
  const auto& q = p.needle[p.needle.size() / 2];
  const Index3 m = mid.lungs.grid.nearest_index(q.p + 1.0 * perpendicular(q.t));
  mid.vessels(m[0], m[1], m[2]) = 1;
  mid.rebuild_obstacles();
  EXPECT_TRUE(mentions(mid.check(p), "from an obstacle"));
  // A needle-only plan with a tube, or a needle too long, is refused.
  Plan tubed = p;
  tubed.tube = w.plan.tube;
  EXPECT_TRUE(mentions(w.check(tubed), "bronchoscope or tube stage"));
  World shorter;
  shorter.robot.needle_max_length_mm = 30;
  EXPECT_TRUE(mentions(shorter.check(p), "more than 30"));
  // Its file holds the needle stage alone, and reads back as needle-only.
  p.details = json::object();
  const json j = p.to_json(w.robot);
  EXPECT_EQ(j["stages"].size(), 1u);
  EXPECT_TRUE(j["stages"].contains("needle"));
  EXPECT_EQ(j["constraints"]["start_clearance_waived_mm"], 3.0);
  const Plan back = Plan::from_json(j, "n.json");
  ASSERT_TRUE(back.given_start.has_value());
  EXPECT_EQ(back.given_start->clearance_waived_mm, 3.0);
  EXPECT_EQ(back.stages().size(), 1u);
  EXPECT_TRUE(w.check(back).ok);
  json with_tube = j;
  with_tube["stages"]["tube"] = j["stages"]["needle"];
  EXPECT_THROW(Plan::from_json(with_tube, "n.json"), Error);
  json waives_much = j;
  waives_much["constraints"]["start_clearance_waived_mm"] = 50;
  EXPECT_THROW(Plan::from_json(waives_much, "n.json"), Error);
  // A needle ending 0.6 mm short of the target: refused at the target, accepted with a goal
  // tolerance of 1 mm, refused again with 0.5 mm; a tolerance beyond 5 mm, or in a full plan's
  // file, is a broken file.
  Plan shy = p;
  shy.target = p.needle.back().p + 0.6 * p.needle.back().t;
  EXPECT_TRUE(mentions(w.check(shy), "mm from the target"));
  shy.given_start->goal_tolerance_mm = 1.0;
  v = w.check(shy);
  EXPECT_TRUE(v.ok) << (v.violations.empty() ? "" : v.violations.front());
  EXPECT_NEAR(v.measures["needle_end_from_target_mm"].get<double>(), 0.6, 1e-9);
  shy.given_start->goal_tolerance_mm = 0.5;
  EXPECT_TRUE(mentions(w.check(shy), "beyond the goal tolerance"));
  json loose = j;
  loose["constraints"]["goal_tolerance_mm"] = 6;
  EXPECT_THROW(Plan::from_json(loose, "n.json"), Error);
  json full_with_tolerance = w.plan.to_json(w.robot);
  full_with_tolerance["constraints"]["goal_tolerance_mm"] = 1;
  EXPECT_THROW(Plan::from_json(full_with_tolerance, "t.json"), Error);
}

TEST(NeedleOnly, StartPosesAreRigidTransformsReadInTheirFrame) {
  lungplan::test::TempDir dir("start");
  // A quarter turn about z: the insertion direction (third column) is z itself.
  lungplan::test::write_text(dir / "ras.txt", "0 -1 0 10\n1 0 0 20\n0 0 1 -30\n0 0 0 1\n");
  Pose p = read_start_pose(dir / "ras.txt", Frame::RAS);
  EXPECT_TRUE(p.p.isApprox(Vec3(-10, -20, -30)));
  EXPECT_TRUE(p.t.isApprox(Vec3(0, 0, 1)));
  // Tilted toward x in LPS, commas as separators.
  const double c = std::cos(0.3), s = std::sin(0.3);
  lungplan::test::write_text(dir / "lps.txt", std::to_string(c) + ",0," + std::to_string(s) + ",1\n0,1,0,2\n" +
                                                  std::to_string(-s) + ",0," + std::to_string(c) + ",3\n0,0,0,1\n");
  p = read_start_pose(dir / "lps.txt", Frame::LPS);
  EXPECT_TRUE(p.p.isApprox(Vec3(1, 2, 3)));
  EXPECT_NEAR(p.t.x(), s, 1e-5);
  const auto refused = [&](const std::string& text, const std::string& why) {
    lungplan::test::write_text(dir / "bad.txt", text);
    try {
      read_start_pose(dir / "bad.txt", Frame::RAS);
      ADD_FAILURE() << "accepted: " << text;
    } catch (const Error& e) {
      EXPECT_EQ(e.code(), ExitCode::input);
      const std::string what = e.what();
      EXPECT_NE(what.find("bad.txt"), std::string::npos) << what;
      EXPECT_NE(what.find(why), std::string::npos) << what;
    }
  };
  refused("2 0 0 0\n0 2 0 0\n0 0 2 0\n0 0 0 1\n", "not orthonormal");
  refused("1 0 0 0\n0 1 0 0\n0 0 -1 0\n0 0 0 1\n", "determinant");
  refused("1 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 1 1\n", "last row");
  refused("1 0 0 0\n0 1 0 0\n0 0 1 0\n", "holds 12 numbers");
  refused("1 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 one\n", "not a finite number");
}

// The shortest needle into a goal ball: never longer than to its centre, ending inside it, its
// length that of the shortest needle to its end, and no longer than the shortest needle to any of
// many points drawn in the ball (to 0.01 mm), for points ahead, beside, inside a turning circle
// and behind the start.
TEST(NeedleOnly, ShortestIntoBallIsTheLeastOverTheBall) {
  const Pose start{Vec3::Zero(), Vec3::UnitZ()};
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> u(-1, 1);
  const double r = 50;
  for (const Vec3& x : {Vec3(0, 0, 60), Vec3(20, 0, 40), Vec3(3, 0, 2), Vec3(30, 40, 10), Vec3(0, 1, -20),
                        Vec3(99.5, 0, 1), Vec3(0.2, 0.3, 80)}) {
    for (const double tol : {0.0, 0.5, 1.0, 2.0}) {
      const BallPoint b = shortest_into_ball(start, x, tol, r);
      EXPECT_LE((b.point - x).norm(), tol + 1e-9);
      EXPECT_LE(b.shortest_mm, shortest_needle(start, x, r));
      EXPECT_DOUBLE_EQ(b.shortest_mm, shortest_needle(start, b.point, r));
      double least = INFINITY;
      for (int n = 0; n < 20000; ++n) {
        Vec3 d(u(rng), u(rng), u(rng));
        if (d.norm() > 1) continue;
        least = std::min(least, shortest_needle(start, x + tol * d, r));
      }
      if (std::isfinite(least)) {
        EXPECT_LE(b.shortest_mm, least + 0.01) << x.transpose() << " tol " << tol;
      }
    }
  }
  // A point an arc of radius 49 mm reaches with 60 mm is out of reach for 50 mm and 120 mm, but a point 1 mm
  // nearer is not: the reach bound with a 1 mm tolerance says reachable.
  const Vec3 edge(49 * (1 - std::cos(60.0 / 49)), 0, 49 * std::sin(60.0 / 49));
  EXPECT_FALSE(reach_bound(start, edge, 50, 120).reachable(120));
  const ReachBound within = reach_bound(start, edge, 50, 120, 1.0);
  EXPECT_TRUE(within.reachable(120));
  EXPECT_LE((within.nearest - edge).norm(), 1.0);
  EXPECT_LE(shortest_needle(start, within.nearest, 50), 120);
}

// The exact reach bound: a point 20 mm aside and 40 mm ahead lies on an arc of radius 50 mm;
// a needle of radius 100 mm and 120 mm cannot get there, one of 50 mm can, and a point behind
// the start is reached by no radius.
TEST(NeedleOnly, ReachBoundGivesTheRadiusThatWouldReach) {
  const Pose start{Vec3::Zero(), Vec3::UnitZ()};
  const Vec3 x(20, 0, 40);
  const ReachBound far = reach_bound(start, x, 100, 120);
  EXPECT_FALSE(far.reachable(120));
  EXPECT_GE(far.radius_that_reaches_mm, 50.0 - 1e-6);
  EXPECT_LT(far.radius_that_reaches_mm, 100.0);
  EXPECT_LE(shortest_needle(start, x, far.radius_that_reaches_mm), 120 + 1e-6);
  EXPECT_GT(shortest_needle(start, x, far.radius_that_reaches_mm + 0.01), 120);
  const ReachBound near = reach_bound(start, x, 50, 120);
  EXPECT_TRUE(near.reachable(120));
  EXPECT_DOUBLE_EQ(near.radius_that_reaches_mm, 50.0);
  EXPECT_EQ(reach_bound(start, Vec3(0, 0, -40), 50, 120).radius_that_reaches_mm, 0.0);
}

// An environment made in memory, as a stage body or a test makes one: a block of lung with a
// vessel ball in it. Its fields are built (nothing is mapped), the needle keeps r_voxel from the
// vessel and inside the region, no risk map reads as zero, and a given needle start waives the
// obstacles round it and nothing else.
TEST(Environment, MadeFromMasksInMemory) {
  Grid g;
  g.size = {40, 40, 40};
  const auto ball = [&](Mask& m, const Vec3& c, double r, std::uint8_t v) {
    for (std::int64_t k = 0; k < 40; ++k)
      for (std::int64_t j = 0; j < 40; ++j)
        for (std::int64_t i = 0; i < 40; ++i)
          if ((g.to_world(i, j, k) - c).norm() <= r) m(i, j, k) = v;
  };
  EnvironmentInputs in;
  in.lungs = Mask(g, 0);
  for (std::int64_t k = 5; k < 35; ++k)
    for (std::int64_t j = 5; j < 35; ++j)
      for (std::int64_t i = 5; i < 35; ++i) in.lungs(i, j, k) = 1;
  in.airways = Mask(g, 0);
  in.vessels = Mask(g, 0);
  in.obstacles = Mask(g, 0);
  const Vec3 vessel(25, 25, 25);
  ball(in.vessels, vessel, 2.0, 1);
  ball(in.obstacles, vessel, 2.0, obstacle::vessel);
  for (std::size_t n = 0; n < in.lungs.data.size(); ++n)
    if (!in.lungs.data[n]) in.obstacles.data[n] = obstacle::outside_lung;
  in.region_names = {{"1", "block"}};
  const auto copy = [](const EnvironmentInputs& from) {
    EnvironmentInputs to;
    to.lungs = from.lungs.clone(), to.airways = from.airways.clone(), to.vessels = from.vessels.clone();
    to.obstacles = from.obstacles.clone(), to.region_names = from.region_names;
    return to;
  };
  const Environment env(copy(in), RobotSettings{});
  EXPECT_EQ(env.region_at({20, 20, 20}), 1);
  EXPECT_EQ(env.region_at({2, 2, 2}), 0);
  EXPECT_EQ(env.region_name(1), "block");
  EXPECT_EQ(env.risk_at({20, 20, 20}), 0.0f);
  const double r = env.r_voxel();
  EXPECT_TRUE(env.needle_free(1, {15, 15, 15}));
  EXPECT_FALSE(env.needle_free(1, vessel + Vec3(2.0 + 0.5 * r, 0, 0)));  // within r_voxel of the ball's rim
  EXPECT_TRUE(env.needle_free(1, vessel + Vec3(2.0 + r + 1.5, 0, 0)));
  EXPECT_FALSE(env.needle_free(1, {5.0, 20, 20}));  // at the region's face
  EXPECT_EQ(env.fields_mapped(), 0);
  EXPECT_FALSE(env.needle_start().has_value());
  // A start beside the vessel waives it within 3 mm of the start, not beyond.
  const Vec3 beside = vessel + Vec3(3.0, 0, 0);
  const Environment started(copy(in), RobotSettings{}, {}, NeedleStart{{beside, Vec3::UnitX()}, 3.0});
  EXPECT_TRUE(started.needle_start().has_value());
  EXPECT_FALSE(env.needle_free(1, beside));
  EXPECT_TRUE(started.needle_free(1, beside));
  EXPECT_FALSE(started.needle_free(1, vessel - Vec3(2.0 + 0.5 * r, 0, 0)));  // the ball's other side
}

namespace {

// A block of lung with a vessel ball, and a plan whose tube runs up the z axis at x = y = 40 from
// z = 10 to 20 and whose needle runs straight on to the target at z = 70; its depth margin of 2 mm
// with a straight witness from each moved start (z = 20 +- level).
struct WitnessBench {
  Mask lungs, airways, vessels, obstacles;
  skeleton::Reach reach;
  Plan plan;
  Vec3 ball{47.95, 40, 61.07};  // on the arc of radius 100 mm from (40, 40, 22) bending toward +x, 23 deg on
  WitnessBench() {
    Grid g;
    g.size = {90, 90, 90};
    lungs = Mask(g, 0), airways = Mask(g, 0), vessels = Mask(g, 0), obstacles = Mask(g, obstacle::outside_lung);
    for (std::int64_t k = 5; k < 85; ++k)
      for (std::int64_t j = 5; j < 85; ++j)
        for (std::int64_t i = 5; i < 85; ++i) {
          lungs(i, j, k) = 1;
          const bool in_ball = (g.to_world(i, j, k) - ball).norm() <= 2.0;
          obstacles(i, j, k) = in_ball ? obstacle::vessel : obstacle::free;
          vessels(i, j, k) = in_ball ? 1 : 0;
        }
    plan.id = "hand-made";
    plan.status = PlanStatus::found;
    plan.target = {40, 40, 70};
    for (double z = 10; z <= 20; z += 1) plan.tube.push_back({{40, 40, z}, Vec3::UnitZ()});
    for (double z = 20; z <= 70; z += 0.5) plan.needle.push_back({{40, 40, z}, Vec3::UnitZ()});
    json witnesses = json::array();
    for (double level : {0.5, 1.0, 1.5, 2.0})
      for (int k = 0; k < 2; ++k) {
        const double z = k == 0 ? 20 + level : 20 - level;
        Witness w{MarginKind::depth, level, k, {{40, 40, z}, Vec3::UnitZ()}, {}};
        Arc a;
        a.start = w.start.p, a.dir = Vec3::UnitZ(), a.length = 70 - z;
        w.arcs.push_back(a);
        witnesses.push_back(w.to_json());
      }
    plan.details["margin"] = {{"depth_mm", 2.0}, {"witnesses", witnesses}};
  }
  VerifyInputs inputs() const { return {&lungs, &airways, &vessels, &obstacles, &reach, RobotSettings{}}; }
};

}  // namespace

// The witnesses of a margin are what backs it: all valid, the claim stands; one of them (depth 2 mm,
// deeper) replaced by a needle that bends into the vessel, the margin verified is the 1.5 mm its valid
// witnesses support and the claim of 2 is refused naming that witness; a level without its witnesses
// is refused as well; without witnesses at all the margin is unverified, never a number.
TEST(Margin, WitnessesBackTheClaimAndACollidingOneLowersIt) {
  WitnessBench b;
  MarginVerdict ok = verify_margin(b.plan, b.inputs());
  EXPECT_TRUE(ok.witnessed);
  EXPECT_TRUE(ok.violations.empty()) << ok.violations.front();
  EXPECT_EQ(ok.verified["depth_mm"].get<double>(), 2.0);
  EXPECT_EQ(ok.summary(), "depth 2 mm");

  Plan colliding = b.plan;
  for (auto& w : colliding.details["margin"]["witnesses"])
    if (w["level"] == 2.0 && w["k"] == 0) {
      Witness bent = Witness::from_json(w, "test");
      bent.arcs.front().radius = 100, bent.arcs.front().normal = Vec3::UnitX();
      bent.arcs.front().length = 100 * 23 * M_PI / 180;
      ASSERT_LT((bent.arcs.front().point(bent.arcs.front().length) - b.ball).norm(), 0.1);
      w = bent.to_json();
    }
  const MarginVerdict lowered = verify_margin(colliding, b.inputs());
  EXPECT_EQ(lowered.verified["depth_mm"].get<double>(), 1.5);
  ASSERT_EQ(lowered.violations.size(), 1u);
  EXPECT_NE(lowered.violations[0].find("claims depth_mm = 2 but its witnesses support 1.5"), std::string::npos)
      << lowered.violations[0];
  EXPECT_NE(lowered.violations[0].find("depth 2 mm toward direction 0"), std::string::npos) << lowered.violations[0];
  EXPECT_NE(lowered.violations[0].find("from an obstacle"), std::string::npos) << lowered.violations[0];

  Plan overclaimed = b.plan;
  overclaimed.details["margin"]["depth_mm"] = 3.0;
  const MarginVerdict refused = verify_margin(overclaimed, b.inputs());
  ASSERT_EQ(refused.violations.size(), 1u);
  EXPECT_NE(refused.violations[0].find("no witness for depth 3 mm toward direction 0"), std::string::npos)
      << refused.violations[0];

  Plan bare = b.plan;
  bare.details["margin"].erase("witnesses");
  const MarginVerdict unverified = verify_margin(bare, b.inputs());
  EXPECT_TRUE(unverified.claimed);
  EXPECT_FALSE(unverified.witnessed);
  EXPECT_EQ(unverified.summary(), "unverified (no witnesses)");
}

namespace {

// Lung everywhere, one bronchus down the z axis at x = y = 50 from z = 100 to 60 (radius 3 mm) and
// B's cylinder along it.
Environment bronchus_world() {
  Grid g;
  g.size = {100, 100, 130};
  EnvironmentInputs in;
  in.lungs = Mask(g, 1);
  in.airways = Mask(g, 0);
  in.vessels = Mask(g, 0);
  in.obstacles = Mask(g, obstacle::free);
  for (std::int64_t k = 55; k <= 110; ++k)
    for (std::int64_t j = 0; j < 100; ++j)
      for (std::int64_t i = 0; i < 100; ++i)
        if (std::hypot(double(i) - 50, double(j) - 50) <= 3)
          in.airways(i, j, k) = 1, in.obstacles(i, j, k) = obstacle::airway;
  const skeleton::Cylinder c = down_cylinder(Vec3(50, 50, 100), 40, 3);
  in.reach.b = {c};
  in.reach.p = {c};
  in.region_names = {{"1", "lung"}};
  return Environment(std::move(in), RobotSettings{});
}

}  // namespace

// A target beside the top of the bronchus lies inside the turning circle of every tube the cone of
// 45 degrees allows (the needle would have to turn away and back, several hundred millimetres):
// the certificate holds, and the planner ends at once with its account instead of spending the
// time limit. Checked against a finer lattice than the certificate's (tips 0.5 mm apart, directions
// 1 degree apart, points 0.5 mm apart along each tube): no tube end is within l_needle. A target in
// front of the bronchus gets no certificate (the phantom's plans, tests/golden, are planned with it).
TEST(Certificate, ATargetOutOfReachEndsAtOnceAndOneAheadIsNotCertified) {
  const Environment env = bronchus_world();
  const RobotSettings robot;
  const Vec3 beside(75, 50, 99), ahead(50, 60, 20);
  const auto c = reach_certificate(env, 1, beside, 2.0);
  ASSERT_TRUE(c.certified);
  EXPECT_GT(c.tubes, 0);
  EXPECT_GT(c.shortest_needle_mm, robot.needle_max_length_mm);
  double finest = INFINITY;
  const double step = M_PI / 180.0;
  for (double z = 100; z >= 60; z -= 0.5)
    for (double polar = 0; polar <= M_PI / 4 + 1e-9; polar += step)
      for (double phi = 0; phi<2 * M_PI; phi += polar> 0 ? step / std::sin(polar) : 2 * M_PI) {
        const Vec3 tip(50, 50, z),
            d(std::sin(polar) * std::cos(phi), std::sin(polar) * std::sin(phi), -std::cos(polar));
        if ((beside - tip).dot(d) < 0) continue;
        for (double s = 3; s <= robot.tube_max_length_mm; s += 0.5)
          finest = std::min(finest, shortest_needle({tip + s * d, d}, beside, robot.needle_min_radius_mm));
      }
  EXPECT_GT(finest, robot.needle_max_length_mm);
  EXPECT_FALSE(reach_certificate(env, 1, ahead, 2.0).certified);

  Settings s;
  s.time_limit = 30;
  const auto t0 = std::chrono::steady_clock::now();
  const Plan missed = plan(env, {"beside", beside, s, 1});
  const double took = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  EXPECT_FALSE(missed.found());
  EXPECT_EQ(missed.miss.reason, MissReason::out_of_reach);
  EXPECT_NE(missed.miss.text.find("certified out of reach"), std::string::npos) << missed.miss.text;
  EXPECT_TRUE(missed.details.contains("certificate"));
  EXPECT_LT(took, 10.0);  // a third of the time limit at most, on the slowest (sanitizer) build
}
