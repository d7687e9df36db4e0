#include "planner/planner.hpp"

#include <thread>

#include <ompl/base/PlannerTerminationCondition.h>

#include "core/error.hpp"
#include "planner/backward.hpp"
#include "planner/forward.hpp"
#include "planner/margin.hpp"
#include "planner/needle.hpp"
#include "planner/search.hpp"

namespace lungplan::planner {

void Planner::set_problem(const PlanRequest& given) {
  PlanRequest request = given;
  const auto& made_for = env_.needle_start();
  if (request.start &&
      (!made_for || (request.start->p - made_for->p).norm() > 1e-9 || (request.start->t - made_for->t).norm() > 1e-9))
    throw_internal("the problem's start pose is not the one the environment's needle fields were made for");
  request.start = env_.needle_start();
  if (!solves(request))
    throw_internal("planner " + json(kind_).get<std::string>() + " does not solve a problem " +
                   (request.start ? "from a given start pose" : "from the trachea"));
  const std::string problem = env_.target_problem(request.target, request.settings.target_margin_mm);
  if (!problem.empty()) throw_input(target_message(request.id, request.target, problem));
  if (const std::string own = problem_with(request); !own.empty())
    throw_input(target_message(request.id, request.target, own));
  clear();
  req_ = request;
  region_ = env_.region_at(req_.target);
}

void Planner::setup() { (void)env_.needle_field(region_); }

namespace {

// The threads' counters, summed.
Counters merged_counters(const std::vector<std::unique_ptr<Search>>& searches) {
  Counters sum;
  for (const auto& s : searches) sum += s->counters();
  return sum;
}

}  // namespace

Plan Planner::solve(const ompl::base::PlannerTerminationCondition& ptc) {
  BestPlan best;
  best.margin_weighted = req_.settings.cost == CostKind::margin;
  best.out_of_time = [&ptc] { return ptc(); };
  // The local search moves the tube and the needle's start: a given start has neither.
  best.polishing = req_.settings.local_optimisation && !req_.settings.first_only && !req_.start;
  const auto start = std::chrono::steady_clock::now();
  best.started = start;
  const int n = std::max(1, req_.threads);
  clear();
  for (int i = 0; i < n; ++i)
    searches_.push_back(make_search({i, std::uint32_t(req_.settings.seed) + 7919u * std::uint32_t(i), start}, best));
  if (n == 1) {
    searches_[0]->run(ptc);
  } else {
    std::vector<std::thread> workers;
    for (auto& s : searches_) workers.emplace_back([&ptc, ptr = s.get()] { ptr->run(ptc); });
    for (auto& w : workers) w.join();
  }
  const double elapsed = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  const Counters counters = merged_counters(searches_);
  Plan out;
  if (best.found) {
    out = std::move(best.plan);
    out.time_to_first_plan_s = best.first_time;
    out.history = best.history;
  } else {
    out.id = req_.id;
    out.target = req_.target;
    out.miss = explain_miss(counters, best);
    if (!req_.start) out.miss.text += bend_note(env_, req_.target);  // the bronchoscope's bend, when it has one
  }
  out.planning_time_s = elapsed;
  // The robustness margin of the plan kept, after the planning time (planner/margin.hpp).
  if (best.found && !out.given_start && req_.settings.margin_time_limit > 0) {
    Margin m = robustness_margin(env_, region_, out, req_.settings.margin_time_limit);
    settle_margin(env_, out, m);  // each witness passed by the independent verifier
    // The robust cost of the plan kept, from its margin as settled (with the tip's own axis).
    if (req_.settings.cost == CostKind::robust && out.details.contains("risk_cost")) {
      out.cost = robust_cost(out.details["risk_cost"].get<double>(), m, req_.settings.min_margin_mm,
                             req_.settings.min_margin_deg);
      // A first_only plan was kept on its risk alone: its one point of history gets the cost too.
      if (req_.settings.first_only && !out.history.empty()) out.history.back().cost = out.cost;
    }
    out.details["margin"] = m.to_json();
  }
  out.details["planner"] = kind_;
  out.details["region"] = env_.region_name(region_);
  out.details["seed"] = req_.settings.seed;
  out.details["threads"] = n;
  out.details["counters"] = counters.to_json();
  add_details(out, best);
  return out;
}

Plan Planner::solve() {
  const auto timed = ompl::base::timedPlannerTerminationCondition(req_.settings.time_limit);
  if (!req_.cancel) return solve(timed);
  const std::atomic<bool>* cancel = req_.cancel;
  return solve(ompl::base::plannerOrTerminationCondition(
      timed, ompl::base::PlannerTerminationCondition([cancel] { return cancel->load(); })));
}

std::unique_ptr<Planner> make_planner(PlannerKind kind, const Environment& env) {
  switch (kind) {
    case PlannerKind::backward:
      return make_backward_planner(env);
    case PlannerKind::forward:
      return make_forward_planner(env);
    case PlannerKind::needle_only:
      return make_needle_only_planner(env);
  }
  throw_internal("unknown planner kind " + std::to_string(int(kind)));
}

Plan plan(const Environment& env, const PlanRequest& request) {
  const auto planner = make_planner(request.settings.planner, env);
  planner->set_problem(request);
  planner->setup();
  return planner->solve();
}

}  // namespace lungplan::planner
