#include "skeleton/reach.hpp"

#include <algorithm>
#include <cmath>

#include "core/edt.hpp"
#include "core/error.hpp"
#include "core/progress.hpp"
#include "skeleton/scope.hpp"

namespace lungplan::skeleton {

namespace {

// The trachea's top, where the bronchoscope comes in from above (compute_reach).
constexpr double kEntryMm = 10.0;

json cyl_json(const Cylinder& c) {
  return {{"edge", c.edge},
          {"piece", c.piece},
          {"start", lungplan::to_json(c.start)},
          {"end", lungplan::to_json(c.end)},
          {"direction", lungplan::to_json(c.direction)},
          {"length_mm", c.length},
          {"radius_mm", c.radius}};
}

Cylinder cyl_from(const json& j, const std::string& src) {
  Cylinder c;
  c.edge = j.at("edge").get<int>();
  c.piece = j.value("piece", 0);
  c.start = vec3_from_json(j.at("start"), src);
  c.end = vec3_from_json(j.at("end"), src);
  c.direction = vec3_from_json(j.at("direction"), src).normalized();
  c.length = j.at("length_mm").get<double>();
  c.radius = j.at("radius_mm").get<double>();
  return c;
}

}  // namespace

json Reach::to_json(const RobotSettings& robot) const {
  json jb = json::array(), jp = json::array(), js = json::array();
  for (const auto& c : b) jb.push_back(cyl_json(c));
  for (const auto& c : p) jp.push_back(cyl_json(c));
  for (const auto& s : spheres)
    js.push_back({{"cylinder", s.cylinder}, {"centre", lungplan::to_json(s.centre)}, {"radius_mm", s.radius}});
  return {{"format", kReachFormat},
          {"coordinate_system", "LPS"},
          {"robot",
           {{"bronchoscope_diameter_mm", robot.bronchoscope_diameter_mm},
            {"bronchoscope_min_radius_mm", robot.bronchoscope_min_radius_mm},
            {"tube_diameter_mm", robot.tube_diameter_mm},
            {"tube_max_length_mm", robot.tube_max_length_mm},
            {"tube_max_angle_deg", robot.tube_max_angle_deg},
            {"needle_diameter_mm", robot.needle_diameter_mm}}},
          {"r_voxel_mm", r_voxel},
          {"B", jb},
          {"P", jp},
          {"spheres", js},
          {"edge_radius_mm", edge_radius},
          {"edge_reach_mm", edge_reach},
          {"edge_axes",
           [&] {
             json axes = json::array();
             for (const auto& a : edge_axes) {
               json pts = json::array();
               for (const auto& q : a) pts.push_back(lungplan::to_json(q));
               axes.push_back(pts);
             }
             return axes;
           }()},
          {"bend_excluded",
           [&] {
             json out = json::array();
             for (std::size_t i = 0; i < bend_excluded.size(); ++i) {
               json c = cyl_json(bend_excluded[i]);
               c["problem"] = bend_excluded_why[i];
               out.push_back(c);
             }
             return out;
           }()},
          {"stats", stats}};
}

Reach Reach::from_json(const json& j, const std::string& src) {
  if (j.value("format", "") != kReachFormat)
    throw_input("'" + src + "' is not a " + std::string(kReachFormat) + " file");
  Reach r;
  try {
    r.r_voxel = j.at("r_voxel_mm").get<double>();
    for (const auto& c : j.at("B")) r.b.push_back(cyl_from(c, src));
    for (const auto& c : j.at("P")) r.p.push_back(cyl_from(c, src));
    for (const auto& s : j.at("spheres"))
      r.spheres.push_back(
          {s.at("cylinder").get<int>(), vec3_from_json(s.at("centre"), src), s.at("radius_mm").get<double>()});
    r.edge_radius = j.at("edge_radius_mm").get<std::vector<double>>();
    r.edge_reach = j.at("edge_reach_mm").get<std::vector<double>>();
    for (const auto& a : j.at("edge_axes")) {
      std::vector<Vec3> pts;
      for (const auto& q : a) pts.push_back(vec3_from_json(q, src));
      r.edge_axes.push_back(pts);
    }
    for (const auto& c : j.value("bend_excluded", json::array())) {
      r.bend_excluded.push_back(cyl_from(c, src));
      r.bend_excluded_why.push_back(c.value("problem", ""));
    }
    r.stats = j.value("stats", json::object());
  } catch (const json::exception& e) {
    throw_input("'" + src + "' is not a valid reach file: " + e.what());
  }
  return r;
}

Reach Reach::read(const std::filesystem::path& path) { return from_json(read_json_file(path), path.string()); }

int Reach::cylinder_of_edge(int edge) const {
  for (std::size_t i = 0; i < b.size(); ++i)
    if (b[i].edge == edge) return int(i);
  return -1;
}

Vec3 any_perpendicular(const Vec3& d) {
  const Vec3 a = std::abs(d.x()) < 0.9 ? Vec3::UnitX() : Vec3::UnitY();
  return d.cross(a).normalized();
}

double perpendicular_radius(const Mask& m, const Vec3& centre, const Vec3& axis, int rays, double step) {
  if (!m.at_world(centre, 0)) return 0;
  const Vec3 u = any_perpendicular(axis), v = axis.normalized().cross(u);
  double best = 1e9;
  for (int r = 0; r < rays; ++r) {
    const double a = 2.0 * M_PI * r / rays;
    const Vec3 d = std::cos(a) * u + std::sin(a) * v;
    double t = 0;
    while (t < best && m.at_world(centre + (t + step) * d, 0)) t += step;
    best = std::min(best, t + 0.5 * step);
  }
  return best;
}

double distance_to_axis(const Cylinder& c, const Vec3& p, double* t_out) {
  const double t = std::clamp((p - c.start).dot(c.direction), 0.0, c.length);
  if (t_out) *t_out = t;
  return (p - (c.start + t * c.direction)).norm();
}

bool inside(const Cylinder& c, const Vec3& p, double tol) {
  const double t = (p - c.start).dot(c.direction);
  if (t < -tol || t > c.length + tol) return false;
  return (p - (c.start + std::clamp(t, 0.0, c.length) * c.direction)).norm() <= c.radius + tol;
}

namespace {

// Douglas-Peucker: the corners of a polyline within `tol` of it.
void simplify(const std::vector<Vec3>& line, std::size_t i0, std::size_t i1, double tol,
              std::vector<std::size_t>& keep) {
  double worst = 0;
  std::size_t at = i0;
  const Vec3& a = line[i0];
  const Vec3& b = line[i1];
  for (std::size_t i = i0 + 1; i < i1; ++i) {
    const Vec3 ab = b - a;
    const double l2 = ab.squaredNorm();
    const double t = l2 > 0 ? std::clamp((line[i] - a).dot(ab) / l2, 0.0, 1.0) : 0.0;
    const double d = (line[i] - (a + t * ab)).norm();
    if (d > worst) worst = d, at = i;
  }
  if (worst > tol) {
    simplify(line, i0, at, tol, keep);
    keep.push_back(at);
    simplify(line, at, i1, tol, keep);
  }
}

std::vector<Vec3> straight_pieces(const Tree& tree, const TreeEdge& e) {
  std::vector<Vec3> line = e.centreline;
  if (line.size() < 2) line = {tree.node(e.start).position, tree.node(e.end).position};
  line.front() = tree.node(e.start).position;
  line.back() = tree.node(e.end).position;
  std::vector<std::size_t> keep{0};
  simplify(line, 0, line.size() - 1, std::max(0.5, 0.2 * e.radius_mm), keep);
  keep.push_back(line.size() - 1);
  std::vector<Vec3> corners;
  for (auto i : keep) corners.push_back(line[i]);
  return corners;
}

}  // namespace

// Long because it is one depth-first walk of the tree (Section III-C) whose stack, pieces and B, P
// and spheres grow together; its steps are marked below.
Reach compute_reach(const Tree& tree, const Mask& airways, const RobotSettings& robot, const ReachSettings& s) {
  Progress progress("cylinders and reach", tree.edges.size());
  Reach r;
  const Grid& g = airways.grid;
  // Eq. 1: half the voxel diagonal plus the needle's radius.
  r.r_voxel = g.half_diagonal() + 0.5 * robot.needle_diameter_mm;
  const double step = 0.25 * g.spacing.minCoeff();
  const double half_bronch = 0.5 * robot.bronchoscope_diameter_mm;
  r.edge_radius.assign(tree.edges.size(), 0.0);
  r.edge_reach.assign(tree.edges.size(), 0.0);
  r.edge_axes.resize(tree.edges.size());
  const auto children = tree.children();
  auto profile = [&](const Vec3& a, const Vec3& b, std::vector<double>& ts, std::vector<double>& radii) {
    const double len = (b - a).norm();
    const Vec3 dir = len > 1e-9 ? Vec3((b - a) / len) : Vec3::UnitZ();
    ts.clear(), radii.clear();
    for (double t = 0; t <= len + 1e-9; t += s.axis_step_mm) {
      ts.push_back(t);
      radii.push_back(perpendicular_radius(airways, a + t * dir, dir, int(s.rays), step));
    }
  };
  std::vector<double> ts, radii;
  for (const auto& e : tree.edges) {
    profile(tree.node(e.start).position, tree.node(e.end).position, ts, radii);
    r.edge_radius[std::size_t(e.id)] = radii.empty() ? 0 : *std::min_element(radii.begin(), radii.end());
    r.edge_axes[std::size_t(e.id)] = straight_pieces(tree, e);
    progress.advance();
  }
  // Depth first from the root's edges, piece by piece; an edge's children only when the
  // bronchoscope gets through all of it. Within the first kEntryMm of the tree (the trachea's top,
  // where the volume's edge cuts it and a noisy scan roughens its wall) the scope comes in from
  // above: a stretch it does not fit there is passed over, not an end (at 80 HU of noise on a
  // render of Med-MPD P5 the trachea's top was too rough for a 6 mm scope in its first 2 mm, and B
  // was empty).
  std::vector<int> stack;
  std::vector<double> path_mm(tree.edges.size(), 0.0);  // the tree's length from the root to each edge's start
  for (auto it = tree.edges.rbegin(); it != tree.edges.rend(); ++it)
    if (it->parent < 0) stack.push_back(it->id);
  double entry_skipped = 0;
  const double spacing = s.sphere_spacing_mm > 0 ? s.sphere_spacing_mm : r.r_voxel;
  while (!stack.empty()) {
    const int id = stack.back();
    stack.pop_back();
    const auto& corners = r.edge_axes[std::size_t(id)];
    bool through = true;
    double reached = 0, along = path_mm[std::size_t(id)];
    for (std::size_t piece = 0; piece + 1 < corners.size() && through; ++piece) {
      Vec3 a = corners[piece];
      const Vec3 b = corners[piece + 1];
      const double piece_len = (b - a).norm();
      profile(a, b, ts, radii);
      std::size_t first = 0;
      while (along + (first < ts.size() ? ts[first] : piece_len) < kEntryMm && first < radii.size() &&
             radii[first] < half_bronch)
        ++first;
      if (first > 0 && along < kEntryMm) {
        if (first == radii.size()) {  // the whole piece passed over, still at the entry
          entry_skipped += piece_len, along += piece_len;
          continue;
        }
        entry_skipped += ts[first];
        a = a + ts[first] * (b - a).normalized();
        profile(a, b, ts, radii);
      }
      along += piece_len;
      std::size_t reach = 0;
      while (reach < radii.size() && radii[reach] >= half_bronch) ++reach;
      if (reach == 0) {
        through = false;
        break;
      }
      const double len = (b - a).norm();
      Cylinder c;
      c.edge = id;
      c.piece = int(piece);
      c.start = a;
      c.direction = len > 1e-9 ? Vec3((b - a) / len) : Vec3::UnitZ();
      c.length = reach == radii.size() ? len : ts[reach - 1];
      c.end = a + c.length * c.direction;
      c.radius = *std::min_element(radii.begin(), radii.begin() + std::ptrdiff_t(reach)) - half_bronch;
      reached += c.length;
      r.b.push_back(c);
      Cylinder pc = c;
      pc.length = c.length + robot.tube_max_length_mm;
      pc.end = pc.start + pc.length * pc.direction;
      pc.radius = c.radius + robot.tube_max_length_mm * std::sin(robot.tube_max_angle_deg * M_PI / 180.0);
      r.p.push_back(pc);
      for (double t = 0; t <= c.length + 1e-9; t += spacing)
        r.spheres.push_back({int(r.b.size()) - 1, c.start + t * c.direction, c.radius});
      if (reach < radii.size()) through = false;
    }
    r.edge_reach[std::size_t(id)] = reached;
    if (through)
      for (auto it = children[std::size_t(id)].rbegin(); it != children[std::size_t(id)].rend(); ++it) {
        path_mm[std::size_t(*it)] = along;
        stack.push_back(*it);
      }
  }
  // Where the bronchoscope's bend lets its tip stop (skeleton/scope.hpp).
  const json bend = limit_by_bend(r, tree, LumenField::build(airways), robot, spacing);
  double total = 0;
  for (const auto& c : r.b) total += c.length;
  int edges_reached = 0;
  for (double x : r.edge_reach) edges_reached += x > 0;
  r.stats = {{"edges", tree.edges.size()},
             {"edges_reached", edges_reached},
             {"entry_passed_over_mm", entry_skipped},
             {"B_cylinders", r.b.size()},
             {"B_length_mm", total},
             {"spheres", r.spheres.size()},
             {"r_voxel_mm", r.r_voxel},
             {"bend", bend}};
  return r;
}

std::vector<Vec3> bronchoscope_path(const Tree& tree, const Reach& reach, int cylinder, const Vec3& tip,
                                    double max_step) {
  const Cylinder& c = reach.b.at(std::size_t(cylinder));
  std::vector<int> chain;
  for (int e = tree.edges[std::size_t(c.edge)].parent; e >= 0; e = tree.edges[std::size_t(e)].parent)
    chain.push_back(e);
  std::reverse(chain.begin(), chain.end());
  std::vector<Vec3> corners;
  for (int e : chain) {
    const auto& axis = reach.edge_axes.at(std::size_t(e));
    corners.insert(corners.end(), axis.begin(), axis.end() - 1);
  }
  const auto& own = reach.edge_axes.at(std::size_t(c.edge));
  corners.insert(corners.end(), own.begin(), own.begin() + c.piece + 1);
  corners.push_back(tip);
  std::vector<Vec3> out{corners.front()};
  for (std::size_t i = 1; i < corners.size(); ++i) {
    const Vec3 a = corners[i - 1], b = corners[i];
    if ((b - a).norm() < 1e-9) continue;
    const int n = std::max(1, int(std::ceil((b - a).norm() / max_step)));
    for (int q = 1; q <= n; ++q) out.push_back(a + (b - a) * (double(q) / n));
  }
  return out;
}

std::string check_tree_serves_lungs(const Tree& tree, const Mask& lungs, const json& region_names, json& checks) {
  constexpr double kMinPerLungMm = 10, kMinMmPerLitre = 30;
  std::map<int, double> inside;  // region label -> centreline mm
  double all = 0;
  for (const auto& e : tree.edges)
    for (std::size_t i = 1; i < e.centreline.size(); ++i) {
      const Vec3 mid = 0.5 * (e.centreline[i] + e.centreline[i - 1]);
      const int label = lungs.at_world(mid, 0);
      if (label == 0) continue;
      const double d = (e.centreline[i] - e.centreline[i - 1]).norm();
      inside[label] += d, all += d;
    }
  std::map<std::string, double> side_mm;  // "right", "left"
  std::map<std::string, bool> has_side;
  std::vector<std::uint64_t> voxels(256, 0);
  for (const auto v : lungs.data) ++voxels[v];
  double litres = 0;
  for (int l = 1; l < 256; ++l) litres += double(voxels[std::size_t(l)]) * lungs.grid.voxel_volume_mm3() / 1e6;
  for (const auto& [key, name] : region_names.items()) {
    const std::string n = name.is_string() ? name.get<std::string>() : "";
    const std::string side = n.rfind("left", 0) == 0 || (!n.empty() && n[0] == 'L') ? "left" : "right";
    const int label = std::atoi(key.c_str());
    if (label <= 0 || label > 255 || voxels[std::size_t(label)] == 0) continue;
    has_side[side] = true;
    side_mm[side] += inside[label];
  }
  checks = {{"tree_in_lungs_mm", all}, {"lungs_litres", litres}, {"per_side_mm", side_mm}};
  for (const auto& [side, present] : has_side)
    if (present && side_mm[side] < kMinPerLungMm)
      return "the airway tree does not reach the " + side + " lung (" + message_number(side_mm[side]) +
             " mm of it there): the airways into it were lost (a band of slices, a cut tree?)";
  if (litres > 0.5 && all < kMinMmPerLitre * litres)
    return "the airway tree is " + message_number(all) + " mm long inside " + message_number(litres) +
           " litres of lung, far shorter than a lung's tree (about 300 mm a litre): the airways were lost";
  return {};
}

}  // namespace lungplan::skeleton
