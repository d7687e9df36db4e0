#pragma once
// The bronchoscope as a scope can be driven: a path from the trachea to the tip whose bends are
// never sharper than the scope's minimum bending radius (robot.bronchoscope_min_radius_mm) and
// whose every point leaves the scope's radius of room to the airway wall, arriving at the tip
// along the scope's axis (the tube leaves the scope there). The airway tree's centreline is what
// the path follows: driven back from the tip with a bounded turn, or smoothed where it bends too
// sharply; either cuts corners at bifurcations where the lumen leaves room.
//
// The bend at a point is the radius of the circle through the path's points `kBendHalfWindowMm`
// before and after it (a 4 mm window); beyond the tip the path continues straight along the
// scope's axis, so that a path arriving askew at its tip counts as a bend there.
#include <limits>
#include <string>
#include <vector>

#include "core/json.hpp"
#include "core/robot.hpp"
#include "core/volume.hpp"
#include "skeleton/reach.hpp"

namespace lungplan::skeleton {

inline constexpr double kBendHalfWindowMm = 2.0;
// The length of the smoothed centreline's last straight stretch, along the scope's axis.
inline constexpr double kTipStraightMm = 2.0;
// How much closer than the scope's radius to the wall (mm) a pose may lie: the wall is known to
// the voxel, and B's cylinders (radius from a ray search in each plane across the axis) allow the
// same.
double scope_wall_tolerance(const Grid& g);

// The distance from every voxel centre of a box round the airway lumen to the nearest voxel
// centre outside it (mm); the box is the lumen's bounding box grown by two voxels (within the
// volume: the lumen is open where it meets the volume's edge, as the trachea does).
class LumenField {
 public:
  LumenField() = default;
  static LumenField build(const Mask& airways);
  // Room from p to the wall: the field, interpolated, less half the smallest voxel spacing (the
  // wall lies between a lumen voxel's centre and the next voxel's); 0 outside the box.
  double clearance(const Vec3& p) const;
  Vec3 gradient(const Vec3& p) const;
  bool empty() const { return field_.empty(); }
  // scope_wall_tolerance of the airways' grid.
  double tolerance() const { return tolerance_; }

 private:
  FloatVolume field_;
  Mat3 to_index_ = Mat3::Identity();
  double half_spacing_ = 0, tolerance_ = 0;
  double interpolate(const Vec3& index) const;
};

// The bend radius at every point of a path (mm; infinite where it runs straight and at points
// closer than the half window to its start), with the scope's axis at the tip.
std::vector<double> bend_radii(const std::vector<Vec3>& path, const Vec3& tip_axis);

struct ScopePath {
  std::vector<Vec3> points;  // from the trachea to the tip, at most 1 mm apart
  bool ok = false;
  double min_bend_radius_mm = std::numeric_limits<double>::infinity();
  double min_clearance_mm = std::numeric_limits<double>::infinity();
  Vec3 worst = Vec3::Zero();  // where the sharpest bend (or, when only the room fails, the tightest spot) is
  std::string problem;        // what is wrong when !ok
};

// The smooth path along a centreline (root to tip, any spacing) ending at its last point along
// `tip_axis`. ok when every bend is at least limits' minimum radius and every point has the
// scope's radius of room.
ScopePath smooth_scope_path(const std::vector<Vec3>& centreline, const Vec3& tip_axis, const LumenField& lumen,
                            const RobotSettings& robot);

// B as the bend allows (the reach stage's last step): each cylinder of B starts where the tip can
// first stop with its axis along it (found to 1 mm by bisection, the smoothed path tested at each
// try) and is dropped, with its piece of P, where even its end cannot be reached so. The spheres
// follow, `sphere_spacing` apart. Returns the account for reach.json's stats.
json limit_by_bend(Reach& reach, const Tree& tree, const LumenField& lumen, const RobotSettings& robot,
                   double sphere_spacing);

}  // namespace lungplan::skeleton
