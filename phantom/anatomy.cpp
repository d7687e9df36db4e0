#include "phantom/anatomy.hpp"

#include <algorithm>
#include <cmath>
#include <random>
#include <unordered_map>

#include <Eigen/Geometry>

#include "core/error.hpp"
#include "phantom/geometry.hpp"

namespace lungplan::phantom {

const char* lobe_name(int lobe) {
  switch (lobe) {
    case kRUL:
      return "RUL";
    case kRML:
      return "RML";
    case kRLL:
      return "RLL";
    case kLUL:
      return "LUL";
    case kLLL:
      return "LLL";
    default:
      return "";
  }
}

bool Ellipsoid::inside(const Vec3& p, double grow) const {
  const Vec3 q = (p - centre).cwiseQuotient(semi + Vec3::Constant(grow));
  return q.squaredNorm() <= 1.0;
}

Grid preset_grid(Preset preset) {
  Grid g;
  switch (preset) {
    case Preset::small:
      g.size = {200, 200, 200};
      g.spacing = Vec3(1.5, 1.5, 1.5);
      break;
    case Preset::full:
      g.size = {512, 512, 350};
      g.spacing = Vec3(0.6, 0.6, 1.0);
      break;
  }
  // Centre the grid on the thorax's origin.
  for (int d = 0; d < 3; ++d) g.origin[d] = -0.5 * double(g.size[std::size_t(d)] - 1) * g.spacing[d];
  return g;
}

namespace {

double lung_rho2(const LungShape& s, const Vec3& p) {
  const double dx = (p.x() - s.cx) / s.ax, dy = (p.y() - s.cy) / s.ay;
  return dx * dx + dy * dy;
}

bool in_lung_shape(const LungShape& s, const Vec3& p) {
  if (p.z() > s.z_apex || p.z() < s.z_base) return false;
  const double rho2 = lung_rho2(s, p);
  if (rho2 > 1.0) return false;
  if (p.z() > s.z_mid) {
    const double t = (p.z() - s.z_mid) / (s.z_apex - s.z_mid);
    if (rho2 > 1.0 - t * t) return false;
  }
  return p.z() >= s.z_base + s.dome * (1.0 - rho2);
}

// Spine: vertebral bodies and the posterior arch, an obstacle the lungs wrap around.
constexpr double kSpineY = 70, kSpineR = 18;

}  // namespace

bool Anatomy::in_lung(const Vec3& p, bool right_side) const {
  if (!in_lung_shape(right_side ? right : left, p)) return false;
  if (heart.inside(p, 4.0)) return false;
  const double sx = p.x(), sy = p.y() - kSpineY;
  if (sx * sx + sy * sy < (kSpineR + 6) * (kSpineR + 6)) return false;
  for (const auto& v : central_vessels) {
    if (v.generation != -1) continue;  // only the great vessels shape the lungs
    const double grow = v.radius + 4.0;
    if ((p.array() < v.a.cwiseMin(v.b).array() - grow).any() || (p.array() > v.a.cwiseMax(v.b).array() + grow).any())
      continue;
    if (point_segment_distance(p, v.a, v.b) < grow) return false;
  }
  return true;
}

int Anatomy::lobe_of(const Vec3& p) const {
  if (p.x() < 0) {
    if (!in_lung(p, true)) return kNoLobe;
    if (right_oblique.side(p) > 0) return kRLL;
    return right_horizontal.side(p) > 0 ? kRUL : kRML;
  }
  if (!in_lung(p, false)) return kNoLobe;
  return left_oblique.side(p) > 0 ? kLLL : kLUL;
}

double Anatomy::body_rho(const Vec3& p) const {
  // The neck narrows the outline above the shoulders.
  double ax = body_ax, ay = body_ay;
  if (p.z() > 120) {
    const double t = std::min(1.0, (p.z() - 120) / 25.0);
    ax = body_ax + t * (62 - body_ax);
    ay = body_ay + t * (58 - body_ay);
  }
  const double dx = p.x() / ax, dy = (p.y() - body_cy) / ay;
  return std::sqrt(dx * dx + dy * dy);
}

namespace {

using Points = std::vector<Vec3>;

// A node of the space-filling tree: the distal end of the branch from its parent.
struct VNode {
  Vec3 pos;
  int parent = -1;
  int generation = 0;
  int lobe = kNoLobe;
  double diameter = 0;  // airway-equivalent diameter carried by the flow (mm)
  Vec3 normal;          // the branching plane's normal
  bool airway = false;  // the branch into this node is an airway (else vessel only)
};

struct Grower {
  const Anatomy& an;
  std::vector<VNode>& nodes;
  double cell_volume;  // mm^3 per region point
  double min_airway_diameter;
  double min_vessel_diameter;
  bool airways;  // false for venous trees
  std::size_t min_points = 6;

  static Vec3 perpendicular(const Vec3& d) {
    const Vec3 a = std::abs(d.x()) < 0.9 ? Vec3::UnitX() : Vec3::UnitY();
    return d.cross(a).normalized();
  }

  // Whether the straight branch from a to b stays inside `lobe` (after leaving its start).
  bool inside_lobe(const Vec3& a, const Vec3& b, int lobe, double skip) const {
    const double len = (b - a).norm();
    for (double s = std::min(skip, 0.5 * len); s <= len; s += 1.0)
      if (an.lobe_of(a + (b - a) * (s / len)) != lobe) return false;
    return an.lobe_of(b) == lobe;
  }

  // Adds a daughter of `parent` heading for the centroid of `region`; returns its id or -1.
  int add_child(int parent, const Points& region, double flow_ratio, const Vec3& parent_dir) {
    const VNode& p = nodes[std::size_t(parent)];
    Vec3 c = Vec3::Zero();
    for (const auto& q : region) c += q;
    c /= double(region.size());
    const Vec3 v = c - p.pos;
    const double dist = v.norm();
    if (dist < 1.0) return -1;
    const Vec3 u = v / dist;
    const double diameter = p.diameter * std::pow(flow_ratio, 1.0 / 2.8);
    if (diameter < min_vessel_diameter) return -1;
    // Kitaoka's daughters extend a fixed fraction of the way to their region's centroid.
    double length = 0.4 * dist;
    length = std::max(length, std::min(dist, 1.5 * diameter));
    Vec3 end = p.pos + length * u;
    bool ok = false;
    for (int tries = 0; tries < 3 && !ok; ++tries) {
      ok = inside_lobe(p.pos, end, p.lobe, 0.5 * p.diameter);
      if (!ok) end = p.pos + 0.5 * (end - p.pos);
    }
    // Branches shorter than they are wide do not occur (Kitaoka: length about three diameters).
    if (!ok || (end - p.pos).norm() < std::max(1.0 * diameter, 1.0)) return -1;
    VNode n;
    n.pos = end;
    n.parent = parent;
    n.generation = p.generation + 1;
    n.lobe = p.lobe;
    n.diameter = diameter;
    const Vec3 bn = parent_dir.cross(u);
    n.normal = bn.norm() > 1e-6 ? bn.normalized() : perpendicular(u);
    n.airway = airways && p.airway && diameter >= min_airway_diameter;
    nodes.push_back(n);
    return int(nodes.size()) - 1;
  }

  // Splits the region of `id` by a plane through its branch axis, perpendicular to its branching
  // plane, and grows a daughter into each half.
  void split(int id, Points region) {
    if (region.size() < 2 * min_points) return;
    const VNode n = nodes[std::size_t(id)];
    const Vec3 dir = (n.pos - nodes[std::size_t(n.parent)].pos).normalized();
    Vec3 m = dir.cross(n.normal);
    m = m.norm() > 1e-6 ? m.normalized() : perpendicular(dir);
    // Prefer the prescribed plane; rotate it about the axis when it splits too unevenly.
    Points best_a, best_b;
    double best_ratio = -1;
    for (double deg : {0.0, 30.0, -30.0, 60.0, -60.0, 90.0}) {
      const Vec3 mm = Eigen::AngleAxisd(deg * M_PI / 180.0, dir) * m;
      Points a, b;
      for (const auto& q : region) (mm.dot(q - n.pos) >= 0 ? a : b).push_back(q);
      const double ratio = double(std::min(a.size(), b.size())) / double(region.size());
      if (ratio > best_ratio + 1e-9) best_ratio = ratio, best_a.swap(a), best_b.swap(b);
      if (best_ratio >= 0.25) break;
    }
    region.clear();
    region.shrink_to_fit();
    const double total = double(best_a.size() + best_b.size());
    for (Points* half : {&best_a, &best_b}) {
      if (half->size() < min_points) continue;
      const int child = add_child(id, *half, double(half->size()) / total, dir);
      if (child >= 0) split(child, std::move(*half));
    }
  }
};

// Spatial hash of tube segments for clearance queries.
struct TubeIndex {
  double cell = 4.0;
  std::unordered_map<std::int64_t, std::vector<int>> cells;
  std::vector<Segment> tubes;  // radius = outer radius

  static std::int64_t key(std::int64_t i, std::int64_t j, std::int64_t k) {
    return (i + 1024) + 2048 * ((j + 1024) + 2048 * (k + 1024));
  }
  template <class Fn>
  void for_cells(const Vec3& a, const Vec3& b, double grow, Fn fn) const {
    const Vec3 lo = a.cwiseMin(b) - Vec3::Constant(grow), hi = a.cwiseMax(b) + Vec3::Constant(grow);
    for (auto k = std::int64_t(std::floor(lo.z() / cell)); k <= std::int64_t(std::floor(hi.z() / cell)); ++k)
      for (auto j = std::int64_t(std::floor(lo.y() / cell)); j <= std::int64_t(std::floor(hi.y() / cell)); ++j)
        for (auto i = std::int64_t(std::floor(lo.x() / cell)); i <= std::int64_t(std::floor(hi.x() / cell)); ++i)
          fn(key(i, j, k));
  }
  void add(const Segment& s) {
    const int id = int(tubes.size());
    tubes.push_back(s);
    for_cells(s.a, s.b, s.radius, [&](std::int64_t k) { cells[k].push_back(id); });
  }
  // Whether a tube of radius r from a to b comes within `gap` of any indexed tube.
  bool collides(const Vec3& a, const Vec3& b, double r, double gap) const {
    bool hit = false;
    for_cells(a, b, r + gap + 12.0, [&](std::int64_t k) {
      if (hit) return;
      const auto it = cells.find(k);
      if (it == cells.end()) return;
      for (int id : it->second) {
        const Segment& t = tubes[std::size_t(id)];
        if (segment_segment_distance(a, b, t.a, t.b) < r + t.radius + gap) {
          hit = true;
          return;
        }
      }
    });
    return hit;
  }
};

Points lobe_points(const Anatomy& an, int lobe, double step, double margin) {
  Points pts;
  const LungShape& s = lobe <= kRLL ? an.right : an.left;
  for (double z = s.z_base; z <= s.z_apex; z += step)
    for (double y = s.cy - s.ay; y <= s.cy + s.ay; y += step)
      for (double x = s.cx - s.ax; x <= s.cx + s.ax; x += step) {
        const Vec3 p(x, y, z);
        if (an.lobe_of(p) != lobe) continue;
        bool deep = true;
        for (int d = 0; d < 3 && deep; ++d)
          for (double sg : {-margin, margin}) {
            Vec3 q = p;
            q[d] += sg;
            if (an.lobe_of(q) != lobe) {
              deep = false;
              break;
            }
          }
        if (deep) pts.push_back(p);
      }
  return pts;
}

Vec3 centroid(const Points& pts) {
  Vec3 c = Vec3::Zero();
  for (const auto& p : pts) c += p;
  return c / double(std::max<std::size_t>(1, pts.size()));
}

void set_shapes(Anatomy& an) {
  an.right = {-55, 5, 48, 70, 10, 92, -100, 18};
  an.left = {57, 10, 45, 65, 10, 95, -108, 18};
  const Vec3 oblique_normal = Vec3(0, 0.70, -0.71).normalized();
  an.right_oblique = {Vec3(-26, 6, 2), oblique_normal};
  an.right_horizontal = {Vec3(-20, 4, 22), Vec3(0, 0.05, 1).normalized()};
  an.left_oblique = {Vec3(32, 8, 8), oblique_normal};
  an.heart = {Vec3(12, -28, -58), Vec3(48, 40, 42)};
  // Great vessels (generation -1: they shape the lungs; -2: connections added later).
  auto tube = [&](Vec3 a, Vec3 b, double r) {
    Segment s;
    s.id = int(an.central_vessels.size());
    s.generation = -1;
    s.a = a, s.b = b, s.radius = r;
    an.central_vessels.push_back(s);
  };
  tube({10, -30, -20}, {8, -28, 55}, 14);  // ascending aorta, in front of the trachea
  tube({8, -28, 55}, {34, 0, 70}, 12);     // arch, to the left of the trachea
  tube({34, 0, 70}, {26, 38, 55}, 12);
  tube({26, 38, 55}, {24, 42, -150}, 12);  // descending aorta
  tube({5, -45, -25}, {2, -30, 15}, 13);   // pulmonary trunk
  tube({2, -30, 15}, {-16, -18, 10}, 10);  // right pulmonary artery
  tube({2, -30, 15}, {15, -18, 38}, 10);   // left pulmonary artery, over the left main bronchus
  tube({15, -18, 38}, {30, -2, 35}, 9);
  tube({-18, -22, 30}, {-16, -20, 150}, 9);  // superior vena cava
}

struct Central {
  Vec3 top{0, -8, 200}, carina{0, 2, 40}, right1{-20, 4, 22}, right2{-26, 6, 2}, left{32, 8, 8};
};

// The phantom's anatomy built step by step. The steps run in a fixed order and draw from one
// generator, so a seed gives one anatomy.
class AnatomyBuilder {
 public:
  explicit AnatomyBuilder(const Settings& s)
      : settings(s), rng(std::uint64_t(s.seed) * 0x9E3779B97F4A7C15ull + 12345), uni(-1.0, 1.0) {
    an.settings = s;
    an.grid = preset_grid(s.preset);
    an.min_airway_diameter = s.min_airway_diameter_mm > 0 ? s.min_airway_diameter_mm : 3.0 * an.grid.spacing.minCoeff();
    set_shapes(an);
  }

  Anatomy build() {
    perturb_shapes();
    sample_lobes();
    grow_bronchi();
    airway_segments();
    count_branches();
    index_airways();
    place_arteries();
    grow_and_place_veins();
    connect_great_vessels();
    place_nodules();
    place_ribs();
    return std::move(an);
  }

 private:
  double jitter(double amount) { return amount * uni(rng); }
  double vol(std::initializer_list<int> lobes) const {
    double v = 0;
    for (int l : lobes) v += double(lobe_pts[std::size_t(l)].size());
    return v;
  }

  // The seed perturbs the lung shapes and fissures a little, and (through the region points'
  // jitter) every split of the trees.
  void perturb_shapes() {
    an.right.ax += jitter(3), an.right.ay += jitter(4), an.right.z_apex += jitter(4), an.right.dome += jitter(4);
    an.left.ax += jitter(3), an.left.ay += jitter(4), an.left.z_apex += jitter(4), an.left.dome += jitter(4);
    an.right_oblique.normal = (an.right_oblique.normal + Vec3(0, jitter(0.06), jitter(0.06))).normalized();
    an.left_oblique.normal = (an.left_oblique.normal + Vec3(0, jitter(0.06), jitter(0.06))).normalized();
  }

  // Each lobe's sample points (2 mm apart, jittered): the space the trees fill.
  void sample_lobes() {
    for (int l = kRUL; l <= kLLL; ++l) {
      lobe_pts[std::size_t(l)] = lobe_points(an, l, step, margin);
      // Jitter the sample points so that each seed splits its regions differently.
      for (auto& p : lobe_pts[std::size_t(l)]) p += Vec3(jitter(0.9), jitter(0.9), jitter(0.9));
      lung_volume += double(lobe_pts[std::size_t(l)].size());
    }
    for (int l = kRUL; l <= kLLL; ++l)
      if (lobe_pts[std::size_t(l)].size() < 100)
        throw_internal(std::string("phantom lobe ") + lobe_name(l) + " is empty");
  }

  // Bronchial tree: the central airways are fixed, each lobe is filled by Kitaoka growth.
  void grow_bronchi() {
    auto add = [&](Vec3 pos, int parent, double diameter, int lobe) {
      VNode n;
      n.pos = pos, n.parent = parent, n.diameter = diameter, n.lobe = lobe, n.airway = true;
      n.generation = parent < 0 ? -1 : nodes[std::size_t(parent)].generation + 1;
      const Vec3 d = parent < 0 ? Vec3::UnitZ() : (pos - nodes[std::size_t(parent)].pos).normalized();
      n.normal = Grower::perpendicular(d);
      nodes.push_back(n);
      return int(nodes.size()) - 1;
    };
    const double v_right = vol({kRUL, kRML, kRLL}), v_left = vol({kLUL, kLLL});
    const int n_top = add(c.top, -1, d_trachea, kNoLobe);
    const int n_carina = add(c.carina, n_top, d_trachea, kNoLobe);
    nodes[std::size_t(n_carina)].normal = Vec3::UnitY();  // the carina's branching plane is coronal
    const int n_right1 = add(c.right1, n_carina, d_trachea * std::pow(v_right / lung_volume, 1 / 2.8), kNoLobe);
    const int n_left = add(c.left, n_carina, d_trachea * std::pow(v_left / lung_volume, 1 / 2.8), kNoLobe);
    const int n_right2 =
        add(c.right2, n_right1, nodes[std::size_t(n_right1)].diameter * std::pow(vol({kRML, kRLL}) / v_right, 1 / 2.8),
            kNoLobe);
    Grower grower{an, nodes, step * step * step, an.min_airway_diameter, 0.5, true};
    struct LobeRoot {
      int parent;
      int lobe;
      double parent_volume;
    };
    const LobeRoot roots[] = {{n_right1, kRUL, v_right},
                              {n_right2, kRML, vol({kRML, kRLL})},
                              {n_right2, kRLL, vol({kRML, kRLL})},
                              {n_left, kLUL, v_left},
                              {n_left, kLLL, v_left}};
    for (const auto& r : roots) {
      const Points& pts = lobe_pts[std::size_t(r.lobe)];
      const Vec3 parent_dir =
          (nodes[std::size_t(r.parent)].pos - nodes[std::size_t(nodes[std::size_t(r.parent)].parent)].pos).normalized();
      // The lobar bronchus: from the hilum toward the lobe's centroid.
      nodes[std::size_t(r.parent)].lobe = r.lobe;  // so that add_child checks against this lobe
      const int child = grower.add_child(r.parent, pts, double(pts.size()) / r.parent_volume, parent_dir);
      nodes[std::size_t(r.parent)].lobe = kNoLobe;
      if (child < 0) throw_internal(std::string("phantom: no lobar bronchus fits lobe ") + lobe_name(r.lobe));
      grower.split(child, pts);
    }
  }

  // Airway segments (generation 0 = trachea).
  void airway_segments() {
    std::vector<int> airway_of(nodes.size(), -1);
    for (std::size_t i = 1; i < nodes.size(); ++i) {
      const VNode& n = nodes[i];
      if (!n.airway) continue;
      Segment s;
      s.id = int(an.airways.size());
      s.parent = airway_of[std::size_t(n.parent)];
      s.generation = n.generation;
      s.lobe = n.lobe;
      s.a = nodes[std::size_t(n.parent)].pos;
      s.b = n.pos;
      s.radius = 0.5 * n.diameter;
      s.wall = 0.1 * n.diameter + 0.3;
      airway_of[i] = s.id;
      an.airways.push_back(s);
    }
  }

  // Branches and generations as the lumen shows them: an airway with a single airway child (its
  // sibling carried on as a vessel only) continues in that child without a bifurcation.
  void count_branches() {
    std::vector<int> kids(an.airways.size(), 0), gen(an.airways.size(), 0);
    for (const auto& s : an.airways)
      if (s.parent >= 0) kids[std::size_t(s.parent)]++;
    for (const auto& s : an.airways) {  // parents come before children
      const bool starts_branch = s.parent < 0 || kids[std::size_t(s.parent)] >= 2;
      gen[std::size_t(s.id)] = s.parent < 0 ? 0 : gen[std::size_t(s.parent)] + (starts_branch ? 1 : 0);
      an.stats.airway_branches += starts_branch ? 1 : 0;
      an.stats.airway_generations = std::max(an.stats.airway_generations, gen[std::size_t(s.id)] + 1);
    }
  }

  // The airways with their walls, for the vessels and nodules to keep clear of.
  void index_airways() {
    for (Segment s : an.airways) {
      s.radius += s.wall;
      airway_index.add(s);
    }
  }

  // Arteries: beside each bronchus, then on alone toward the periphery.
  void place_arteries() {
    std::vector<Vec3> artery_node(nodes.size());
    std::vector<int> artery_of(nodes.size(), -1);
    std::vector<char> artery_dead(nodes.size(), 0);
    auto artery_radius = [](const VNode& n) { return 0.45 * n.diameter; };
    for (std::size_t i = 1; i < nodes.size(); ++i) {
      const VNode& n = nodes[i];
      const VNode& p = nodes[std::size_t(n.parent)];
      if (n.lobe == kNoLobe) continue;  // central airways: the great vessels take their place
      if (p.lobe != kNoLobe && (artery_dead[std::size_t(n.parent)] || artery_of[std::size_t(n.parent)] < 0)) {
        artery_dead[i] = 1;
        continue;
      }
      const double r = artery_radius(n);
      const Vec3 dir = (n.pos - p.pos).normalized();
      const Vec3 side = dir.cross(n.normal).normalized();
      const double offset = n.airway ? 0.5 * n.diameter + (0.1 * n.diameter + 0.3) + r + gap + 0.3 : 0.0;
      bool placed = false;
      for (int t = 0; t < 12 && !placed; ++t) {
        const Vec3 off = n.airway ? Vec3(Eigen::AngleAxisd(t * M_PI / 6.0, dir) * side * offset)
                                  : Vec3(Eigen::AngleAxisd(t * M_PI / 3.0, dir) * side * (t == 0 ? 0.0 : 0.5 * t * r));
        const Vec3 b = n.pos + off;
        // The lobar artery starts beside the lobar bronchus, at the hilum.
        const Vec3 a = p.lobe == kNoLobe ? Vec3(p.pos + Eigen::AngleAxisd(t * M_PI / 6.0, dir) * side * offset)
                                         : artery_node[std::size_t(n.parent)];
        if (an.lobe_of(b) != n.lobe && p.lobe != kNoLobe) continue;
        if (airway_index.collides(a, b, r, gap)) continue;
        artery_node[i] = b;
        Segment s;
        s.id = int(an.arteries.size());
        s.parent = p.lobe == kNoLobe ? -1 : artery_of[std::size_t(n.parent)];
        s.generation = n.generation;
        s.lobe = n.lobe;
        s.a = a, s.b = b, s.radius = r;
        artery_of[i] = s.id;
        an.arteries.push_back(s);
        vessel_index.add(s);
        placed = true;
      }
      if (!placed) artery_dead[i] = 1, ++an.stats.pruned_vessel_segments;
    }
  }

  // Veins: their own space-filling trees, from an ostium near each hilum.
  void grow_and_place_veins() {
    std::vector<VNode> vnodes;
    Grower vgrower{an, vnodes, step * step * step, 1e9, 0.5, false};
    const Vec3 ostium_offset[] = {{0, 0, 0}, {-6, -16, -8}, {-4, -18, -6}, {-6, 6, -14}, {6, -16, -8}, {4, 6, -14}};
    for (int l = kRUL; l <= kLLL; ++l) {
      const Points& pts = lobe_pts[std::size_t(l)];
      const Vec3 ostium = (l == kRUL ? c.right1 : l <= kRLL ? c.right2 : c.left) + ostium_offset[l];
      // The lobe's vein starts at the lobe's point nearest its ostium and heads for the centroid.
      Vec3 start = pts.front();
      for (const auto& q : pts)
        if ((q - ostium).squaredNorm() < (start - ostium).squaredNorm()) start = q;
      const Vec3 to_c = (centroid(pts) - start).normalized();
      VNode root;
      root.pos = start;
      root.lobe = l;
      root.diameter = 0.9 * d_trachea * std::pow(double(pts.size()) / lung_volume, 1 / 2.8);
      root.generation = 1;
      root.normal = Grower::perpendicular(to_c);
      vnodes.push_back(root);
      const int child = vgrower.add_child(int(vnodes.size()) - 1, pts, 1.0, to_c);
      if (child >= 0) vgrower.split(child, pts);
    }
    std::vector<int> vein_of(vnodes.size(), -1);
    std::vector<char> vein_dead(vnodes.size(), 0);
    for (std::size_t i = 0; i < vnodes.size(); ++i) {
      const VNode& n = vnodes[i];
      if (n.parent < 0) continue;
      const VNode& p = vnodes[std::size_t(n.parent)];
      const bool root_edge = p.parent < 0;
      if (!root_edge && (vein_dead[std::size_t(n.parent)] || vein_of[std::size_t(n.parent)] < 0)) {
        vein_dead[i] = 1;
        continue;
      }
      const double r = 0.45 * n.diameter;
      const Vec3 a = root_edge ? p.pos : an.veins[std::size_t(vein_of[std::size_t(n.parent)])].b;
      const Vec3 dir = (n.pos - a).normalized();
      const Vec3 side = Grower::perpendicular(dir);
      bool placed = false;
      for (int t = 0; t < 7 && !placed; ++t) {
        const Vec3 shift =
            t == 0 ? Vec3(Vec3::Zero()) : Vec3(Eigen::AngleAxisd(t * M_PI / 3.0, dir) * side * (0.8 * r + 0.6 * t));
        const Vec3 b = n.pos + shift;
        if (!root_edge && an.lobe_of(b) != n.lobe) continue;
        if (airway_index.collides(a, b, r, gap) || vessel_index.collides(a, b, r, 0.2)) continue;
        Segment s;
        s.id = int(an.veins.size());
        s.parent = root_edge ? -1 : vein_of[std::size_t(n.parent)];
        s.generation = n.generation;
        s.lobe = n.lobe;
        s.a = a, s.b = b, s.radius = r;
        vein_of[i] = s.id;
        an.veins.push_back(s);
        placed = true;
      }
      if (!placed) vein_dead[i] = 1, ++an.stats.pruned_vessel_segments;
    }
    for (const auto& v : an.veins) vessel_index.add(v);
    an.stats.artery_segments = int(an.arteries.size());
    an.stats.vein_segments = int(an.veins.size());
  }

  // Connections from the great vessels to each lobe's vessel roots, where they fit.
  void connect_great_vessels() {
    const Vec3 rpa_end(-16, -18, 10), lpa_end(30, -2, 35), atrium(12, -10, -45);
    auto connect = [&](const Vec3& from, const Vec3& to, double r) {
      if (airway_index.collides(from, to, r, gap)) return;
      Segment s;
      s.id = int(an.central_vessels.size());
      s.generation = -2;
      s.a = from, s.b = to, s.radius = r;
      an.central_vessels.push_back(s);
    };
    for (const auto& s : an.arteries)
      if (s.parent < 0) connect(s.lobe <= kRLL ? rpa_end : lpa_end, s.a, s.radius);
    for (const auto& s : an.veins)
      if (s.parent < 0) connect(atrium, s.a, s.radius);
  }

  // Nodules: soft-tissue lesions in the lobes, clear of airways and vessels.
  void place_nodules() {
    std::uniform_int_distribution<int> pick_lobe(kRUL, kLLL);
    std::uniform_real_distribution<double> unit(0.0, 1.0);
    int attempts = 0;
    while (int(an.nodules.size()) < settings.nodules && attempts++ < 20000) {
      const int l = pick_lobe(rng);
      const Points& pts = lobe_pts[std::size_t(l)];
      const Vec3 p = pts[std::size_t(unit(rng) * double(pts.size() - 1))];
      const double radius = 2.5 + 7.5 * unit(rng);
      bool ok = true;
      for (int d = 0; d < 3 && ok; ++d)
        for (double sg : {-1.0, 1.0}) {
          Vec3 q = p;
          q[d] += sg * (radius + 3.0);
          if (an.lobe_of(q) != l) {
            ok = false;
            break;
          }
        }
      // Lobulation reaches 1.24 times the radius (render.cpp); keep that clear of airways and vessels.
      const double reach = 1.25 * radius;
      if (!ok || airway_index.collides(p, p, reach, 2.0) || vessel_index.collides(p, p, reach, 1.5)) continue;
      for (const auto& other : an.nodules)
        if ((other.centre - p).norm() < other.radius + radius + 10) ok = false;
      if (!ok) continue;
      Nodule nod;
      nod.id = "nodule" + std::to_string(an.nodules.size() + 1);
      nod.centre = p, nod.radius = radius, nod.lobe = l, nod.shape_seed = rng();
      an.nodules.push_back(nod);
    }
  }

  // Ribs: eleven pairs curving from the spine round to the front, descending.
  void place_ribs() {
    for (int side : {-1, 1})
      for (int n = 0; n < 11; ++n) {
        std::vector<Vec3> rib;
        const double z0 = 92 - 17.0 * n;
        for (int s = 0; s <= 24; ++s) {
          const double th = (0.08 + 0.72 * s / 24.0) * M_PI;
          rib.emplace_back(side * 128.0 * std::sin(th), 5 + 92.0 * std::cos(th), z0 - 40.0 * (th / M_PI) * (th / M_PI));
        }
        an.ribs.push_back(std::move(rib));
      }
  }

  static constexpr double step = 2.0, margin = 2.0;  // lobe sample spacing and its margin from the pleura (mm)
  static constexpr double d_trachea = 18.0;          // tracheal lumen diameter (mm)
  static constexpr double gap = 0.5;                 // vessels' clearance from airway walls (mm)
  const Settings& settings;
  Anatomy an;
  std::mt19937_64 rng;
  std::uniform_real_distribution<double> uni;
  std::vector<Points> lobe_pts = std::vector<Points>(6);
  double lung_volume = 0;
  const Central c;
  std::vector<VNode> nodes;  // the bronchial tree's nodes
  TubeIndex airway_index, vessel_index;
};

}  // namespace

Anatomy build_anatomy(const Settings& settings) { return AnatomyBuilder(settings).build(); }

}  // namespace lungplan::phantom
