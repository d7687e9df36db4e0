// The bronchoscope's smoothed path (skeleton/scope.hpp): the bend measure on known curves, an
// airway with a right-angled corner that a 10 mm bend gets round by cutting it, one too narrow to
// get round, and the reach stage dropping what the bend cannot enter.
#include <cmath>

#include <gtest/gtest.h>

#include "skeleton/reach.hpp"
#include "skeleton/scope.hpp"

using namespace lungplan;
using namespace lungplan::skeleton;

namespace {

// An airway of radius `r` mm (0.5 mm voxels) down z from the volume's top edge to z = 40, then
// along +x to its end: an L whose corner's centreline turns through 90 degrees at once.
struct Elbow {
  Mask lumen;
  std::vector<Vec3> centreline;
  explicit Elbow(double r) {
    Grid g;
    g.spacing = Vec3::Constant(0.5);
    g.size = {200, 60, 200};
    lumen = Mask(g, 0);
    for (std::int64_t k = 0; k < g.size[2]; ++k)
      for (std::int64_t j = 0; j < g.size[1]; ++j)
        for (std::int64_t i = 0; i < g.size[0]; ++i) {
          const Vec3 p = g.to_world(i, j, k);
          const bool down = p.z() >= 40 && std::hypot(p.x() - 20, p.y() - 15) <= r;
          const bool along = p.x() >= 20 && std::hypot(p.z() - 40, p.y() - 15) <= r;
          const bool corner = (p - Vec3(20, 15, 40)).norm() <= r;
          lumen(i, j, k) = down || along || corner;
        }
    for (double z = 99.5; z > 40; z -= 0.5) centreline.push_back({20, 15, z});
    for (double x = 20; x <= 90; x += 0.5) centreline.push_back({x, 15, 40});
  }
};

double sharpest(const std::vector<Vec3>& path, const Vec3& axis) {
  const auto r = bend_radii(path, axis);
  return *std::min_element(r.begin(), r.end());
}

}  // namespace

TEST(Scope, BendRadiiMeasureCirclesAndKinks) {
  // A quarter circle of radius 20 mm, points 0.5 mm apart, continued straight along its end tangent.
  std::vector<Vec3> arc;
  for (double s = 0; s <= 0.5 * M_PI * 20 + 1e-9; s += 0.5)
    arc.push_back(20 * Vec3(std::sin(s / 20), 1 - std::cos(s / 20), 0));
  const double s_end = 0.5 * double(arc.size() - 1);
  const Vec3 end_tangent(std::cos(s_end / 20), std::sin(s_end / 20), 0);
  EXPECT_NEAR(sharpest(arc, end_tangent), 20, 0.2);
  // The same arc arriving at a tip turned 60 degrees from it: the tip's bend is sharp.
  EXPECT_LT(sharpest(arc, Vec3(-1, 1, 0)), 5);
  // A straight line has no bend; a right-angled corner bends with radius about 1.4 mm in a 4 mm window.
  const std::vector<Vec3> line = {{0, 0, 0}, {10, 0, 0}, {20, 0, 0}};
  EXPECT_TRUE(std::isinf(sharpest(line, Vec3::UnitX())));
  const std::vector<Vec3> corner = {{0, 0, 0}, {10, 0, 0}, {10, 10, 0}};
  EXPECT_NEAR(sharpest(corner, Vec3::UnitY()), std::sqrt(2.0), 0.01);
}

TEST(Scope, SmoothsACornerWithinTheLumenAndTheBend) {
  const Elbow elbow(6.0);  // 12 mm across: 3 mm of room round a 6 mm scope's centre
  const LumenField lumen = LumenField::build(elbow.lumen);
  const RobotSettings robot;  // 6 mm scope, 10 mm bend
  ASSERT_LT(sharpest(elbow.centreline, Vec3::UnitX()), 2.0);
  const ScopePath path = smooth_scope_path(elbow.centreline, Vec3::UnitX(), lumen, robot);
  ASSERT_TRUE(path.ok) << path.problem;
  EXPECT_GE(path.min_bend_radius_mm, robot.bronchoscope_min_radius_mm);
  EXPECT_GE(sharpest(path.points, Vec3::UnitX()), robot.bronchoscope_min_radius_mm);
  EXPECT_GE(path.min_clearance_mm, 3.0 - lumen.tolerance());
  // It starts within a step of the centreline's start, ends at its tip arriving along the axis,
  // and its points are at most 1 mm apart.
  EXPECT_LE((path.points.front() - elbow.centreline.front()).norm(), 1.0);
  EXPECT_LT((path.points.back() - elbow.centreline.back()).norm(), 1e-9);
  const Vec3 arrival = path.points.back() - path.points[path.points.size() - 2];
  EXPECT_GT(arrival.normalized().dot(Vec3::UnitX()), std::cos(0.5 * M_PI / 180));
  double gap = 0;
  for (std::size_t i = 1; i < path.points.size(); ++i)
    gap = std::max(gap, (path.points[i] - path.points[i - 1]).norm());
  EXPECT_LE(gap, 1.0 + 1e-9);
  // It cut the corner: its point nearest the corner lies inside the bend, off the centreline.
  double cut = 1e9;
  for (const auto& p : path.points) cut = std::min(cut, (p - Vec3(20, 15, 40)).norm());
  EXPECT_GT(cut, 1.0);
  // A stiffer scope, 40 mm: the same corner needs more room than there is.
  RobotSettings stiff = robot;
  stiff.bronchoscope_min_radius_mm = 40;
  const ScopePath failed = smooth_scope_path(elbow.centreline, Vec3::UnitX(), lumen, stiff);
  EXPECT_FALSE(failed.ok);
  EXPECT_NE(failed.problem.find("robot.bronchoscope_min_radius_mm"), std::string::npos) << failed.problem;
}

TEST(Scope, ANarrowCornerCannotBeEnteredAndReachDropsIt) {
  // 7.2 mm across: 0.6 mm of room, too little to cut a right angle with a 10 mm bend.
  const Elbow elbow(3.6);
  const LumenField lumen = LumenField::build(elbow.lumen);
  const RobotSettings robot;
  const ScopePath path = smooth_scope_path(elbow.centreline, Vec3::UnitX(), lumen, robot);
  EXPECT_FALSE(path.ok);
  EXPECT_NE(path.problem.find("cannot bend"), std::string::npos) << path.problem;
  // The same as a tree of two edges: B keeps the trachea-like edge and drops the branch.
  Tree tree;
  tree.nodes = {{0, Vec3(20, 15, 99.5)}, {1, Vec3(20, 15, 40)}, {2, Vec3(90, 15, 40)}};
  tree.root = 0;
  TreeEdge down, along;
  down.id = 0, down.start = 0, down.end = 1, down.parent = -1, down.radius_mm = 3.6;
  along.id = 1, along.start = 1, along.end = 2, along.parent = 0, along.radius_mm = 3.6;
  for (const auto& p : elbow.centreline) (p.x() > 20 ? along : down).centreline.push_back(p);
  along.centreline.insert(along.centreline.begin(), Vec3(20, 15, 40));
  tree.edges = {down, along};
  const Reach reach = compute_reach(tree, elbow.lumen, robot, ReachSettings{});
  bool down_kept = false;
  for (const auto& c : reach.b) {
    EXPECT_NE(c.edge, 1) << "the branch past the corner stays in B";
    down_kept = down_kept || c.edge == 0;
  }
  EXPECT_TRUE(down_kept);
  EXPECT_EQ(reach.b.size(), reach.p.size());
  EXPECT_GE(reach.stats["bend"]["cylinders_dropped"].get<int>(), 1);
  // A 4 mm scope bending at 3 mm has the room to enter it.
  RobotSettings supple = robot;
  supple.bronchoscope_diameter_mm = 4;
  supple.bronchoscope_min_radius_mm = 3;
  const Reach loose = compute_reach(tree, elbow.lumen, supple, ReachSettings{});
  EXPECT_TRUE(std::any_of(loose.b.begin(), loose.b.end(), [](const Cylinder& c) { return c.edge == 1; }));
}
