#pragma once
// The planner interface, after OMPL's ompl::base::Planner: a problem (one target and its
// settings), setup() for what every search thread shares, solve(ptc) and clear(). What is the
// same for every planner is written here once: the target's check, one search per thread with
// its seed, the stop on the first plan or the termination condition, the merge of the threads'
// counters and the assembly of the result. A planner supplies its search (one thread's work), the
// account of a miss, and the details of its own it adds to a plan.
//
// Adding a planner: a class derived from Planner, a value of PlannerKind (planner/settings.hpp)
// and its case in make_planner (planner.cpp).
#include <atomic>
#include <chrono>
#include <cstdint>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "planner/counters.hpp"
#include "planner/environment.hpp"
#include "planner/plan.hpp"
#include "planner/settings.hpp"

namespace ompl::base {
class PlannerTerminationCondition;
}

namespace lungplan::planner {

struct BestPlan;

// The problem, after OMPL's ProblemDefinition: the goal (a target), the objective and the tube
// rule (in settings), and the start states: none for the three stages from the trachea, or a given
// needle pose (the needle-only problem). The start is the environment's (its needle fields are
// built round it, NeedleStart): set_problem fills it from there.
struct PlanRequest {
  std::string id;
  Vec3 target = Vec3::Zero();  // LPS
  Settings settings;
  int threads = 1;
  std::optional<Pose> start;
  // A caller's hooks (lungplan serve): each plan kept as the search improves, verified, before its
  // margin is settled (called under the planner's lock: keep it short); and a flag that ends the
  // planning as the time limit would (a client gone).
  std::function<void(const Plan&)> on_kept;
  const std::atomic<bool>* cancel = nullptr;
};

// One thread's search for one problem. It offers every plan it finds to the BestPlan it shares
// with the other threads and stops when ptc says so, when the BestPlan is told to stop (the first
// plan under first_only) or at settings.iteration_limit.
class Search {
 public:
  virtual ~Search() = default;
  virtual void run(const ompl::base::PlannerTerminationCondition& ptc) = 0;
  // What it counted (name -> count; only counts above zero).
  virtual Counters counters() const = 0;
};

// What a search is made with.
struct SearchSeed {
  int index = 0;                                // 0 for the first search (the one that runs the deterministic extras)
  std::uint32_t seed = 0;                       // settings.seed + 7919 * index
  std::chrono::steady_clock::time_point start;  // when solve() started: the clock of the plans' times
};

class Planner {
 public:
  Planner(const Environment& env, PlannerKind kind) : env_(env), kind_(kind) {}
  virtual ~Planner() = default;
  Planner(const Planner&) = delete;
  Planner& operator=(const Planner&) = delete;

  PlannerKind kind() const { return kind_; }
  // The problem. A target that cannot be planned for (outside the volume or the lungs, in an
  // obstacle) is an input error, raised here, before anything is built.
  void set_problem(const PlanRequest& request);
  // OMPL's setup(): what the searches share, built before the clock starts.
  virtual void setup();
  // OMPL's solve(ptc): one search per thread until ptc, the first plan (first_only) or the
  // iteration limit. A plan not found carries the planner's account of the miss (Plan::miss).
  Plan solve(const ompl::base::PlannerTerminationCondition& ptc);
  // solve() within settings.time_limit (s).
  Plan solve();
  // OMPL's clear(): forgets the searches; the problem and setup() stay.
  virtual void clear() { searches_.clear(); }

 protected:
  // A planner's own reason a target cannot be planned for ("" when it can), after the
  // environment's (outside the lungs, in an obstacle); set_problem raises it as an input error.
  // Whether this planner solves the problem: the three-stage planners plan from the trachea, so
  // from no given start; the needle-only planner from a given one.
  virtual bool solves(const PlanRequest& request) const { return !request.start; }
  virtual std::string problem_with(const PlanRequest& request) const {
    (void)request;
    return {};
  }
  virtual std::unique_ptr<Search> make_search(const SearchSeed& seed, BestPlan& best) = 0;
  // The kind and the account of a miss.
  virtual Miss explain_miss(const Counters& counters, const BestPlan& best) const = 0;
  // The planner's own details of any result (found or not).
  virtual void add_details(Plan& out, const BestPlan& best) const {
    (void)out;
    (void)best;
  }
  const std::vector<std::unique_ptr<Search>>& searches() const { return searches_; }

  const Environment& env_;
  PlanRequest req_;
  int region_ = 0;  // the target's planning region

 private:
  PlannerKind kind_;
  std::vector<std::unique_ptr<Search>> searches_;
};

std::unique_ptr<Planner> make_planner(PlannerKind kind, const Environment& env);

// One target, start to end: make_planner, set_problem, setup, solve within the time limit.
Plan plan(const Environment& env, const PlanRequest& request);

}  // namespace lungplan::planner
