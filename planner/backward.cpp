#include "planner/backward.hpp"

#include <atomic>
#include <cmath>
#include <map>
#include <mutex>
#include <thread>

#include <ompl/base/PlannerTerminationCondition.h>
#include <ompl/util/RandomNumbers.h>

#include "core/error.hpp"
#include "planner/aims.hpp"
#include "planner/forest.hpp"
#include "planner/search.hpp"
#include "planner/shots.hpp"
#include "planner/sphere_index.hpp"
#include "planner/sweep.hpp"
#include "planner/verify.hpp"

namespace lungplan::planner {

namespace {

// One search thread: Algorithm 2's loop over the forest (planner/forest.hpp), with the strategies
// beyond the paper as units of their own, each switched by its parameter: aimed tubes and their
// straight needles (planner/aims.hpp, aim_tubes), shots (planner/shots.hpp, pr_shot) and the
// tube sweep (planner/sweep.hpp, tube_sweep).
class BackwardSearch final : public Search {
 public:
  BackwardSearch(const Environment& env, const PlanRequest& req, int region, const SearchSeed& seed, BestPlan& shared,
                 const SphereIndex& spheres)
      : f_(env, req, region, seed, shared, spheres),
        useful_(useful_cylinders(env, req.target)),
        cylinders_(env.reach(), useful_),
        aims_(req.settings.aim_tubes ? make_aim_points(f_, useful_) : AimPoints()),
        aimed_(f_, aims_),
        shots_(f_, aims_) {
    const auto& fd = env.needle_field(region);
    box_lo_ = fd.grid.to_world(0, 0, 0);
    box_hi_ = fd.grid.to_world(fd.grid.size[0] - 1, fd.grid.size[1] - 1, fd.grid.size[2] - 1);
    const Vec3 lo = box_lo_.cwiseMin(box_hi_), hi = box_lo_.cwiseMax(box_hi_);
    box_lo_ = lo, box_hi_ = hi;
  }

  void run(const ompl::base::PlannerTerminationCondition& ptc) override {
    // A target certified out of reach ends the planning at once, for every thread.
    if (certifies_) {
      certificate_ = reach_certificate(f_.env, f_.region, f_.req.target, f_.s.sweep_angle_deg);
      if (certificate_->certified) {
        f_.shared.stop.store(true);
        return;
      }
    }
    add_root();
    while (!ptc() && !f_.shared.stop.load(std::memory_order_relaxed)) {
      if (out_of_iterations(f_.s, f_.counters)) break;
      const long iterations = ++f_.counters.iterations;
      step();
      // The first search (so that one thread stays deterministic) sweeps the tubes once when the
      // trees have found nothing after a while: counted in iterations, not seconds.
      if (sweeps_ && iterations == f_.s.sweep_after_iterations && !std::isfinite(f_.shared.cost.load())) sweep(ptc);
    }
  }

  // The tube sweep's findings, when it ran to the end.
  const std::optional<SweepResult>& sweep_result() const { return sweep_; }

  // Whether this search runs the tube sweep (one of them does).
  void set_sweeps(bool on) { sweeps_ = on; }
  // Whether this search first checks the reach certificate (the first one does).
  void set_certifies(bool on) { certifies_ = on; }
  const std::optional<ReachCertificate>& certificate() const { return certificate_; }

  // How far from the target the needle trees got (mm).
  double extent() const { return f_.extent(); }
  Counters counters() const override {
    Counters c = f_.counters;
    c.nodes = long(f_.size());
    return c;
  }

 private:
  // Alg. 2, line 4-5: a new orientation of the needle at the target, the root of another tree.
  // With aiming, every other root instead points straight back at a point of B's axes from
  // which the tube's angle allows it, and a straight needle and tube along that line are tried.
  void add_root() {
    const bool aimed = !aims_.roots.empty() && f_.uniform() < 0.5;
    const AimPoint* aim = nullptr;
    Vec3 t;
    if (aimed) {
      aim = &aims_.points[aims_.roots[f_.pick(aims_.roots.size())]];
      t = (f_.req.target - aim->x).normalized();
    } else {
      t = f_.random_direction();
    }
    const int root = f_.add_root(t);
    if (aim) aimed_.straight_to_b(root, *aim);
  }

  // The tube sweep (planner/sweep.hpp) as a last resort: the first verified plan it finds is
  // offered; the trees go on growing after it, toward cheaper plans.
  void sweep(const ompl::base::PlannerTerminationCondition& ptc) {
    auto& counters = f_.counters;
    ++counters.sweeps;
    const auto t0 = std::chrono::steady_clock::now();
    SweepResult res = sweep_tubes(
        f_.env, f_.region, f_.kind, f_.req.target, f_.s.sweep_angle_deg,
        [&](const SweepCandidate& c) {
          ++counters.sweep_candidates;
          // Which part of the sweep made it (1 one piece, 2 two arcs, 3 the search over pieces).
          ++counters.sweep_candidates_part.at(std::size_t(c.part - 1));
          f_.shared.offer(f_.env, f_.req, c.needle, c.tube, c.cost, f_.elapsed_s(), counters);
          return std::isfinite(f_.shared.cost.load());
        },
        [&] { return ptc() || f_.shared.stop.load(std::memory_order_relaxed); });
    counters.sweep_ms = long(std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count());
    if (res.complete) sweep_ = std::move(res);
  }

  // Alg. 2, line 10: a point of the planning region -- within the needle's length of the target,
  // since no needle path reaches farther (the paper samples all of R^3).
  Vec3 sample_region() {
    const double reach = f_.env.robot().needle_max_length_mm;
    const Vec3& target = f_.req.target;
    const Vec3 lo = box_lo_.cwiseMax(target - Vec3::Constant(reach)),
               hi = box_hi_.cwiseMin(target + Vec3::Constant(reach));
    for (int tries = 0; tries < 1000; ++tries) {
      const Vec3 x(f_.uniform_real(lo.x(), hi.x()), f_.uniform_real(lo.y(), hi.y()), f_.uniform_real(lo.z(), hi.z()));
      if ((x - target).norm() <= reach && f_.env.region_at(x) == f_.region) return x;
    }
    return target;
  }

  void step() {
    const auto& s = f_.s;
    const double r = f_.uniform();
    if (r < s.pr_start) {  // Alg. 2, line 3
      add_root();
      return;
    }
    if (r < s.pr_start + s.pr_shot && shots_.any()) {
      shots_.shoot();
      return;
    }
    const bool biased = r > 1.0 - s.pr_bias && !cylinders_.empty();  // Alg. 2, line 6
    auto u01 = [this] { return f_.uniform(); };
    const Vec3 x = biased ? cylinders_.sample(u01) : sample_region();
    Arc arc;
    const int ni = f_.nearest(x, arc);
    if (ni < 0) {
      ++f_.counters.unreachable_samples;
      return;
    }
    if (biased && connect_to_b(ni, x)) return;
    const double len = std::min(s.step_mm, arc.length);
    if (f_.node(ni).dist + len > f_.env.robot().needle_max_length_mm) return;
    const Vec3 p = arc.point(len), t = -arc.tangent(len);
    arc.length = len;
    Extension how;  // Alg. 1, lines 5-10
    how.outside_region = &f_.counters.outside_region;
    how.collisions = &f_.counters.collisions;
    how.geometric = s.geometric_constraints;
    how.tube_only_in_p = true;
    const Extended e = f_.extend(ni, arc, p, t, how);
    if (e.tube_tried && !aims_.empty()) aimed_.from_node(e.node);
  }

  // Better than the paper: for a sample x in B, turn from the node as sharply as the needle may
  // until its tangent points at x, and try a tube from there straight to x.
  bool connect_to_b(int ni, const Vec3& x) {
    const Node n = f_.node(ni);
    const auto tts = turn_toward(n.p, -n.t, x, f_.r_min);
    const auto& robot = f_.env.robot();
    if (!tts || tts->straight > robot.tube_max_length_mm || tts->arc.length > f_.max_turn_mm()) return false;
    if (n.dist + tts->arc.length > robot.needle_max_length_mm) return false;
    // A turn of zero adds no node (and the target itself cannot start the needle).
    if (tts->arc.length < 1e-6) return false;
    ++f_.counters.b_connections;
    f_.connect_along(ni, tts->arc, f_.counters.connect);
    return true;
  }

  Forest f_;
  std::vector<bool> useful_;  // the cylinders of B that serve this target (before cylinders_)
  CylinderSampler cylinders_;
  AimPoints aims_;  // empty without aim_tubes: no aimed roots, turns or shots
  AimedTubes aimed_;
  Shots shots_;
  Vec3 box_lo_, box_hi_;
  bool sweeps_ = false;
  std::optional<SweepResult> sweep_;
  bool certifies_ = false;
  std::optional<ReachCertificate> certificate_;
};

class BackwardPlanner final : public Planner {
 public:
  explicit BackwardPlanner(const Environment& env) : Planner(env, PlannerKind::backward) {}

  // The spheres of B indexed before the clock starts, with the region's distance field.
  void setup() override {
    Planner::setup();
    spheres_ = std::make_unique<SphereIndex>(env_.reach());
  }

 protected:
  std::unique_ptr<Search> make_search(const SearchSeed& seed, BestPlan& best) override {
    if (!spheres_) throw_internal("the backward planner's solve() was called before its setup()");
    auto search = std::make_unique<BackwardSearch>(env_, req_, region_, seed, best, *spheres_);
    // The first search runs the tube sweep (in iterations, so that one thread stays deterministic).
    if (seed.index == 0) {
      search->set_sweeps(req_.settings.tube_sweep && req_.settings.aim_tubes);
      search->set_certifies(true);
    }
    return search;
  }

  // The reach certificate's account when it holds, the sweep's when it ran to the end, the trees'
  // otherwise.
  Miss explain_miss(const Counters& counters, const BestPlan& best) const override {
    if (const auto& c = search(0).certificate(); c && c->certified) return {MissReason::out_of_reach, c->explain(env_)};
    const auto& swept = search(0).sweep_result();
    if (!swept) return diagnose_miss(env_, req_.target, counters, extent(), best.last_violation);
    return {swept->reason(),
            swept->explain(env_) +
                (best.last_violation.empty() ? "" : "; a plan failed verification (" + best.last_violation + ")")};
  }

  void add_details(Plan& out, const BestPlan& best) const override {
    if (!best.found && !best.last_violation.empty()) out.details["last_violation"] = best.last_violation;
    out.details["tree_extent_mm"] = extent();
    if (const auto& c = search(0).certificate(); !best.found && c && c->certified)
      out.details["certificate"] = {
          {"out_of_reach", true},
          {"shortest_needle_mm", std::isfinite(c->shortest_needle_mm) ? json(c->shortest_needle_mm) : json(nullptr)},
          {"slack_mm", c->slack_mm},
          {"tips_near", c->tips_near},
          {"tubes", c->tubes},
          {"tubes_stopped_by_region", c->tubes_stopped_by_region}};
  }

 private:
  const BackwardSearch& search(std::size_t i) const { return static_cast<const BackwardSearch&>(*searches()[i]); }
  // How far from the target the needle trees got (mm), over every thread.
  double extent() const {
    double e = 0;
    for (std::size_t i = 0; i < searches().size(); ++i) e = std::max(e, search(i).extent());
    return e;
  }

  std::unique_ptr<SphereIndex> spheres_;
};

}  // namespace

std::unique_ptr<Planner> make_backward_planner(const Environment& env) {
  return std::make_unique<BackwardPlanner>(env);
}

}  // namespace lungplan::planner
