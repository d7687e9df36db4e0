#include "planner/kinematics.hpp"

#include <algorithm>

namespace lungplan::planner {

std::optional<Arc> arc_through(const Vec3& p, const Vec3& d, const Vec3& x, double r_min) {
  const Vec3 v = x - p;
  const double along = v.dot(d);
  const Vec3 w = v - along * d;
  const double h = w.norm();
  Arc a;
  a.start = p;
  a.dir = d;
  if (h < 1e-9 * std::max(1.0, v.norm())) {
    if (along <= 0) return std::nullopt;
    a.length = along;
    a.normal = perpendicular(d);
    return a;
  }
  const double r = v.squaredNorm() / (2.0 * h);
  if (r < r_min) return std::nullopt;
  const double turn = 2.0 * std::atan2(h, along);  // turning angle of the arc
  if (turn > M_PI) return std::nullopt;
  a.normal = w / h;
  a.radius = r;
  a.length = r * turn;
  return a;
}

Arc reversed(const Arc& a) {
  Arc r = a;
  r.start = a.point(a.length);
  r.dir = -a.tangent(a.length);
  if (std::isfinite(a.radius)) r.normal = ((a.start + a.radius * a.normal) - r.start) / a.radius;
  return r;
}

std::optional<TurnThenStraight> turn_toward(const Vec3& p, const Vec3& d, const Vec3& x, double r) {
  const Vec3 v = x - p;
  const double a = v.dot(d);
  const Vec3 w = v - a * d;
  const double h = w.norm();
  TurnThenStraight out;
  out.arc.start = p;
  out.arc.dir = d;
  if (h < 1e-9) {
    if (a <= 0) return std::nullopt;
    out.arc.normal = perpendicular(d);
    out.arc.length = 0;
    out.straight = a;
    return out;
  }
  // In the plane of d and x: circle point (r sin q, r (1 - cos q)), tangent (cos q, sin q); the
  // tangent line meets x = (a, h) where a sin q + (r - h) cos q = r.
  const double rho = std::hypot(a, r - h);
  if (rho < r) return std::nullopt;  // x inside the turning circle
  const double phi = std::atan2(r - h, a);
  double q = std::asin(r / rho) - phi;
  while (q < 0) q += 2 * M_PI;
  if (q > M_PI) return std::nullopt;
  out.arc.normal = w / h;
  out.arc.radius = r;
  out.arc.length = r * q;
  out.straight = (x - out.arc.point(out.arc.length)).norm();
  return out;
}

bool in_funnel(const Vec3& p, const Vec3& d, const Vec3& x, double r_min, double slack) {
  const Vec3 v = x - p;
  const double along = v.dot(d);
  if (along < -slack) return false;
  const double perp = (v - along * d).norm();
  // The largest sideways offset an arc of radius r_min reaches after `along` forward.
  const double a = std::clamp(along + slack, 0.0, r_min);
  const double reach = r_min - std::sqrt(std::max(0.0, r_min * r_min - a * a));
  return perp - slack <= reach || along + slack >= r_min;
}

Vec3 perpendicular(const Vec3& d) {
  const Vec3 a = std::abs(d.x()) < 0.9 ? Vec3::UnitX() : Vec3::UnitY();
  return d.cross(a).normalized();
}

Vec3 tilted(const Vec3& axis, double cos_a, double sin_a, double phi) {
  const Vec3 e1 = perpendicular(axis), e2 = axis.cross(e1);
  return cos_a * axis + sin_a * (std::cos(phi) * e1 + std::sin(phi) * e2);
}

std::vector<Mat3> frames_along(const std::vector<Vec3>& dirs) {
  std::vector<Mat3> out;
  if (dirs.empty()) return out;
  Vec3 x = perpendicular(dirs.front());
  for (const auto& d0 : dirs) {
    const Vec3 z = d0.normalized();
    x = (x - x.dot(z) * z);
    if (x.norm() < 1e-6) x = perpendicular(z);
    x.normalize();
    Mat3 r;
    r.col(0) = x;
    r.col(1) = z.cross(x);
    r.col(2) = z;
    out.push_back(r);
  }
  return out;
}

}  // namespace lungplan::planner
