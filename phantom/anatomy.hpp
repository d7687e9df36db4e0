#pragma once
// The synthetic chest: analytic body, bones, mediastinum, two lungs in five lobes, and
// bronchial, arterial and venous trees grown by a space-filling branching model in the style
// of Kitaoka, Takaki and Suki (1999): each branch's region (a cloud of points filling its
// lobe) is split in two by a plane through the branch axis, perpendicular to the parent's
// branching plane; each daughter heads for the centroid of its half, its diameter follows the
// flow (region volume) it carries, d = d_parent * (V_child / V_parent)^(1/2.8). Coordinates
// are LPS millimetres with the origin at the centre of the thorax.
#include <cstdint>
#include <string>
#include <vector>

#include "core/grid.hpp"
#include "phantom/settings.hpp"

namespace lungplan::phantom {

enum Lobe : int { kNoLobe = 0, kRUL = 1, kRML = 2, kRLL = 3, kLUL = 4, kLLL = 5 };
const char* lobe_name(int lobe);

// Labels of the truth volume (truth/labels.nii.gz), documented in truth/labels.json.
enum Label : std::uint8_t {
  kAir = 0,
  kSoftTissue = 1,
  kBone = 2,
  kHeartVessels = 3,  // heart and mediastinal great vessels
  kFat = 4,
  kParenchymaRUL = 11,  // + lobe - 1
  kFissure = 16,
  kAirwayLumen = 20,
  kAirwayWall = 21,
  kLargeVessel = 30,  // pulmonary vessels of radius >= large_vessel_radius
  kSmallVessel = 31,
  kNodule = 40,
};
inline constexpr double kLargeVesselRadiusMm = 1.5;

struct Segment {  // a straight tube piece of a tree
  int id = 0;
  int parent = -1;
  int generation = 0;
  int lobe = kNoLobe;
  Vec3 a, b;          // from a (proximal) to b (distal)
  double radius = 0;  // lumen (airways) or vessel radius
  double wall = 0;    // airway wall thickness
};

struct Nodule {
  std::string id;
  Vec3 centre;
  double radius = 0;
  int lobe = kNoLobe;
  std::uint64_t shape_seed = 0;  // lobulation
};

struct Ellipsoid {
  Vec3 centre, semi;
  bool inside(const Vec3& p, double grow = 0) const;
};

struct LungShape {
  double cx, cy, ax, ay;  // axial ellipse
  double z_mid, z_apex;   // full ellipse below z_mid, tapering to the apex
  double z_base, dome;    // diaphragm: z >= z_base + dome * (1 - rho^2)
};

struct Plane {
  Vec3 point, normal;
  double side(const Vec3& p) const { return normal.dot(p - point); }
};

struct Anatomy {
  Grid grid;
  Settings settings;
  double min_airway_diameter = 0;
  LungShape right, left;
  Plane right_oblique, right_horizontal, left_oblique;
  Ellipsoid heart;
  std::vector<Segment> central_vessels;  // aorta, pulmonary trunk and arteries, veins to the atrium
  double body_ax = 145, body_ay = 105, body_cy = 5;
  std::vector<Segment> airways;
  std::vector<Segment> arteries;
  std::vector<Segment> veins;
  std::vector<Nodule> nodules;
  std::vector<std::vector<Vec3>> ribs;  // polylines
  double rib_radius = 4.0;
  struct Stats {
    int airway_branches = 0, airway_generations = 0;
    int artery_segments = 0, vein_segments = 0;
    int pruned_vessel_segments = 0;  // dropped because they would have touched an airway
  } stats;

  // Geometry queries used by both the generator and the renderer.
  bool in_lung(const Vec3& p, bool right_side) const;  // lung shape minus mediastinal organs
  int lobe_of(const Vec3& p) const;                    // 0 outside both lungs
  double body_rho(const Vec3& p) const;                // elliptical radius of the body outline, 1 = skin
};

Grid preset_grid(Preset preset);
Anatomy build_anatomy(const Settings& settings);

}  // namespace lungplan::phantom
