#pragma once
// The pieces both planners share, so that their comparison is fair: needle arcs and their
// collision checks and cost, the piercing tube's extension into B, and the assembly of a plan.
#include <functional>
#include <optional>
#include <string>

#include "planner/environment.hpp"
#include "planner/kinematics.hpp"
#include "planner/plan.hpp"
#include "planner/settings.hpp"

namespace lungplan::planner {

CostKind cost_kind(const std::string& name);

// Collision and cost along an arc from s0 to s1, sampled at most `step` apart.
struct ArcCheck {
  bool free = false;
  double cost = 0;
};
ArcCheck check_arc(const Environment& env, int region, CostKind kind, const Arc& arc, double s0, double s1);

// The piercing tube backward from the needle's start pose: straight along -t in steps, free of
// large vessels and inside the lung until it enters the airway lumen, which it must not leave
// again, up to the tube's maximum length; success when a point lies in a cylinder of B with a
// piercing angle of at most theta_tube.
struct TubeResult {
  bool ok = false;
  int cylinder = -1;
  Vec3 base = Vec3::Zero();  // tube start (the bronchoscope's tip)
  double exterior_cost = 0;  // cost of the part outside the airway
  double outside_lung_mm = 0;  // length of it outside the lung mask and the airway wall
  std::string failure;       // "vessel", "outside lung", "left airway", "angle", "no B"
};
TubeResult extend_tube(const Environment& env, int region, CostKind kind, const Pose& needle_start, double z_step);

// Whether a point lies in the piercing region P (a superset test for attempting a tube).
bool in_p(const Environment& env, const Vec3& p);

// A complete plan from its parts: the needle as a list of poses from its start to the target.
Plan assemble(const Environment& env, const std::string& id, const Vec3& target, const std::vector<Pose>& needle,
              const TubeResult& tube);

// Uniform samples from the volume of B's cylinders.
class CylinderSampler {
 public:
  explicit CylinderSampler(const skeleton::Reach& reach);
  // Only the cylinders useful for a target (better than the paper's all of B): within reach of the
  // needle and the tube, and lying against lung parenchyma (not in the trachea's mediastinum,
  // where no tube can pierce into the lung).
  CylinderSampler(const Environment& env, const Vec3& target);
  template <class Rng>
  Vec3 sample(Rng& uniform01) const;
  bool empty() const { return cumulative_.empty() || cumulative_.back() <= 0; }

 private:
  const skeleton::Reach& reach_;
  std::vector<double> cumulative_;
};

template <class Rng>
Vec3 CylinderSampler::sample(Rng& u) const {
  const double pick = u() * cumulative_.back();
  const std::size_t i = std::size_t(std::lower_bound(cumulative_.begin(), cumulative_.end(), pick) - cumulative_.begin());
  const auto& c = reach_.b[std::min(i, reach_.b.size() - 1)];
  const double r = std::max(c.radius, 0.0);
  const double rad = r * std::sqrt(u()), ang = 2 * M_PI * u();
  const Vec3 a = perpendicular(c.direction), b = c.direction.cross(a);
  return c.start + u() * c.length * c.direction + rad * (std::cos(ang) * a + std::sin(ang) * b);
}

// Summary of a target's difficulty for a plan that was not found.
std::string diagnose_miss(const Environment& env, const Vec3& target, const json& counters);

}  // namespace lungplan::planner
