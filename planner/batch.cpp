#include "planner/batch.hpp"

#include <iomanip>
#include <sstream>

#include "core/error.hpp"
#include "core/fs.hpp"
#include "core/progress.hpp"
#include "planner/planner.hpp"

namespace lungplan::planner {

BatchResult plan_targets(const Environment& env, const std::vector<Target>& targets, const Settings& s, int threads,
                         const std::filesystem::path& out, const Provenance& provenance) {
  // Each id names a file in `out` and nothing else, and no two the same one: checked before any
  // planning, whoever calls.
  check_target_ids(targets);
  fs::ensure_dir(out);
  BatchResult r;
  std::ostringstream csv;
  csv << "id,found,time_to_first_plan_s,best_cost,planning_time_s,status,reason\n" << std::setprecision(6);
  Progress progress("planning", targets.size());
  for (const auto& t : targets) {
    ++r.targets;
    Plan plan;
    try {
      plan = planner::plan(env, {t.id, t.lps, s, threads});
    } catch (const Error& e) {
      if (e.code() != ExitCode::input) throw;
      plan.id = t.id;
      plan.target = t.lps;
      plan.status = PlanStatus::invalid_target;
      plan.miss = {MissReason::invalid_target, e.what()};
      ++r.invalid;
    }
    plan.tube_rule = env.tube_rule();  // what every plan file says it was planned under
    const std::string status(to_string(plan.status));
    if (plan.found())
      ++r.found;
    else
      r.misses.push_back({{"id", t.id}, {"status", status}, {"reason", plan.miss.text}});
    const std::string file = t.id + ".json";
    write_json_atomic(out / file, stamped(plan.to_json(env.robot()), provenance));
    r.files.push_back(file);
    std::string reason = plan.miss.text;
    std::replace(reason.begin(), reason.end(), ',', ';');
    const bool found = plan.found();
    csv << t.id << "," << (found ? 1 : 0) << "," << (found ? plan.time_to_first_plan_s : 0.0) << ","
        << (found ? plan.cost : 0.0) << "," << plan.planning_time_s << "," << status << "," << reason << "\n";
    progress.advance();
  }
  fs::write_text_atomic(out / artifacts::plan_summary.name, csv.str());
  r.files.emplace_back(artifacts::plan_summary.name);
  return r;
}

}  // namespace lungplan::planner
