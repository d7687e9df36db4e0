#pragma once
// Needle kinematics: constant-curvature arcs of at least the minimum radius (a bevel-tip needle
// under duty-cycled rotation), steering from a pose to a point, and the reachable funnel.
#include <cmath>
#include <optional>
#include <vector>

#include "core/grid.hpp"

namespace lungplan::planner {

struct Pose {
  Vec3 p = Vec3::Zero();
  Vec3 t = Vec3::UnitZ();  // unit direction of insertion
};

// A circular arc (or a straight segment when radius is infinite) from `start` with unit tangent
// `dir`, bending toward the unit normal `normal`.
struct Arc {
  Vec3 start = Vec3::Zero(), dir = Vec3::UnitZ(), normal = Vec3::UnitX();
  double radius = INFINITY;
  double length = 0;
  Vec3 point(double s) const {
    if (!std::isfinite(radius)) return start + s * dir;
    const double a = s / radius;
    return start + radius * std::sin(a) * dir + radius * (1.0 - std::cos(a)) * normal;
  }
  Vec3 tangent(double s) const {
    if (!std::isfinite(radius)) return dir;
    const double a = s / radius;
    return std::cos(a) * dir + std::sin(a) * normal;
  }
};

// The arc leaving `p` along `d` that passes through `x`, if its radius is at least r_min and it
// turns by at most a half circle.
std::optional<Arc> arc_through(const Vec3& p, const Vec3& d, const Vec3& x, double r_min);

// The same arc run the other way: from its end, with the reversed tangent, to its start.
Arc reversed(const Arc& a);

// A turn then a straight line: the arc of radius r leaving p along d, up to the point where its
// tangent passes through x (a planar curve-straight path, as Dubins paths are made). Returns the
// arc (its length the turn) and the straight length, or nothing when x lies inside the circle.
struct TurnThenStraight {
  Arc arc;
  double straight = 0;
};
std::optional<TurnThenStraight> turn_toward(const Vec3& p, const Vec3& d, const Vec3& x, double r);

// The length of the shortest path from pose `from` to x with curvature at most 1/r (a free final
// direction): planar, in the plane of the tangent and x, and either a turn then straight (x outside
// the turning circle) or a turn away and a turn back of radius r ending at x (inside it), as Bui,
// Soueres, Boissonnat and Laumond (1994) showed for Dubins paths to a point. INFINITY when the
// turn would exceed half a circle (x behind).
double shortest_needle(const Pose& from, const Vec3& x, double r);

// Needles from a pose to x with a free final direction, each a list of pieces joined tangentially
// (radius at least r_min, in all at most max_length and at least 1 mm long).
// One piece: the arc through x, and the turn of radius r_min then straight.
std::vector<std::vector<Arc>> one_piece_needles(const Pose& from, const Vec3& x, double r_min, double max_length);
// Two arcs, for x inside the turning circle (reached only by turning away and back) or a way round
// an obstacle: a first turn of radius r_min, in `planes` planes round the tangent (from straight
// away from x to straight toward it), by the least angle in 2 degree steps after which a one-piece
// needle reaches x, and by `larger` more angles 6 degrees apart; then that one-piece needle.
std::vector<std::vector<Arc>> two_arc_needles(const Pose& from, const Vec3& x, double r_min, double max_length,
                                              int planes = 8, int larger = 2);

// Whether x can be reached from pose (p, d) by such an arc: the funnel of the needle's
// workspace. `slack` widens it by a ball of that radius around x.
bool in_funnel(const Vec3& p, const Vec3& d, const Vec3& x, double r_min, double slack = 0);

// Arc lengths at which a plan samples an arc into poses: at most 0.25 mm apart, from the first
// step past 0 to the arc's end.
std::vector<double> pose_samples(double length);
// Appends an arc's poses at pose_samples (and its start pose when `out` is empty).
void append_arc(std::vector<Pose>& out, const Arc& a);

// Unit vector perpendicular to d.
Vec3 perpendicular(const Vec3& d);

// The unit vector axis tilted by the angle whose cosine and sine are given, toward the azimuth
// phi (radians) measured round the axis from perpendicular(axis).
Vec3 tilted(const Vec3& axis, double cos_a, double sin_a, double phi);

// Frames along a path: z = direction, x transported along the path (no twist).
std::vector<Mat3> frames_along(const std::vector<Vec3>& directions);

}  // namespace lungplan::planner
