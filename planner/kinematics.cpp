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

double shortest_needle(const Pose& from, const Vec3& x, double r) {
  if (const auto tts = turn_toward(from.p, from.t, x, r)) return tts->arc.length + tts->straight;
  const Vec3 v = x - from.p;
  const double a = v.dot(from.t), h = (v - a * from.t).norm();
  if (h < 1e-9 || a * a + (h - r) * (h - r) >= r * r) return INFINITY;  // behind, not inside
  // In the plane (a along the tangent, h toward x): after turning away by q the returning circle's
  // centre is (2r sin q, r (2 cos q - 1)); x lies on it where a sin q + (h + r) cos q = K.
  const double rho = std::hypot(a, h + r), phi = std::atan2(a, h + r), k = (rho * rho + 3 * r * r) / (4 * r);
  const double q = phi + std::acos(std::clamp(k / rho, -1.0, 1.0));
  const double cx = 2 * r * std::sin(q), cy = r * (2 * std::cos(q) - 1);
  const double jx = r * std::sin(q), jy = -r * (1 - std::cos(q));        // the joint of the two arcs
  double g = std::atan2(h - cy, a - cx) - std::atan2(jy - cy, jx - cx);  // counter-clockwise round the centre
  while (g < 0) g += 2 * M_PI;
  return r * (q + g);
}

std::vector<std::vector<Arc>> one_piece_needles(const Pose& from, const Vec3& x, double r_min, double max_length) {
  std::vector<std::vector<Arc>> out;
  const auto tts = turn_toward(from.p, from.t, x, r_min);
  if (!tts || tts->arc.length + tts->straight > max_length) return out;
  if (const auto one = arc_through(from.p, from.t, x, r_min); one && one->length <= max_length && one->length >= 1.0)
    out.push_back({*one});
  if (tts->arc.length + tts->straight >= 1.0) {
    Arc straight;
    straight.start = tts->arc.point(tts->arc.length);
    straight.dir = tts->arc.tangent(tts->arc.length);
    straight.length = tts->straight;
    if (tts->arc.length > 1e-9)
      out.push_back({tts->arc, straight});
    else
      out.push_back({straight});
  }
  return out;
}

std::vector<std::vector<Arc>> two_arc_needles(const Pose& from, const Vec3& x, double r_min, double max_length,
                                              int planes, int larger) {
  constexpr double kLeast = 2.0 * M_PI / 180.0, kLarger = 6.0 * M_PI / 180.0;
  std::vector<std::vector<Arc>> out;
  const Vec3 v = x - from.p, w = v - v.dot(from.t) * from.t;
  const Vec3 away = w.norm() > 1e-9 ? Vec3(-w.normalized()) : perpendicular(from.t), side = from.t.cross(away);
  planes = std::max(1, planes);
  for (int k = 0; k < planes; ++k) {
    // 0, -a, a, -2a, 2a, ... round the tangent, a = 360 / planes.
    const int step = (k + 1) / 2;  // 0, 1, 1, 2, 2, ...
    const double psi = 2.0 * M_PI / planes * step * (k % 2 ? -1 : 1);
    Arc first;
    first.start = from.p;
    first.dir = from.t;
    first.normal = std::cos(psi) * away + std::sin(psi) * side;
    first.radius = r_min;
    int found = 0;
    for (double turn = kLeast; r_min * turn < max_length && found <= larger; turn += found ? kLarger : kLeast) {
      first.length = r_min * turn;
      auto rest = one_piece_needles({first.point(first.length), first.tangent(first.length)}, x, r_min,
                                    max_length - first.length);
      if (rest.empty()) continue;
      ++found;
      for (auto& pieces : rest) {
        pieces.insert(pieces.begin(), first);
        out.push_back(std::move(pieces));
      }
    }
  }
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

void append_arc(std::vector<Pose>& out, const Arc& a) {
  if (out.empty()) out.push_back({a.start, a.dir});
  for (const double s : pose_samples(a.length)) out.push_back({a.point(s), a.tangent(s)});
}

std::vector<double> pose_samples(double length) {
  const int steps = std::max(1, int(std::ceil(length / 0.25)));
  std::vector<double> out(static_cast<std::size_t>(steps));
  for (int k = 1; k <= steps; ++k) out[std::size_t(k - 1)] = length * k / steps;
  return out;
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
