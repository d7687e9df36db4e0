#include "planner/environment.hpp"

#include <cmath>

#include "core/artifacts.hpp"
#include "core/edt.hpp"
#include "core/error.hpp"
#include "core/filters.hpp"
#include "core/io.hpp"

namespace lungplan::planner {

namespace stdfs = std::filesystem;

double DistanceField::lower_bound(const Vec3& p) const {
  const Vec3 c = grid.to_index(p);
  const auto i = std::int64_t(std::llround(c.x())), j = std::int64_t(std::llround(c.y())),
             k = std::int64_t(std::llround(c.z()));
  if (!grid.contains(i, j, k)) return 0.0;
  return double(dist(i, j, k)) - (p - grid.to_world(i, j, k)).norm();
}

double DistanceField::upper_bound(const Vec3& p) const {
  const Vec3 c = grid.to_index(p);
  const auto i = std::int64_t(std::llround(c.x())), j = std::int64_t(std::llround(c.y())),
             k = std::int64_t(std::llround(c.z()));
  if (!grid.contains(i, j, k)) return INFINITY;
  return double(dist(i, j, k)) + (p - grid.to_world(i, j, k)).norm();
}

DistanceField make_field(const Mask& obstacle, const Box& box) {
  DistanceField f;
  f.grid = crop_grid(obstacle.grid, box);
  f.dist = distance_transform(crop(obstacle, box), Feature::nonzero);
  return f;
}

Environment Environment::load(const Workspace& ws, const RobotSettings& robot, const TubeRule& tube_rule) {
  namespace a = artifacts;
  Environment env;
  env.robot_ = robot;
  env.tube_rule_ = tube_rule;
  env.lungs_ = io::read_mask(ws(a::lungs));
  const Grid& g = env.lungs_.grid;
  env.airways_ = io::read_mask_on_grid(ws(a::airways), g);
  env.vessels_ = io::read_mask_on_grid(ws(a::vessels), g);
  env.obstacles_ = io::read_mask_on_grid(ws(a::obstacles), g);
  env.risk_ = io::read_float(ws(a::risk));
  if (!env.risk_.grid.same_as(g)) throw_input("'" + ws(a::risk).string() + "' is not on the lungs' grid");
  env.tree_ = Tree::read(ws(a::airway_tree));
  env.reach_ = skeleton::Reach::read(ws(a::reach));
  if (stdfs::exists(ws(a::label_names)))
    env.region_names_ = read_json_file(ws(a::label_names)).value("lungs", json::object());
  // The tube's obstacles: large vessels (and fissures), anywhere near the lungs.
  Box box = bounding_box(env.lungs_).grown(std::int64_t(std::ceil(60.0 / g.spacing.minCoeff())), g);
  if (box.empty()) throw_input("the workspace's lung mask is empty");
  if (tube_rule.fissures_blocked()) {
    Mask blocked(g, 0);
    for (std::size_t n = 0; n < blocked.data.size(); ++n)
      blocked.data[n] = env.vessels_.data[n] != 0 || env.obstacles_.data[n] == obstacle::fissure;
    env.tube_field_ = make_field(blocked, box);
  } else {
    env.tube_field_ = make_field(env.vessels_, box);
  }
  env.airways_field_ = make_field(env.airways_, box);
  return env;
}

std::string Environment::region_name(int label) const {
  const std::string key = std::to_string(label);
  return region_names_.contains(key) ? region_names_[key].get<std::string>() : "region " + key;
}

const DistanceField& Environment::needle_field(int region) const {
  std::lock_guard<std::mutex> lock(*fields_mutex_);
  auto& slot = needle_fields_[region];
  if (!slot) {
    Mask in_region(lungs_.grid, 0);
    for (std::size_t n = 0; n < in_region.data.size(); ++n) in_region.data[n] = lungs_.data[n] == region;
    // The region's box, grown so that its outside (an obstacle) surrounds it.
    const Box box = bounding_box(in_region).grown(3, lungs_.grid);
    Mask blocked(lungs_.grid, 0);
    for (std::size_t n = 0; n < blocked.data.size(); ++n)
      blocked.data[n] = !in_region.data[n] || obstacles_.data[n] != obstacle::free;
    slot = std::make_unique<DistanceField>(make_field(blocked, box));
  }
  return *slot;
}

bool Environment::outside_tube_region(int region, const Vec3& p) const {
  return region_at(p) != region && !in_airway(p) && !within_tube_wall(p);
}

TubeBlock Environment::tube_block(int region, const Vec3& p) const {
  if (!tube_free(p)) return TubeBlock::obstacle;
  if (tube_rule_.region == TubeRegion::lobe && outside_tube_region(region, p)) return TubeBlock::region;
  return TubeBlock::none;
}

std::optional<Vec3> Environment::tube_leaves_region(int region, const Vec3& a, const Vec3& b) const {
  if (tube_rule_.region != TubeRegion::lobe) return std::nullopt;
  constexpr double kStep = 0.05;
  const double len = (b - a).norm();
  if (len < 1e-12) return std::nullopt;
  const Vec3 u = (b - a) / len;
  const DistanceField& inside = needle_field(region);  // 0 outside the region: a lower bound on leaving it
  const double h = grid().half_diagonal();
  for (double s = 0; s < len;) {
    // Every point within `deep` of this one has its nearest voxel centre in the region.
    const double deep = inside.lower_bound(a + s * u) - h;
    s = std::min(len, s + std::max(kStep, deep));
    const Vec3 p = a + s * u;
    if (outside_tube_region(region, p)) return p;
  }
  return std::nullopt;
}

double Environment::cost_density(CostKind kind, int region, const Vec3& p) const {
  switch (kind) {
    case CostKind::risk:
      return double(risk_at(p));
    case CostKind::clearance: {
      // Nearness to obstacles: 1 at the collision distance, falling to 0 five millimetres away.
      const double c = needle_clearance(region, p);
      return std::clamp(1.0 - c / 5.0, 0.0, 1.0);
    }
    case CostKind::length:
      return 1.0;
  }
  return 0;
}

std::string placement_problem(const Mask& lungs, const Mask& obstacles, const Vec3& t) {
  const Grid& g = lungs.grid;
  const Index3 q = g.nearest_index(t);
  if (!g.contains(q[0], q[1], q[2])) return "the target lies outside the volume (" + g.describe() + ")";
  if (lungs.at_world(t, 0) == 0) return "the target lies outside the lungs";
  const std::uint8_t o = obstacles.at_world(t, obstacle::outside_lung);
  if (o == obstacle::vessel) return "the target lies inside a large vessel";
  if (o == obstacle::airway) return "the target lies inside an airway";
  if (o == obstacle::fissure) return "the target lies on a fissure";
  return "";
}

std::string target_message(const std::string& id, const Vec3& t, const std::string& problem) {
  return "target " + id + " (" + std::to_string(t.x()) + ", " + std::to_string(t.y()) + ", " + std::to_string(t.z()) +
         ") LPS: " + problem;
}

std::vector<std::string> Environment::quick_target_problems(const Workspace& ws,
                                                            const std::vector<std::pair<std::string, Vec3>>& targets) {
  namespace a = artifacts;
  const Mask lungs = io::read_mask(ws(a::lungs));
  const Mask obstacles = io::read_mask_on_grid(ws(a::obstacles), lungs.grid);
  std::vector<std::string> out;
  for (const auto& [id, t] : targets) {
    const std::string p = placement_problem(lungs, obstacles, t);
    out.push_back(p.empty() ? p : target_message(id, t, p));
  }
  return out;
}

std::string Environment::target_problem(const Vec3& t, double margin) const {
  if (std::string p = placement_problem(lungs_, obstacles_, t); !p.empty()) return p;
  const int region = region_at(t);
  const double c = needle_field(region).lower_bound(t);
  if (c <= r_voxel() + margin) {
    return "the target lies " + std::to_string(c) + " mm from an obstacle of " + region_name(region) +
           ", within the collision distance " + std::to_string(r_voxel() + margin) + " mm";
  }
  return "";
}

}  // namespace lungplan::planner
