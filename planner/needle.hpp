#pragma once
// Needle-only planning (planner.planner needle_only, lungplan-plan --needle-only --start-pose):
// the needle alone, from a given start pose to the target, the problem the UNC steerable-needle
// planner (Fu, Salzman and Alterovitz, RSS 2021 / ICRA 2022) solves and for which Med-MPD ships
// five start poses per lung. The start is a single point of P with a fixed direction, so the
// backward planner's pieces serve: the exact reach bound (shortest_needle) answers "outside the
// reachable set" before any search, the one- and two-arc shots of the tube sweep come first, and
// the forward planner's needle tree (NeedleTree) grows from the start until the time is up.
//
// Obstacles are the needle stage's (airways, large vessels, fissures and everything outside the
// target's planning region), except that, as the UNC planner does (AddToWhiteList(start, 3)),
// obstacle voxels whose centres lie within kStartClearanceWaivedMm of the start are ignored:
// Med-MPD's start poses sit at the airway wall, some in a lumen voxel. Plans say so in their
// constraints, and the verifier leaves the same voxels out.
#include <filesystem>
#include <memory>
#include <optional>
#include <string>

#include "core/frame.hpp"
#include "core/volume.hpp"
#include "planner/kinematics.hpp"
#include "planner/planner.hpp"

namespace lungplan::planner {

inline constexpr double kStartClearanceWaivedMm = 3.0;

// A start pose file: four rows of four numbers (spaces or commas), a rigid transform whose last
// row is 0 0 0 1, in `frame`. Returns the translation and the third rotation column (the
// insertion direction) in LPS. An input error names the file and what is wrong with it.
Pose read_start_pose(const std::filesystem::path& file, Frame frame);

// Why a start pose cannot be planned from ("" when it can): outside the volume or the lungs, or
// inside a large vessel. A start in an airway lumen voxel is allowed (the needle leaves the
// bronchoscope there), as are obstacles within kStartClearanceWaivedMm of it.
std::string start_problem(const Mask& lungs, const Mask& obstacles, const Pose& start);

// The point within `tolerance` of x that the shortest needle of radius at least r from `from`
// reaches, and that needle's length (x itself when tolerance is 0). The needle's start and
// direction make the problem planar: the ball round x is the disc round x in the plane of the
// start's direction and x, and as the shortest length has a gradient of norm 1 (the needle's final
// direction) everywhere but where a turning circle cuts the disc, its least value lies on the
// disc's rim or where a turning circle meets the rim. The rim is sampled every half degree and the
// best sample refined, so the length is exact to well under 0.01 mm.
struct BallPoint {
  Vec3 point = Vec3::Zero();
  double shortest_mm = 0;
};
BallPoint shortest_into_ball(const Pose& from, const Vec3& x, double tolerance, double r);

// The exact reach bound from a start pose to x, or to any point within `tolerance` of it: the
// shortest needle with radius at least r_min (shortest_needle) and the point it reaches, and the
// largest radius of curvature, at most r_min, with which a needle of max_length reaches there
// (0 when none does: x is behind the start or too far).
struct ReachBound {
  double shortest_mm = 0;
  Vec3 nearest = Vec3::Zero();  // the point of the ball the shortest needle reaches
  double radius_that_reaches_mm = 0;
  bool reachable(double max_length) const { return shortest_mm <= max_length; }
};
ReachBound reach_bound(const Pose& from, const Vec3& x, double r_min, double max_length, double tolerance = 0);

// The problem's given start pose, when its planner plans from one (planner.planner needle_only):
// settings.start_pose read in `frame` and checked against the lungs and obstacles (start_problem),
// an input error naming the file otherwise; none when the plans start from the trachea. Read
// before anything heavy is loaded, so that a bad pose is said at once.
std::optional<Pose> given_start_pose(const Settings& settings, Frame frame, const Mask& lungs, const Mask& obstacles);

// The needle-only planner over `env`, made with a needle start (NeedleStart).
std::unique_ptr<Planner> make_needle_only_planner(const Environment& env);

}  // namespace lungplan::planner
