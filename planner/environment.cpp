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
  return double(at(i, j, k)) - (p - grid.to_world(i, j, k)).norm();
}

double DistanceField::upper_bound(const Vec3& p) const {
  const Vec3 c = grid.to_index(p);
  const auto i = std::int64_t(std::llround(c.x())), j = std::int64_t(std::llround(c.y())),
             k = std::int64_t(std::llround(c.z()));
  if (!grid.contains(i, j, k)) return INFINITY;
  return double(at(i, j, k)) + (p - grid.to_world(i, j, k)).norm();
}

DistanceField DistanceField::own(FloatVolume v) {
  auto held = std::make_shared<FloatVolume>(std::move(v));
  DistanceField f;
  f.grid = held->grid;
  f.dist = held->data.data();
  f.owner = std::move(held);
  return f;
}

namespace {

// The distance to the nearest obstacle voxel over a box (mm).
FloatVolume field_volume(const Mask& obstacle, const Box& box) {
  FloatVolume v = distance_transform(crop(obstacle, box), Feature::nonzero);
  v.grid = crop_grid(obstacle.grid, box);
  return v;
}

// The box of the tube's and the airways' fields: the lungs and 60 mm around them.
Box tube_box(const Mask& lungs) {
  const Grid& g = lungs.grid;
  Box box = bounding_box(lungs).grown(std::int64_t(std::ceil(60.0 / g.spacing.minCoeff())), g);
  if (box.empty()) throw_input("the workspace's lung mask is empty");
  return box;
}

// The tube's obstacles: large vessels and soft tissue no mask holds, and fissures when the rule
// blocks them.
Mask tube_obstacles(const Mask& vessels, const Mask& obstacles, bool fissures) {
  Mask blocked(vessels.grid, 0);
  for (std::size_t n = 0; n < blocked.data.size(); ++n)
    blocked.data[n] = vessels.data[n] != 0 || obstacles.data[n] == obstacle::unmasked_tissue ||
                      (fissures && obstacles.data[n] == obstacle::fissure);
  return blocked;
}

// A region's needle obstacles: everything outside it, and every obstacle in it.
Mask needle_obstacles(const Mask& lungs, const Mask& obstacles, int region) {
  Mask blocked(lungs.grid, 0);
  for (std::size_t n = 0; n < blocked.data.size(); ++n)
    blocked.data[n] = lungs.data[n] != region || obstacles.data[n] != obstacle::free;
  return blocked;
}

// Clears every voxel whose centre lies within radius_mm of p.
void clear_ball(Mask& m, const Vec3& p, double radius_mm) {
  const Grid& g = m.grid;
  const Vec3 c = g.to_index(p);
  std::int64_t lo[3], hi[3];
  for (int d = 0; d < 3; ++d) {
    const double r = radius_mm / g.spacing[d] + 1;
    lo[d] = std::max<std::int64_t>(0, std::int64_t(std::floor(c[d] - r)));
    hi[d] = std::min<std::int64_t>(g.size[d] - 1, std::int64_t(std::ceil(c[d] + r)));
  }
  for (std::int64_t k = lo[2]; k <= hi[2]; ++k)
    for (std::int64_t j = lo[1]; j <= hi[1]; ++j)
      for (std::int64_t i = lo[0]; i <= hi[0]; ++i)
        if ((g.to_world(i, j, k) - p).squaredNorm() <= radius_mm * radius_mm) m(i, j, k) = 0;
}

// The box of a region's needle field: the region's, grown so that its outside surrounds it.
Box needle_box(const Mask& lungs, int region) { return bounding_box(lungs, std::uint8_t(region)).grown(3, lungs.grid); }

// A stored field, when the file holds the field of that box; nullopt otherwise (it is built).
std::optional<DistanceField> stored_field(const std::filesystem::path& file, const Grid& expected) {
  auto mapped = io::map_float(file);
  if (!mapped || !mapped->grid.same_as(expected, 1e-3, 1e-5)) return std::nullopt;
  DistanceField f;
  f.grid = expected;  // the grid the computation would give, to the last bit
  f.dist = mapped->data;
  f.owner = std::move(mapped->owner);
  return f;
}

// The risk map: the reach stage's crop where it lies on the lungs' grid, else the segmentation's.
RiskMap read_risk(const Workspace& ws, const Grid& g, bool& mapped) {
  namespace a = artifacts;
  if (auto m = io::map_float(ws(a::field_risk))) {
    const Vec3 at = g.to_index(m->grid.origin);
    Box b;
    for (int c = 0; c < 3; ++c) {
      b.lo[c] = std::int64_t(std::lround(at[c]));
      b.hi[c] = b.lo[c] + m->grid.size[c] - 1;
    }
    const bool inside = b.lo[0] >= 0 && b.lo[1] >= 0 && b.lo[2] >= 0 && b.hi[0] < g.size[0] && b.hi[1] < g.size[1] &&
                        b.hi[2] < g.size[2];
    if (inside && crop_grid(g, b).same_as(m->grid, 1e-3, 1e-5)) {
      mapped = true;
      return {g, b, m->data, std::move(m->owner)};
    }
  }
  auto whole = std::make_shared<FloatVolume>(io::read_float(ws(a::risk)));
  if (!whole->grid.same_as(g)) throw_input("'" + ws(a::risk).string() + "' is not on the lungs' grid");
  mapped = false;
  return {g, Box{{0, 0, 0}, {g.size[0] - 1, g.size[1] - 1, g.size[2] - 1}}, whole->data.data(), whole};
}

}  // namespace

float RiskMap::at_world(const Vec3& p) const {
  const Index3 n = grid.nearest_index(p);
  if (!grid.contains(n[0], n[1], n[2])) return 0.0f;
  const std::int64_t i = n[0] - box.lo[0], j = n[1] - box.lo[1], k = n[2] - box.lo[2];
  const std::int64_t nx = box.hi[0] - box.lo[0] + 1, ny = box.hi[1] - box.lo[1] + 1, nz = box.hi[2] - box.lo[2] + 1;
  if (i < 0 || j < 0 || k < 0 || i >= nx || j >= ny || k >= nz) return 0.0f;
  return data[std::size_t(i + nx * (j + ny * k))];
}

DistanceField Environment::stored_or_built(const std::filesystem::path& file, const Box& box,
                                           const std::function<Mask()>& obstacle) const {
  if (auto f = file.empty() ? std::nullopt : stored_field(file, crop_grid(grid(), box))) {
    ++*fields_mapped_;
    return std::move(*f);
  }
  return DistanceField::own(field_volume(obstacle(), box));
}

DistanceField make_field(const Mask& obstacle, const Box& box) {
  return DistanceField::own(field_volume(obstacle, box));
}

std::vector<std::string> Environment::write_fields(const Workspace& ws, const Mask& airways,
                                                   const std::filesystem::path& root, const Provenance& provenance) {
  namespace a = artifacts;
  const Mask lungs = io::read_mask(ws(a::lungs));
  const Grid& g = lungs.grid;
  const Mask obstacles = io::read_mask_on_grid(ws(a::obstacles), g);
  std::vector<std::string> files;
  const auto put = [&](const std::string& name, const FloatVolume& v) {
    io::write(root / name, v, provenance);
    files.push_back(name);
  };
  const Box box = tube_box(lungs);
  {
    const Mask vessels = io::read_mask_on_grid(ws(a::vessels), g);
    put(std::string(a::field_tube_vessels.name), field_volume(tube_obstacles(vessels, obstacles, false), box));
    put(std::string(a::field_tube_vessels_fissures.name), field_volume(tube_obstacles(vessels, obstacles, true), box));
  }
  {
    Mask resampled;  // only when the airway mask is not on the lungs' grid
    const Mask& on_grid =
        airways.grid.same_as(g) ? airways : (resampled = io::resample_to_grid(airways, g, ws(a::airways).string()));
    put(std::string(a::field_airways.name), field_volume(on_grid, box));
  }
  std::uint8_t top = 0;
  for (const auto v : lungs.data) top = std::max(top, v);
  for (int region = 1; region <= top; ++region) {
    const Box region_box = needle_box(lungs, region);
    if (region_box.empty()) continue;
    put(a::needle_field_name(region), field_volume(needle_obstacles(lungs, obstacles, region), region_box));
  }
  {
    const FloatVolume risk = io::read_float(ws(a::risk));
    // A map without risk keeps its first voxel, so that the file is a volume.
    const Box nonzero = bounding_box(risk);
    if (risk.grid.same_as(g))
      put(std::string(a::field_risk.name), crop(risk, nonzero.empty() ? Box{{0, 0, 0}, {0, 0, 0}} : nonzero));
  }
  return files;
}

Environment::PlacementMasks Environment::read_placement(const Workspace& ws) {
  namespace a = artifacts;
  PlacementMasks m;
  m.lungs = io::read_mask(ws(a::lungs));
  m.obstacles = io::read_mask_on_grid(ws(a::obstacles), m.lungs.grid);
  return m;
}

EnvironmentInputs Environment::read(const Workspace& ws, PlacementMasks* preloaded) {
  namespace a = artifacts;
  EnvironmentInputs in;
  PlacementMasks placement = preloaded ? std::move(*preloaded) : read_placement(ws);
  in.lungs = std::move(placement.lungs);
  in.obstacles = std::move(placement.obstacles);
  const Grid& g = in.lungs.grid;
  in.airways = io::read_mask_on_grid(ws(a::airways), g);
  in.vessels = io::read_mask_on_grid(ws(a::vessels), g);
  in.risk = read_risk(ws, g, in.risk_mapped);
  in.tree = Tree::read(ws(a::airway_tree));
  in.reach = skeleton::Reach::read(ws(a::reach));
  if (stdfs::exists(ws(a::label_names)))
    in.region_names = read_json_file(ws(a::label_names)).value("lungs", json::object());
  in.stored_fields = ws;
  return in;
}

std::optional<CtCheckInputs> Environment::ct_check() const {
  if (!ct_) return std::nullopt;
  CtCheckInputs c;
  c.ct = ct_.get();
  c.tissue = tissue_;
  c.airways = &airways_;
  c.lungs = &lungs_;
  c.airway_wall_mm = tube_rule_.airway_wall_mm;
  c.needle_radius_mm = 0.5 * robot_.needle_diameter_mm;
  c.tube_radius_mm = 0.5 * robot_.tube_diameter_mm;
  c.margin_mm = margin_mm_;
  c.blocks = ct_blocks_.get();
  return c;
}

Environment::Environment(EnvironmentInputs in, const RobotSettings& robot, const TubeRule& tube_rule,
                         std::optional<NeedleStart> start)
    : robot_(robot),
      lungs_(std::move(in.lungs)),
      airways_(std::move(in.airways)),
      vessels_(std::move(in.vessels)),
      obstacles_(std::move(in.obstacles)),
      ct_(std::move(in.ct)),
      margin_mm_(in.clearance_margin_mm),
      risk_(std::move(in.risk)),
      risk_mapped_(in.risk_mapped),
      tree_(std::move(in.tree)),
      reach_(std::move(in.reach)),
      ws_(std::move(in.stored_fields)),
      tube_rule_(tube_rule),
      region_names_(std::move(in.region_names)) {
  namespace a = artifacts;
  if (start) needle_start_ = start->pose, start_waived_mm_ = start->waived_mm;
  if (ct_) {
    tissue_ = tissue_stats_on(*ct_, lungs_, obstacles_, vessels_);
    ct_blocks_ = CtBlocks::build(*ct_, tissue_.threshold_hu, lungs_);
  }
  if (risk_.data == nullptr) {  // no risk map given: zero everywhere
    const Box one{{0, 0, 0}, {0, 0, 0}};
    auto zero = std::make_shared<FloatVolume>(crop_grid(lungs_.grid, one), 0.0f);
    risk_ = {lungs_.grid, one, zero->data.data(), zero};
  }
  // The tube's obstacles: large vessels (and fissures), anywhere near the lungs; mapped from the
  // reach stage's files where they are there and of this box, built otherwise.
  const bool stored = !ws_.root().empty();
  const Box box = tube_box(lungs_);
  const bool fissures = tube_rule.fissures_blocked();
  tube_field_ =
      stored_or_built(stored ? ws_(fissures ? a::field_tube_vessels_fissures : a::field_tube_vessels) : stdfs::path(),
                      box, [&] { return tube_obstacles(vessels_, obstacles_, fissures); });
  airways_field_ =
      stored_or_built(stored ? ws_(a::field_airways) : stdfs::path(), box, [&] { return airways_.clone(); });
  lumen_ = skeleton::LumenField::build(airways_);
}

std::string Environment::region_name(int label) const {
  const std::string key = std::to_string(label);
  return region_names_.contains(key) ? region_names_[key].get<std::string>() : "region " + key;
}

const DistanceField& Environment::needle_field(int region) const {
  if (region < 0 || region > 255) throw_internal("needle field asked for region " + std::to_string(region));
  FieldSlot& slot = (*needle_fields_)[std::size_t(region)];
  std::call_once(slot.once, [&] {
    // An environment not loaded from a workspace has no stored fields to look for, nor has one
    // with obstacles waived round a needle's start.
    const auto file = ws_.root().empty() || needle_start_
                          ? std::filesystem::path()
                          : ws_.folder(artifacts::reach_dir) / artifacts::needle_field_name(region);
    slot.field = std::make_unique<const DistanceField>(stored_or_built(file, needle_box(lungs_, region), [&] {
      Mask blocked = needle_obstacles(lungs_, obstacles_, region);
      if (needle_start_) clear_ball(blocked, needle_start_->p, start_waived_mm_);
      return blocked;
    }));
  });
  return *slot.field;
}

double Environment::nearest_needle_obstacle(int region, const Vec3& p, double radius) const {
  const Grid& g = lungs_.grid;
  const Vec3 c = g.to_index(p);
  std::int64_t lo[3], hi[3];
  for (int d = 0; d < 3; ++d) {
    const auto reach = std::int64_t(std::ceil(radius / g.spacing[d])) + 1, mid = std::int64_t(std::llround(c[d]));
    lo[d] = mid - reach, hi[d] = mid + reach;
  }
  const double waived2 = needle_start_ ? start_waived_mm_ * start_waived_mm_ : -1.0;
  double best = radius + 1.0;
  for (std::int64_t k = lo[2]; k <= hi[2]; ++k)
    for (std::int64_t j = lo[1]; j <= hi[1]; ++j)
      for (std::int64_t i = lo[0]; i <= hi[0]; ++i) {
        const Vec3 w = g.to_world(i, j, k);
        const double d2 = (w - p).squaredNorm();
        if (d2 >= best * best) continue;
        if (g.contains(i, j, k)) {
          const std::size_t n = g.linear(i, j, k);
          if (lungs_.data[n] == region && obstacles_.data[n] == obstacle::free) continue;
          if (waived2 >= 0 && (w - needle_start_->p).squaredNorm() <= waived2) continue;
        }
        best = std::sqrt(d2);
      }
  return best;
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
    case CostKind::margin:  // the risk along the path; the margin weighs the whole plan (BestPlan::offer)
    case CostKind::robust:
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
  if (o == obstacle::unmasked_tissue) return "the target lies in soft tissue the CT shows and no mask holds";
  return "";
}

std::string target_message(const std::string& id, const Vec3& t, const std::string& problem) {
  return "target " + id + " (" + std::to_string(t.x()) + ", " + std::to_string(t.y()) + ", " + std::to_string(t.z()) +
         ") LPS: " + problem;
}

std::vector<std::string> Environment::quick_target_problems(const PlacementMasks& masks,
                                                            const std::vector<Target>& targets) {
  std::vector<std::string> out;
  for (const auto& t : targets) {
    const std::string p = placement_problem(masks.lungs, masks.obstacles, t.lps);
    out.push_back(p.empty() ? p : target_message(t.id, t.lps, p));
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
