#pragma once
// The cylinder model and the sets B and P (Section IV-A of the paper). Per tree edge, a
// cylinder whose axis joins its start and end nodes and whose radius is the smallest, along
// the axis, of the largest circle perpendicular to the axis inside the airway (edge_radius, as
// the paper defines it). A curved branch's straight axis leaves the lumen, which would stop the
// bronchoscope in a curved trachea, so B and P use the branch's centreline simplified to
// straight pieces (Douglas-Peucker, within a fifth of the radius) and one cylinder per piece. B: depth-first
// from the root, each edge followed while its diameter is at least the bronchoscope's; a
// reachable cylinder keeps its start, its last reachable point, direction, length and radius
// r - d_bronch / 2 (where the bronchoscope's centre can be). P: each cylinder of B lengthened by
// the tube's maximum length and widened by l_tube sin(theta_tube). Spheres of each B cylinder's
// radius spaced r_voxel along its axis serve the planner's geometric constraints.
#include <filesystem>
#include <vector>

#include "core/json.hpp"
#include "core/robot.hpp"
#include "core/tree.hpp"
#include "core/volume.hpp"
#include "skeleton/settings.hpp"

namespace lungplan::skeleton {

// The version of the reach stage's algorithm, recorded in its manifest and part of its fingerprint:
// bump it in the commit that changes what the stage writes for the same input and settings, so
// that workspaces made before it go stale (tests/golden/check.py fails when the stage's golden
// digests change while it and every stage before it kept their versions).
inline constexpr int kReachAlgorithmVersion = 3;

inline constexpr const char* kReachFormat = "lungplan.reach/1";

struct Cylinder {
  int edge = -1;
  int piece = 0;                                  // index of the straight piece of the edge's axis
  Vec3 start = Vec3::Zero(), end = Vec3::Zero();  // axis from start to end
  Vec3 direction = Vec3::UnitZ();                 // unit, start -> the edge's end node
  double length = 0;
  double radius = 0;
};

struct Sphere {
  int cylinder = -1;
  Vec3 centre = Vec3::Zero();
  double radius = 0;
};

struct Reach {
  std::vector<Cylinder> b;                   // bronchoscope-reachable set B
  std::vector<Cylinder> p;                   // piercing region P, one per B cylinder (same index)
  std::vector<Sphere> spheres;               // along B's axes
  std::vector<double> edge_radius;           // cylinder radius of every tree edge (the paper's definition)
  std::vector<double> edge_reach;            // how far along each edge the bronchoscope gets (mm; 0 = not at all)
  std::vector<std::vector<Vec3>> edge_axes;  // corners of each edge's piecewise-straight axis
  double r_voxel = 0;                        // Eq. 1
  // The pieces of B's cylinders that the bronchoscope's bend keeps the tip out of (skeleton/scope.hpp),
  // each with why: the planner names them when a target is missed.
  std::vector<Cylinder> bend_excluded;
  std::vector<std::string> bend_excluded_why;
  json stats = json::object();

  json to_json(const RobotSettings& robot) const;
  static Reach from_json(const json& j, const std::string& source);
  static Reach read(const std::filesystem::path& path);
  // Index of the B cylinder of an edge, or -1.
  int cylinder_of_edge(int edge) const;
};

// A unit vector perpendicular to d.
Vec3 any_perpendicular(const Vec3& d);

// Largest radius of a circle around `centre`, perpendicular to `axis`, inside the mask.
double perpendicular_radius(const Mask& airways, const Vec3& centre, const Vec3& axis, int rays, double step);

Reach compute_reach(const Tree& tree, const Mask& airways, const RobotSettings& robot, const ReachSettings& settings);

// Distance from a point to a cylinder's axis segment, and the axial parameter t in [0, length].
double distance_to_axis(const Cylinder& c, const Vec3& p, double* t = nullptr);
bool inside(const Cylinder& c, const Vec3& p, double tolerance = 0);

// The bronchoscope's path from the trachea to `tip`, a point of B cylinder `cylinder`: the
// axes of the edges from the root down to that cylinder's edge, then along it to the tip.
// Positions at most max_step apart.
std::vector<Vec3> bronchoscope_path(const Tree& tree, const Reach& reach, int cylinder, const Vec3& tip,
                                    double max_step);

// The self-check of the tree against the lungs it should serve: its centreline inside each lung
// (regions named R... or L..., "right lung", "left lung") at least 10 mm, and inside the lungs in
// all at least 30 mm per litre of lung (real trees give about 300: a tree cut off at a band of
// lost slices, or rooted in a stub, gives a few). `checks` gets the lengths; the problem, or empty.
std::string check_tree_serves_lungs(const Tree& tree, const Mask& lungs, const json& region_names, json& checks);

}  // namespace lungplan::skeleton
