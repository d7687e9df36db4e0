// Planner: kinematics, plan files, the verifier against broken plans, and planning on real data.
#include <gtest/gtest.h>

#include <random>

#include "planner/kinematics.hpp"
#include "planner/plan.hpp"
#include "tests/helpers.hpp"

using namespace lungplan;
using namespace lungplan::planner;

TEST(Kinematics, ArcThroughReachesThePointWithTheRightRadius) {
  std::mt19937 rng(3);
  std::normal_distribution<double> n(0, 1);
  int checked = 0;
  for (int i = 0; i < 2000; ++i) {
    const Vec3 p(n(rng), n(rng), n(rng)), d = Vec3(n(rng), n(rng), n(rng)).normalized();
    const Vec3 x = p + 40.0 * Vec3(n(rng), n(rng), n(rng)).normalized();
    const auto arc = arc_through(p, d, x, 100.0);
    if (!arc) continue;
    ++checked;
    EXPECT_LT((arc->point(arc->length) - x).norm(), 1e-6);
    EXPECT_GE(arc->radius, 100.0);
    EXPECT_NEAR(arc->tangent(0).dot(d), 1.0, 1e-9);
    EXPECT_TRUE(in_funnel(p, d, x, 100.0));
  }
  EXPECT_GT(checked, 100);
  // Behind the needle or too sharp: no arc.
  EXPECT_FALSE(arc_through(Vec3::Zero(), Vec3::UnitZ(), Vec3(0, 0, -10), 100.0));
  EXPECT_FALSE(arc_through(Vec3::Zero(), Vec3::UnitZ(), Vec3(30, 0, 5), 100.0));
  EXPECT_FALSE(in_funnel(Vec3::Zero(), Vec3::UnitZ(), Vec3(30, 0, 5), 100.0));
}

TEST(Kinematics, TurnThenStraightPointsAtTheTarget) {
  std::mt19937 rng(4);
  std::normal_distribution<double> n(0, 1);
  int checked = 0;
  for (int i = 0; i < 2000; ++i) {
    const Vec3 p(n(rng), n(rng), n(rng)), d = Vec3(n(rng), n(rng), n(rng)).normalized();
    const Vec3 x = p + 60.0 * Vec3(n(rng), n(rng), n(rng)).normalized();
    const auto tts = turn_toward(p, d, x, 100.0);
    if (!tts) continue;
    ++checked;
    const Vec3 end = tts->arc.point(tts->arc.length), t = tts->arc.tangent(tts->arc.length);
    EXPECT_LT((end + tts->straight * t - x).norm(), 1e-6) << i;
  }
  EXPECT_GT(checked, 500);
}
