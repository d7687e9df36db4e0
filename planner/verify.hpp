#pragma once
// lungplan-verify: re-checks a plan against the masks with its own dense sampling (0.1 mm),
// not the planner's code path: no distance transform, the obstacle voxels themselves.
//  - the needle: length, curvature (never sharper than the minimum radius), every point clear of
//    airways, large vessels, fissures and everything outside the target's region by r_voxel
//    (Eq. 1), ending at the target;
//  - the tube: straight, length, piercing angle against the bronchoscope's tip, free of large
//    vessels (as the paper checks it), leaving the airway once and never coming back; under the
//    lobe rule (the plan's, or the verifier's own, which is `lobe` unless told otherwise) every
//    point outside the lumen inside the target's region or within the airway wall, and clear of
//    the fissures (of fissures too under `vessels` when the plan says the tube avoids them);
//  - the joints: bronchoscope tip = tube start, tube end = needle start, tangent there;
//  - the bronchoscope: every pose inside B.
#include <string>
#include <vector>

#include "core/json.hpp"
#include "core/robot.hpp"
#include "core/volume.hpp"
#include "planner/ct_check.hpp"
#include "planner/plan.hpp"
#include "skeleton/reach.hpp"

namespace lungplan::planner {

struct VerifyInputs {
  const Mask* lungs;
  const Mask* airways;
  const Mask* vessels;
  const Mask* obstacles;
  const skeleton::Reach* reach;
  RobotSettings robot;
  // The rule every plan must meet whatever it says of itself: the stricter of this and the plan's
  // own rule is enforced, with this wall thickness.
  TubeRegion tube_region = TubeRegion::lobe;
  double airway_wall_mm = kDefaultAirwayWallMm;
  // Also measure how deep the needle runs inside each kind of obstacle and the tube inside large
  // vessels (measures "needle_in", "tube_in_vessel_mm"): lungplan-verify's, not the planner's.
  bool depths = false;
  // The plan's paths in the CT itself (planner/ct_check.hpp), for plans made from a CT; none: skipped.
  const CtCheckInputs* ct = nullptr;
};

struct Verdict {
  bool ok = true;
  std::vector<std::string> violations;
  json measures = json::object();
};

Verdict verify(const Plan& plan, const VerifyInputs& in);

// A plan's robustness margin (details.margin, planner/margin.hpp) checked against its witnesses:
// for each error it claims, every level up to the claim needs, in each direction, a witness that
// starts where the error puts the needle's start (recomputed from the plan) and that passes the
// checks above as a needle-only plan (length, curvature, clearance, region, ending at the target).
struct MarginVerdict {
  bool claimed = false;                 // the plan has a margin
  bool witnessed = false;               // and witnesses for it: without, the margin is unverified, not a number
  json verified = json::object();       // per error ("base_mm", ...): what its valid witnesses support
  std::vector<std::string> violations;  // claims beyond that, each with the first witness missing or failing
  std::string summary() const;          // "base 2 mm, direction 3 deg, ..." or "unverified (no witnesses)"
};
MarginVerdict verify_margin(const Plan& plan, const VerifyInputs& in);

class Environment;
// The same checks on an environment's masks.
Verdict verify_in_env(const Environment& env, const Plan& plan);

}  // namespace lungplan::planner
