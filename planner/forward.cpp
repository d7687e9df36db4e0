#include "planner/forward.hpp"

#include <atomic>
#include <chrono>
#include <cmath>
#include <map>
#include <mutex>
#include <thread>

#include <ompl/base/PlannerTerminationCondition.h>
#include <ompl/util/RandomNumbers.h>

#include "core/error.hpp"
#include "planner/search.hpp"
#include "planner/verify.hpp"

namespace lungplan::planner {

NeedleTree::NeedleTree(const Environment& env, const PlanRequest& req, int region, ompl::RNG& rng, BestPlan& best,
                       Counters& counters, std::chrono::steady_clock::time_point start)
    : env_(env),
      req_(req),
      s_(req.settings),
      region_(region),
      rng_(rng),
      best_(best),
      counters_(counters),
      kind_(req.settings.cost),
      r_min_(env.robot().needle_min_radius_mm),
      start_(start) {}

Vec3 NeedleTree::sample_workspace(const Pose& tip) {
  const double reach = env_.robot().needle_max_length_mm;
  for (int tries = 0; tries < 200; ++tries) {
    Vec3 v(rng_.gaussian01(), rng_.gaussian01(), rng_.gaussian01());
    v = v.normalized() * reach * std::cbrt(rng_.uniform01());
    const Vec3 x = tip.p + v;
    if (env_.region_at(x) == region_ && in_funnel(tip.p, tip.t, x, r_min_)) return x;
  }
  return req_.target;
}

void NeedleTree::grow(const ompl::base::PlannerTerminationCondition& ptc, const TubeResult& tube, const Pose& tip) {
  std::vector<Node> nodes{{tip.p, tip.t, -1, 0, tube.exterior_cost, Arc{}}};
  PointGrid grid(tip.p, env_.robot().needle_max_length_mm + 1.0, std::clamp(s_.step_mm, 4.0, 12.0));
  grid.insert(0, tip.p);
  const auto give_up = std::chrono::steady_clock::now() + std::chrono::duration<double>(s_.forward_start_timeout);
  const double max_len = env_.robot().needle_max_length_mm;
  while (!ptc() && !best_.stop.load() && !out_of_iterations(s_, counters_) &&
         std::chrono::steady_clock::now() < give_up) {
    ++counters_.iterations;
    const bool goal = rng_.uniform01() < s_.pr_bias;
    const Vec3 x = goal ? req_.target : sample_workspace(tip);
    int ni = -1;
    Arc arc;
    double best_len = INFINITY;
    const double bound = best_.bound();
    grid.search(
        x,
        [&](int i, double d) {
          const Node& n = nodes[std::size_t(i)];
          if (d > best_len || n.cost >= bound) return;
          const auto a = arc_through(n.p, n.t, x, r_min_);
          if (!a || a->length > best_len || (a->length == best_len && i > ni) ||
              n.dist + std::min(a->length, s_.step_mm) > max_len)
            return;
          best_len = a->length;
          ni = i;
          arc = *a;
        },
        [&] { return best_len; });
    if (ni < 0) continue;
    const Node n = nodes[std::size_t(ni)];
    const bool reaches = goal && arc.length <= s_.step_mm;
    const double len = std::min(s_.step_mm, arc.length);
    const ArcCheck chk = check_arc(env_, region_, kind_, arc, 0.0, len);
    if (!chk.free) {
      ++counters_.collisions;
      continue;
    }
    Node q{arc.point(len), arc.tangent(len), ni, n.dist + len, n.cost + chk.cost, arc};
    q.arc.length = len;
    if (reaches) q.p = req_.target;
    nodes.push_back(q);
    grid.insert(int(nodes.size()) - 1, q.p);
    if (reaches) record(nodes, int(nodes.size()) - 1, tube);
  }
  counters_.nodes += long(nodes.size());
}

void NeedleTree::record(const std::vector<Node>& nodes, int last, const TubeResult& tube) {
  std::vector<Pose> needle;
  for (int i = last; i >= 0; i = nodes[std::size_t(i)].parent) {
    const Node& c = nodes[std::size_t(i)];
    if (c.parent < 0) {
      needle.push_back({c.p, c.t});
      break;
    }
    const auto samples = pose_samples(c.arc.length);
    for (auto s = samples.rbegin(); s != samples.rend(); ++s) needle.push_back({c.arc.point(*s), c.arc.tangent(*s)});
  }
  std::reverse(needle.begin(), needle.end());
  const double cost = nodes[std::size_t(last)].cost;
  const double now = std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count();
  best_.offer(env_, req_, needle, tube, cost, now, counters_);
}

namespace {

class ForwardSearch final : public Search {
 public:
  ForwardSearch(const Environment& env, const PlanRequest& req, int region, const SearchSeed& seed, BestPlan& best)
      : env_(env),
        s_(req.settings),
        region_(region),
        rng_(seed.seed),
        best_(best),
        cylinders_(env.reach()),
        kind_(req.settings.cost),
        tree_(env, req, region, rng_, best, counters_, seed.start) {}

  void run(const ompl::base::PlannerTerminationCondition& ptc) override {
    if (cylinders_.empty()) return;
    while (!ptc() && !best_.stop.load() && !out_of_iterations(s_, counters_)) {
      TubeResult tube;
      Pose tip;
      if (!sample_start(tube, tip)) continue;
      ++counters_.starts;
      tree_.grow(ptc, tube, tip);
    }
  }

  Counters counters() const override { return counters_; }

 private:
  double u() { return rng_.uniform01(); }

  // A bronchoscope tip in B and a tube from it within the piercing angle, validated by the same
  // tube check the backward planner uses.
  bool sample_start(TubeResult& tube, Pose& tip) {
    ++counters_.start_samples;
    auto u01 = [this] { return u(); };
    const Vec3 base = cylinders_.sample(u01);
    int c = -1;
    const auto& b = env_.reach().b;
    for (std::size_t i = 0; i < b.size() && c < 0; ++i)
      if (skeleton::inside(b[i], base)) c = int(i);
    if (c < 0) return false;
    const double theta = env_.robot().tube_max_angle_deg * M_PI / 180.0;
    // A direction uniform in the cone of half-angle theta around the cylinder's axis.
    const double cos_t = 1.0 - u() * (1.0 - std::cos(theta));
    const double sin_t = std::sqrt(std::max(0.0, 1.0 - cos_t * cos_t)), phi = 2 * M_PI * u();
    const Vec3 d = tilted(b[std::size_t(c)].direction, cos_t, sin_t, phi).normalized();
    tip = {base + u() * env_.robot().tube_max_length_mm * d, d};
    if (env_.region_at(tip.p) != region_ || !env_.needle_free(region_, tip.p)) return false;
    tube = extend_tube(env_, region_, kind_, tip, s_.tube_step_mm);
    counters_.start_tubes.add(tube.failure);
    return tube.ok;
  }

  const Environment& env_;
  const Settings& s_;
  int region_;
  ompl::RNG rng_;
  BestPlan& best_;
  CylinderSampler cylinders_;
  CostKind kind_;
  Counters counters_;
  NeedleTree tree_;
};

class ForwardPlanner final : public Planner {
 public:
  explicit ForwardPlanner(const Environment& env) : Planner(env, PlannerKind::forward) {}

 protected:
  std::unique_ptr<Search> make_search(const SearchSeed& seed, BestPlan& best) override {
    return std::make_unique<ForwardSearch>(env_, req_, region_, seed, best);
  }
  Miss explain_miss(const Counters& counters, const BestPlan&) const override {
    const long starts = counters.starts, samples = counters.start_samples;
    if (starts == 0)
      return {MissReason::no_start,
              "no valid start (bronchoscope tip in B and piercing tube) in " + std::to_string(samples) + " samples"};
    return {MissReason::trees_missed, "no needle tree from " + std::to_string(starts) + " start(s) reached the target"};
  }
};

}  // namespace

std::unique_ptr<Planner> make_forward_planner(const Environment& env) { return std::make_unique<ForwardPlanner>(env); }

}  // namespace lungplan::planner
