#pragma once
// The pieces both planners share, so that their comparison is fair: needle arcs and their
// collision checks and cost, the piercing tube's extension into B, and the assembly of a plan.
#include <array>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <functional>
#include <map>
#include <mutex>
#include <optional>
#include <string>

#include "planner/counters.hpp"
#include "planner/environment.hpp"
#include "planner/kinematics.hpp"
#include "planner/margin.hpp"
#include "planner/plan.hpp"
#include "planner/planner.hpp"
#include "planner/settings.hpp"

namespace lungplan::planner {

// Collision and cost along an arc from s0 to s1, sampled at most `step` apart; with `nearest`,
// the least lower bound of the needle's distance field over the samples goes there too.
struct ArcCheck {
  bool free = false;
  double cost = 0;
  double free_to = 0;  // arc length up to the last free sample
};
ArcCheck check_arc(const Environment& env, int region, CostKind kind, const Arc& arc, double s0, double s1,
                   double* nearest = nullptr);

// The piercing tube backward from the needle's start pose: straight along -t in steps, free of
// the tube's obstacles and, under the lobe rule, inside the target's region (or the airway wall)
// until it enters the airway lumen, which it must not leave again, up to the tube's maximum
// length; success when a point lies in a cylinder of B with a piercing angle of at most theta_tube.
struct TubeResult {
  bool ok = false;
  int cylinder = -1;
  Vec3 base = Vec3::Zero();  // tube start (the bronchoscope's tip)
  double exterior_cost = 0;  // cost of the part outside the airway
  TubeFailure failure = TubeFailure::no_b;
};
TubeResult extend_tube(const Environment& env, int region, CostKind kind, const Pose& needle_start, double z_step);

// The first point of segment a-b inside cylinder c, if any (exact, not sampled).
std::optional<Vec3> segment_in_cylinder(const skeleton::Cylinder& c, const Vec3& a, const Vec3& b);

// Whether a point lies in the piercing region P (a superset test for attempting a tube).
bool in_p(const Environment& env, const Vec3& p);

// A complete plan from its parts: the needle as a list of poses from its start to the target.
Plan assemble(const Environment& env, const std::string& id, const Vec3& target, const std::vector<Pose>& needle,
              const TubeResult& tube);

// A needle-only plan (planner/needle.hpp): the needle alone, from the environment's needle start.
Plan assemble_needle_only(const Environment& env, const std::string& id, const Vec3& target,
                          const std::vector<Pose>& needle);

// Whether a search thread has used up planner.iteration_limit (0: no limit).
inline bool out_of_iterations(const Settings& s, const Counters& c) {
  return s.iteration_limit > 0 && c.iterations >= s.iteration_limit;
}

// The cheapest plan so far, shared by the threads of one planner call (backward or forward).
struct BestPlan {
  std::atomic<double> cost{INFINITY};
  bool margin_weighted = false;  // planner.cost margin: `cost` is weighted by the plan's margin
  // The raw cost (the integral along the path) a candidate must stay under to have a chance: the
  // best plan's cost or, under the margin cost, the most that the largest margin could weigh down
  // to it. The searches prune by this.
  // With the local optimisation the searches prune by the best plan they found themselves (before
  // polishing), so that they search as they would without it and the polish only adds plans.
  double bound() const {
    const double c = (polishing ? search_cost : cost).load(std::memory_order_relaxed);
    return margin_weighted ? c / kMarginWeightFloor - 1 : c;
  }
  bool polishing = false;                     // planner.local_optimisation
  std::atomic<double> search_cost{INFINITY};  // with it, the cheapest verified plan a search offered
  std::atomic<bool> stop{false};
  std::mutex mutex;
  Plan plan;
  bool found = false;
  double first_time = 0;
  std::vector<HistoryPoint> history;
  std::string last_violation;
  // The planning's own stop (its termination condition), for the local optimisation.
  std::function<bool()> out_of_time;
  // When the planning started, for the times of plans kept after a local optimisation.
  std::chrono::steady_clock::time_point started = std::chrono::steady_clock::now();
  // A candidate at `now` s: assembled and verified by the independent checker, and kept when it
  // is still the cheapest. Counts plans or plans_failing_verification; with first_only, a
  // kept plan stops every thread. With planner.local_optimisation, a kept plan is then polished
  // (planner/polish.hpp, outside the lock) and the polished plan offered in turn.
  void offer(const Environment& env, const PlanRequest& req, const std::vector<Pose>& needle, const TubeResult& tube,
             double candidate_cost, double now, Counters& counters);

 private:
  // offer's kept-or-not, under the lock. A search's candidate (`polished` false) that is the
  // cheapest the searches found is verified and, when polishing, true is returned for it to be
  // polished even when a polished plan is cheaper; a polished one (`polished` true) is kept when
  // it is the cheapest of all, or as cheap and clearer; `extra` goes into a kept plan's details.
  bool consider(const Environment& env, const PlanRequest& req, const std::vector<Pose>& needle, const TubeResult& tube,
                double candidate_cost, double now, Counters& counters, bool polished = false,
                const json& extra = nullptr);
};

// The cylinders of B useful for a target: within reach of the needle and the tube, and lying
// against lung parenchyma (not in the trachea's mediastinum, where no tube can pierce into the
// lung). One flag per cylinder of B.
std::vector<bool> useful_cylinders(const Environment& env, const Vec3& target);

// Uniform samples from the volume of B's cylinders.
class CylinderSampler {
 public:
  // From all of B, or only from the cylinders flagged in `only` (one flag per cylinder; the
  // backward planner passes useful_cylinders, better than the paper's all of B).
  explicit CylinderSampler(const skeleton::Reach& reach, const std::vector<bool>& only = {});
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
  const std::size_t i =
      std::size_t(std::lower_bound(cumulative_.begin(), cumulative_.end(), pick) - cumulative_.begin());
  const auto& c = reach_.b[std::min(i, reach_.b.size() - 1)];
  const double r = std::max(c.radius, 0.0);
  const double rad = r * std::sqrt(u()), ang = 2 * M_PI * u();
  const Vec3 a = perpendicular(c.direction), b = c.direction.cross(a);
  return c.start + u() * c.length * c.direction + rad * (std::cos(ang) * a + std::sin(ang) * b);
}

// Tree nodes bucketed in a uniform grid of cells around a centre, for "the node that reaches x
// along the shortest arc": cells are visited in rings of growing Chebyshev distance and the search
// stops once a ring lies farther than the best arc so far (an arc is never shorter than its
// chord). It returns what a scan over every node returns, in far less time once trees are large.
class PointGrid {
 public:
  PointGrid(const Vec3& centre, double half_width, double cell);
  void insert(int id, const Vec3& p);
  void clear();
  // Calls visit(id, distance from x) for nodes in rings of cells around x while the ring's lower
  // bound on the distance is below bound(), re-read after each ring (the caller lowers it as it
  // finds better nodes); stops as soon as every node has been visited.
  template <class Visit, class Bound>
  void search(const Vec3& x, Visit visit, Bound bound) const;

 private:
  struct Entry {
    Vec3 p;
    int id;
  };
  std::array<int, 3> cell_of(const Vec3& p) const;
  std::size_t index(int x, int y, int z) const {
    return (std::size_t(z) * std::size_t(n_) + std::size_t(y)) * std::size_t(n_) + std::size_t(x);
  }
  bool occupied(std::size_t c) const { return (occupied_[c >> 6] >> (c & 63)) & 1u; }
  Vec3 lo_;
  double cell_;
  int n_;
  std::vector<std::vector<Entry>> cells_;  // positions kept with the ids: no lookups to test distance
  std::vector<std::uint64_t> occupied_;    // one bit per cell: empty cells cost a bit test
  // While the tree is small, a scan of every node beats walking rings of empty cells.
  static constexpr std::size_t kScanBelow = 4096;
  std::vector<Entry> first_;  // the first kScanBelow nodes, in insertion order
  std::size_t count_ = 0;
};

template <class Visit, class Bound>
void PointGrid::search(const Vec3& x, Visit visit, Bound bound) const {
  if (count_ == 0) return;
  const auto c = cell_of(x);
  if (count_ <= kScanBelow) {
    for (const Entry& e : first_) visit(e.id, (x - e.p).norm());
    return;
  }
  std::size_t seen = 0;
  const auto visit_cell = [&](std::size_t ci) {
    if (!occupied(ci)) return;
    for (const Entry& e : cells_[ci]) visit(e.id, (x - e.p).norm());
    seen += cells_[ci].size();
  };
  for (int r = 0; r < n_ && seen < count_; ++r) {
    if (r > 0 && double(r - 1) * cell_ >= bound()) return;
    const int z0 = std::max(0, c[2] - r), z1 = std::min(n_ - 1, c[2] + r);
    const int y0 = std::max(0, c[1] - r), y1 = std::min(n_ - 1, c[1] + r);
    const int x0 = std::max(0, c[0] - r), x1 = std::min(n_ - 1, c[0] + r);
    for (int z = z0; z <= z1; ++z)
      for (int y = y0; y <= y1; ++y) {
        if (std::abs(z - c[2]) == r || std::abs(y - c[1]) == r) {
          for (int xi = x0; xi <= x1; ++xi) visit_cell(index(xi, y, z));
        } else {
          if (c[0] - r >= 0) visit_cell(index(c[0] - r, y, z));
          if (r > 0 && c[0] + r < n_) visit_cell(index(c[0] + r, y, z));
        }
      }
  }
}

// Summary of a target's difficulty for a plan that was not found; tree_extent_mm is how far
// from the target the needle trees got; last_violation, the verifier's objection to the last
// candidate it rejected, if any.
// What the bronchoscope's bend keeps the tip out of near a target, for a miss's reason: the pieces
// of B it excludes (reach.json's bend_excluded) within the needle's and the tube's reach, the
// nearest and why; "" when none is that near.
std::string bend_note(const Environment& env, const Vec3& target);

Miss diagnose_miss(const Environment& env, const Vec3& target, const Counters& counters, double tree_extent_mm,
                   const std::string& last_violation = "");

}  // namespace lungplan::planner
