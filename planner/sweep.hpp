#pragma once
// The tube sweep (not in the paper): every piercing tube from B toward a target, on a lattice of
// bronchoscope tips (1 mm along B's axes) and tube directions (every `angle_step_deg` within
// theta_tube of the cylinder's axis), walked out of the airway while the tube rule holds (clear of
// vessels; under `lobe` in the target's region beyond the airway wall, clear of fissures). Each point
// where such a tube may end (inside the target's region, clear of the needle's obstacles) is a
// needle start; the shortest needle from it to the target with no obstacles at all
// (shortest_needle: the turn of the minimum radius then straight, or, for a target inside that
// turning circle, the turn away and the turn back) says whether it is within l_needle. For those
// that are, the planner's two
// one-piece needles (one arc tangent to the tube; the turn then straight) are checked against the
// obstacles. When none is free, needles of two arcs follow from the same ends (2 mm apart along a
// tube): a first turn of the minimum radius, in eight planes round the tube's axis, by the least
// angle after which a one-piece needle reaches the target and by two larger angles, then that
// one-piece needle. They serve targets inside the turning circle and ways round an obstacle.
// Last, a best-first search over needles of 5 mm pieces from those ends (straight, or of the
// minimum radius in sixteen planes), pruned by the shortest needle from each pose to the target,
// tries the needles with more bends, until no new pose within reach is left.
//
// It serves twice: as the backward planner's last resort for a target its trees have not reached
// (a plan the sweep finds is verified and offered like any other), and to say why a target was
// missed: no tube end within the needle's reach even in an empty lung is a much stronger reason
// than "no tube reached B", and the obstacle the needles ran into names what walls the target in.
#include <functional>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include "planner/environment.hpp"
#include "planner/kinematics.hpp"
#include "planner/search.hpp"

namespace lungplan::planner {

struct SweepCandidate {
  std::vector<Pose> needle;  // from the tube's end to the target
  TubeResult tube;
  double cost = 0;  // needle and tube (the planner's cost)
  // Which part of the sweep made it: 1 one-piece needles, 2 two arcs, 3 the search over pieces.
  int part = 1;
};

struct SweepResult {
  long tips = 0;                      // bronchoscope tips on B's axes
  long tubes = 0;                     // tube directions walked
  long tube_ends = 0;                 // points where a tube may end and the needle start
  long tubes_leaving_lung_first = 0;  // tubes the lobe rule stopped that would reach the region later
  long within_reach = 0;              // of those, with an obstacle-free needle of at most l_needle
  long two_arcs_only = 0;             // of those, with the target inside the needle's turning circle
  long needles_checked = 0;
  double shortest_needle_mm = INFINITY;    // the best obstacle-free bound over every tube end
  std::map<std::string, long> blocked_by;  // what the checked needles ran into
  bool complete = false;                   // the whole lattice was swept for one-piece needles (not stopped)
  long two_arc_starts = 0;                 // tube ends within reach that the needles of two arcs start from
  long two_arc_starts_tried = 0;           // of those, tried before the sweep stopped
  long two_arc_needles_checked = 0;
  std::map<std::string, long> two_arc_blocked_by;
  bool two_arcs_complete = false;  // every such tube end was tried
  long lattice_states = 0;         // poses the search over pieces took from its queue
  long lattice_needles_checked = 0;
  std::map<std::string, long> lattice_blocked_by;
  bool lattice_capped = false;    // it reached its cap of poses
  bool lattice_complete = false;  // it ran out of poses within reach (not stopped, not capped)
  // Words for a miss's reason, from the counts above.
  std::string explain(const Environment& env) const;
  // The kind of miss explain() gives an account of.
  MissReason reason() const;

 private:
  std::string walled_in() const;  // explain()'s account when tube ends are within reach
};

// The certificate that a target is out of reach, checked before any search: over every tube the
// sweep's lattice holds (bronchoscope tips 1 mm apart on B's useful axes, directions `angle_step_deg`
// apart in the piercing cone), with no obstacles at all, the shortest needle from any point of the
// tube inside the target's planning region `region` (where a needle starts) (shortest_needle, bounded between samples
// because L(x + s t) >= L(x) - s along a tube) is longer than l_needle by more than the lattice's resolution
// (`slack_mm`: a tip's spacing and the movement of a tube's end and the needle's start when its direction turns by one
// step). No tip within l_needle + l_tube of the target certifies it too (a straight line is the shortest needle).
struct ReachCertificate {
  bool certified = false;
  double shortest_needle_mm = INFINITY;  // the lower bound over every tube (finite when some tube was checked)
  double slack_mm = 0;
  long tips_near = 0;                // tips within l_needle + l_tube of the target
  long tubes = 0;                    // tube directions bounded
  long tubes_stopped_by_region = 0;  // of those walked, ended by the lobe rule (tube_region lobe)
  // The miss's account ("" unless certified).
  std::string explain(const Environment& env) const;
};
ReachCertificate reach_certificate(const Environment& env, int region, const Vec3& target, double angle_step_deg);

// Sweeps the lattice for `target` in planning region `region`. Every needle that is free of
// obstacles and whose tube, rechecked by extend_tube, reaches B is passed to `found`; the sweep
// stops when `found` returns true or `stop` does.
SweepResult sweep_tubes(const Environment& env, int region, CostKind kind, const Vec3& target, double angle_step_deg,
                        const std::function<bool(const SweepCandidate&)>& found, const std::function<bool()>& stop);

}  // namespace lungplan::planner
