#include "skeleton/scope.hpp"

#include <algorithm>
#include <cmath>
#include <sstream>

#include "core/edt.hpp"
#include "core/filters.hpp"
#include "core/parallel.hpp"

namespace lungplan::skeleton {

namespace {

constexpr double kStepMm = 1.0;         // spacing of the smoothed path's points
constexpr double kBendMargin = 1.02;    // the smoother aims this much above the minimum radius
constexpr double kRoomMarginMm = 0.05;  // and this much above the room the verifier asks for
constexpr int kMaxIterations = 3000;
constexpr int kResampleEvery = 25;
constexpr int kStallIterations = 400;  // give up when the sharpest bend has not eased for this long
// Points of the smoothed centreline's straight tip stretch after the last free point.
constexpr std::size_t kTail = std::size_t(kTipStraightMm / kStepMm + 0.5);

std::vector<double> arc_lengths(const std::vector<Vec3>& path) {
  std::vector<double> s(path.size(), 0.0);
  for (std::size_t i = 1; i < path.size(); ++i) s[i] = s[i - 1] + (path[i] - path[i - 1]).norm();
  return s;
}

// The point at arc length t of a path (s its arc lengths); beyond its end, straight on along `axis`.
Vec3 point_at(const std::vector<Vec3>& path, const std::vector<double>& s, double t, const Vec3& axis) {
  if (t >= s.back()) return path.back() + (t - s.back()) * axis;
  if (t <= 0) return path.front();
  const auto it = std::upper_bound(s.begin(), s.end(), t);
  const std::size_t i = std::size_t(it - s.begin());
  const double len = s[i] - s[i - 1];
  const double f = len > 1e-12 ? (t - s[i - 1]) / len : 0.0;
  return path[i - 1] + f * (path[i] - path[i - 1]);
}

double circumradius(const Vec3& a, const Vec3& b, const Vec3& c) {
  const double twice_area = (b - a).cross(c - a).norm();
  if (twice_area < 1e-12) return std::numeric_limits<double>::infinity();
  return (b - a).norm() * (c - b).norm() * (c - a).norm() / (2.0 * twice_area);
}

// Points at most `step` apart along a polyline, its ends kept exactly.
std::vector<Vec3> resample(const std::vector<Vec3>& line, double step) {
  std::vector<Vec3> out;
  if (line.empty()) return out;
  const auto s = arc_lengths(line);
  const int n = std::max(1, int(std::ceil(s.back() / step - 1e-9)));
  out.reserve(std::size_t(n) + 1);
  for (int q = 0; q < n; ++q) out.push_back(point_at(line, s, s.back() * q / n, Vec3::Zero()));
  out.push_back(line.back());
  return out;
}

std::string where(const Vec3& p) {
  std::ostringstream o;
  o.precision(1);
  o << std::fixed << "(" << p.x() << ", " << p.y() << ", " << p.z() << ")";
  return o.str();
}

std::string mm(double x) {
  std::ostringstream o;
  o.precision(1);
  o << std::fixed << x;
  return o.str();
}

// The smoothing, on points [0, n) of which the first and the last `tail` + 1 stay where they are.
class Smoother {
 public:
  Smoother(std::vector<Vec3> pts, const Vec3& axis, const LumenField& lumen, double bend, double room)
      : p_(std::move(pts)), axis_(axis), lumen_(lumen), bend_(bend), room_(room) {}

  // Returns whether every bend and every point's room were met.
  bool run() {
    double best = 0;
    int since = 0;
    for (int it = 0; it < kMaxIterations; ++it) {
      if (it > 0 && it % kResampleEvery == 0) resample_free();
      const auto radii = bend_radii(p_, axis_);
      std::vector<char> band(p_.size(), 0);
      bool bad = false;
      double sharpest = std::numeric_limits<double>::infinity();
      for (std::size_t i = 0; i < p_.size(); ++i) {
        sharpest = std::min(sharpest, radii[i]);
        if (radii[i] >= bend_) continue;
        bad = true;
        for (std::size_t j = i > 4 ? i - 4 : 0; j <= std::min(p_.size() - 1, i + 4); ++j) band[j] = 1;
      }
      const bool cramped = push_from_wall();
      if (!bad && !cramped) return true;
      if (sharpest > best + 1e-3) best = sharpest, since = 0;
      if (++since > kStallIterations) return false;
      smooth(band);
    }
    return false;
  }
  std::vector<Vec3>& points() { return p_; }

 private:
  std::vector<Vec3> p_;
  const Vec3 axis_;
  const LumenField& lumen_;
  const double bend_, room_;

  std::size_t last_free() const { return p_.size() - 1 - kTail; }
  // Laplacian steps on the free points of the band: each halfway to its neighbours' midpoint.
  void smooth(const std::vector<char>& band) {
    const std::vector<Vec3> old = p_;
    for (std::size_t i = 1; i < last_free(); ++i)
      if (band[i]) p_[i] = old[i] + 0.5 * (0.5 * (old[i - 1] + old[i + 1]) - old[i]);
  }
  // Free points with too little room move up the field's gradient (at most 0.25 mm a step).
  bool push_from_wall() {
    bool cramped = false;
    for (std::size_t i = 1; i < last_free(); ++i) {
      const double c = lumen_.clearance(p_[i]);
      if (c >= room_) continue;
      cramped = true;
      const Vec3 g = lumen_.gradient(p_[i]);
      if (g.norm() > 1e-6) p_[i] += std::min(0.25, room_ - c + 0.01) * g.normalized();
    }
    return cramped;
  }
  // The free part evenly spaced again, the tip's straight stretch kept.
  void resample_free() {
    const std::vector<Vec3> head(p_.begin(), p_.begin() + std::ptrdiff_t(last_free()) + 1);
    std::vector<Vec3> out = resample(head, kStepMm);
    out.insert(out.end(), p_.begin() + std::ptrdiff_t(last_free()) + 1, p_.end());
    p_ = std::move(out);
  }
};

// A path driven backward from the tip along the centreline (root to tip, evenly spaced), turning
// at most kStepMm / (kBendMargin * min_radius) per step toward the centreline's point `lookahead`
// mm further on: by construction no bend is sharper than the limit, and the tip's pose is exact.
// It ends where it has passed the centreline's first point (the trachea's end). Root to tip.
std::vector<Vec3> pursue(const std::vector<Vec3>& line, const Vec3& axis, double min_radius, double lookahead) {
  std::vector<Vec3> back(line.rbegin(), line.rend());
  const auto s = arc_lengths(back);
  const double total = s.back();
  const Vec3 beyond = back.size() > 1 ? Vec3((back.back() - back[back.size() - 2]).normalized()) : -axis;
  const double max_turn = kStepMm / (kBendMargin * min_radius);
  std::vector<Vec3> out{back.front()};
  Vec3 heading = -axis;
  double u = 0;  // how far along the reversed centreline the path has come
  for (int step = 0; step < int(3 * total / kStepMm) + 10; ++step) {
    const Vec3& x = out.back();
    // The nearest centreline point a little ahead of the last one.
    double best = INFINITY, at = u;
    for (double t = u; t <= std::min(total, u + 3 * kStepMm); t += 0.25 * kStepMm) {
      const double d = (point_at(back, s, t, beyond) - x).squaredNorm();
      if (d < best) best = d, at = t;
    }
    u = at;
    // Done at the trachea's end: there, or past it.
    if (u >= total - 1e-9 || (x - back.back()).norm() < kStepMm) break;
    const Vec3 goal = point_at(back, s, u + lookahead, beyond);
    Vec3 want = goal - x;
    if (want.norm() < 1e-9) break;
    want.normalize();
    const double angle = std::acos(std::clamp(heading.dot(want), -1.0, 1.0));
    if (angle <= max_turn) {
      heading = want;
    } else {
      Vec3 side = want - heading.dot(want) * heading;
      if (side.norm() < 1e-9) side = any_perpendicular(heading);
      side.normalize();
      heading = (std::cos(max_turn) * heading + std::sin(max_turn) * side).normalized();
    }
    out.push_back(x + kStepMm * heading);
  }
  std::reverse(out.begin(), out.end());
  return out;
}

// The room the smoother keeps: the scope's radius less what the verifier allows, and a margin.
double scope_room(const LumenField& lumen, const RobotSettings& robot) {
  return 0.5 * robot.bronchoscope_diameter_mm - lumen.tolerance() + kRoomMarginMm;
}

}  // namespace

double scope_wall_tolerance(const Grid& g) { return 0.5 * g.spacing.maxCoeff(); }

LumenField LumenField::build(const Mask& airways) {
  LumenField f;
  const Box box = bounding_box(airways).grown(2, airways.grid);
  if (box.empty()) return f;
  f.field_ = distance_transform(crop(airways, box), Feature::zero);
  f.field_.grid = crop_grid(airways.grid, box);
  f.half_spacing_ = 0.5 * airways.grid.spacing.minCoeff();
  f.to_index_ = f.field_.grid.index_to_world_matrix().inverse();
  f.tolerance_ = scope_wall_tolerance(airways.grid);
  return f;
}

double LumenField::interpolate(const Vec3& x) const {
  return field_.interpolate(x, [](float d) { return std::isfinite(d) ? double(d) : 1e3; });
}

double LumenField::clearance(const Vec3& p) const {
  if (field_.empty()) return 0;
  const Vec3 x = to_index_ * (p - field_.grid.origin);
  for (int a = 0; a < 3; ++a)
    if (x[a] < -0.5 || x[a] > double(field_.grid.size[std::size_t(a)]) - 0.5) return 0;
  return interpolate(x) - half_spacing_;
}

Vec3 LumenField::gradient(const Vec3& p) const {
  const double e = half_spacing_ > 0 ? half_spacing_ : 0.5;
  Vec3 g;
  for (int a = 0; a < 3; ++a) {
    const Vec3 d = e * Vec3::Unit(a);
    g[a] = (clearance(p + d) - clearance(p - d)) / (2 * e);
  }
  return g;
}

std::vector<double> bend_radii(const std::vector<Vec3>& path, const Vec3& tip_axis) {
  std::vector<double> out(path.size(), std::numeric_limits<double>::infinity());
  if (path.size() < 2) return out;
  const auto s = arc_lengths(path);
  const Vec3 axis = tip_axis.norm() > 1e-12 ? Vec3(tip_axis.normalized()) : Vec3::Zero();
  for (std::size_t i = 0; i < path.size(); ++i) {
    if (s[i] < kBendHalfWindowMm) continue;
    const Vec3 a = point_at(path, s, s[i] - kBendHalfWindowMm, axis);
    const Vec3 c = point_at(path, s, s[i] + kBendHalfWindowMm, axis);
    out[i] = circumradius(a, path[i], c);
  }
  return out;
}

namespace {

// The last kTipStraightMm of a path (points kStepMm apart) along the scope's axis, with room for at
// least one free point before it.
std::vector<Vec3> with_straight_tip(std::vector<Vec3> pts, const Vec3& axis) {
  const Vec3 tip = pts.back();
  while (pts.size() < kTail + 3) pts.insert(pts.end() - 1, 0.5 * (pts[pts.size() - 2] + pts.back()));
  for (std::size_t k = 1; k <= kTail; ++k) pts[pts.size() - 1 - k] = tip - double(k) * kStepMm * axis;
  return pts;
}

ScopePath measured(std::vector<Vec3> points, bool smoothed, const Vec3& axis, const LumenField& lumen,
                   const RobotSettings& robot) {
  ScopePath out;
  out.points = std::move(points);
  const auto radii = bend_radii(out.points, axis);
  double tightest = std::numeric_limits<double>::infinity();
  Vec3 cramped = out.points.front();
  for (std::size_t i = 0; i < out.points.size(); ++i) {
    if (radii[i] < out.min_bend_radius_mm) out.min_bend_radius_mm = radii[i], out.worst = out.points[i];
    const double c = lumen.clearance(out.points[i]);
    if (c < tightest) tightest = c, cramped = out.points[i];
  }
  out.min_clearance_mm = tightest;
  // The smoother aims above the limits; what counts is the limits themselves.
  const double room = scope_room(lumen, robot);
  out.ok = smoothed || (out.min_bend_radius_mm >= robot.bronchoscope_min_radius_mm && tightest >= room - kRoomMarginMm);
  if (out.ok) return out;
  const double radius = 0.5 * robot.bronchoscope_diameter_mm;
  if (out.min_bend_radius_mm < robot.bronchoscope_min_radius_mm) {
    out.problem = "the bronchoscope cannot bend into it: its path bends with a radius of " +
                  mm(out.min_bend_radius_mm) + " mm at " + where(out.worst) + " LPS, under the minimum " +
                  mm(robot.bronchoscope_min_radius_mm) + " mm (robot.bronchoscope_min_radius_mm)";
  } else {
    out.worst = cramped;
    out.problem = "the bronchoscope's smoothed path leaves " + mm(tightest) + " mm of room to the airway wall at " +
                  where(cramped) + " LPS, under its radius " + mm(radius) + " mm";
  }
  return out;
}

}  // namespace

ScopePath smooth_scope_path(const std::vector<Vec3>& centreline, const Vec3& tip_axis, const LumenField& lumen,
                            const RobotSettings& robot) {
  const Vec3 axis = tip_axis.normalized();
  const std::vector<Vec3> line = resample(centreline, kStepMm);
  const double r_min = robot.bronchoscope_min_radius_mm;
  const double room = scope_room(lumen, robot);
  // First paths driven back from the tip with a bounded turn (looking ahead 1, 0.6 and 1.5 times
  // the minimum radius): they keep the bend by construction and arrive along the tip's axis; the
  // first with room everywhere. Then the centreline smoothed, then each driven path smoothed where
  // it lacks room. The first that meets both limits, or the one with the gentlest bend.
  const double lookaheads[] = {1.0, 0.6, 1.5};
  std::vector<std::vector<Vec3>> driven;
  for (const double l : lookaheads) {
    driven.push_back(pursue(line, axis, r_min, l * r_min));
    ScopePath path = measured(driven.back(), false, axis, lumen, robot);
    if (path.ok) return path;
  }
  ScopePath best;
  best.min_bend_radius_mm = -1;
  driven.insert(driven.begin(), line);
  for (auto& start : driven) {
    Smoother smoother(with_straight_tip(std::move(start), axis), axis, lumen, kBendMargin * r_min, room);
    const bool ok = smoother.run();
    ScopePath path = measured(std::move(smoother.points()), ok, axis, lumen, robot);
    if (path.ok) return path;
    if (path.min_bend_radius_mm > best.min_bend_radius_mm) best = std::move(path);
  }
  return best;
}

namespace {

// Where along each of B's cylinders the tip may stop: from `entry` (-1: nowhere) to `length`,
// and why not when nowhere.
struct Stops {
  std::vector<double> entry, length;
  std::vector<std::string> why;
};

Stops find_stops(const Reach& r, const Tree& tree, const LumenField& lumen, const RobotSettings& robot) {
  const std::size_t n = r.b.size();
  Stops s{std::vector<double>(n, -1.0), std::vector<double>(n), std::vector<std::string>(n)};
  const auto reachable = [&](std::size_t i, double t) {
    const Cylinder& c = r.b[i];
    const auto path = bronchoscope_path(tree, r, int(i), c.start + t * c.direction, kStepMm);
    return smooth_scope_path(path, c.direction, lumen, robot);
  };
  // The far end of each cylinder pulled back to where the scope has room (a cylinder's radius is
  // measured across its axis, so at its end a narrowing ahead may leave less).
  const double room = scope_room(lumen, robot);
  for (std::size_t i = 0; i < n; ++i) {
    const Cylinder& c = r.b[i];
    double t = c.length;
    while (t > 0 && lumen.clearance(c.start + t * c.direction) < room) t = std::max(0.0, t - 0.25);
    s.length[i] = lumen.clearance(c.start + t * c.direction) < room ? -1.0 : t;
  }
  parallel_for(0, std::int64_t(n), [&](std::int64_t b0, std::int64_t b1) {
    for (auto i = std::size_t(b0); i < std::size_t(b1); ++i) {
      const double len = s.length[i];
      if (len < 0) {
        s.why[i] = "the scope has no room anywhere along it";
        continue;
      }
      if (const ScopePath end = reachable(i, len); !end.ok) {
        s.why[i] = end.problem;
        continue;
      }
      double lo = 0, hi = len;  // the tip reaches at hi
      if (reachable(i, 0).ok) hi = 0;
      while (hi - lo > kStepMm) {
        const double mid = 0.5 * (lo + hi);
        (reachable(i, mid).ok ? hi : lo) = mid;
      }
      s.entry[i] = hi;
    }
  });
  return s;
}

// A piece [t0, t1] of a cylinder set aside, with why.
void exclude(Reach& r, const Cylinder& c, double t0, double t1, const std::string& problem) {
  if (t1 - t0 < 1e-6) return;
  Cylinder piece = c;
  piece.start = c.start + t0 * c.direction;
  piece.length = t1 - t0;
  piece.end = piece.start + piece.length * c.direction;
  r.bend_excluded.push_back(piece);
  r.bend_excluded_why.push_back(problem);
}

}  // namespace

json limit_by_bend(Reach& r, const Tree& tree, const LumenField& lumen, const RobotSettings& robot,
                   double sphere_spacing) {
  const Stops stops = find_stops(r, tree, lumen, robot);
  std::vector<Cylinder> b, p;
  std::vector<Sphere> spheres;
  json lost = json::array();
  double trimmed = 0;
  r.bend_excluded.clear(), r.bend_excluded_why.clear();
  for (std::size_t i = 0; i < r.b.size(); ++i) {
    const double entry = stops.entry[i], length = stops.length[i];
    if (entry < 0) {
      lost.push_back({{"edge", r.b[i].edge}, {"piece", r.b[i].piece}, {"problem", stops.why[i]}});
      exclude(r, r.b[i], 0, r.b[i].length, stops.why[i]);
      continue;
    }
    exclude(r, r.b[i], 0, entry,
            "the bronchoscope's tip cannot stop here with its axis along the cylinder: the path to it bends "
            "more sharply than robot.bronchoscope_min_radius_mm " +
                mm(robot.bronchoscope_min_radius_mm) + " mm allows");
    exclude(r, r.b[i], length, r.b[i].length,
            "the scope has too little room to the airway wall here (a narrowing ahead of the cylinder's end)");
    Cylinder c = r.b[i], pc = r.p[i];
    trimmed += entry + (c.length - length);
    c.start += entry * c.direction;
    c.length = length - entry;
    c.end = c.start + c.length * c.direction;
    pc.start = c.start;
    pc.length = c.length + (r.p[i].length - r.b[i].length);
    pc.end = pc.start + pc.length * pc.direction;
    b.push_back(c);
    p.push_back(pc);
    for (double t = 0; t <= c.length + 1e-9; t += sphere_spacing)
      spheres.push_back({int(b.size()) - 1, c.start + t * c.direction, c.radius});
  }
  r.b = std::move(b);
  r.p = std::move(p);
  r.spheres = std::move(spheres);
  return {{"min_radius_mm", robot.bronchoscope_min_radius_mm},
          {"cylinders_dropped", lost.size()},
          {"trimmed_mm", trimmed},
          {"dropped", lost}};
}

}  // namespace lungplan::skeleton
