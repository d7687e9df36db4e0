#include "planner/batch.hpp"

#include <algorithm>
#include <iomanip>
#include <sstream>

#include "core/error.hpp"
#include "core/fs.hpp"
#include "core/progress.hpp"
#include "planner/margin.hpp"
#include "planner/needle.hpp"
#include "planner/planner.hpp"

namespace lungplan::planner {

namespace {

// The plan files and summary.csv of one batch, one target at a time.
class BatchWriter {
 public:
  BatchWriter(const std::filesystem::path& out, const RobotSettings& robot, const TubeRule& rule,
              const Provenance& provenance)
      : out_(out), robot_(robot), rule_(rule), provenance_(provenance) {
    fs::ensure_dir(out_);
    // The margin first among a plan's numbers (planner/margin.hpp, summarize_margin).
    csv_ << "id,found,margin,margin_least_mm,margin_direction_deg,time_to_first_plan_s,best_cost,planning_time_s,"
            "status,reason\n"
         << std::setprecision(6);
  }

  void add(Plan plan) {
    ++r_.targets;
    if (plan.status == PlanStatus::invalid_target) ++r_.invalid;
    plan.tube_rule = rule_;  // what every plan file says it was planned under
    const std::string status(to_string(plan.status));
    if (plan.found())
      ++r_.found;
    else
      r_.misses.push_back({{"id", plan.id}, {"status", status}, {"reason", plan.miss.text}});
    const std::string file = plan.id + ".json";
    write_json_atomic(out_ / file, stamped(plan.to_json(robot_), provenance_));
    r_.files.push_back(file);
    std::string reason = plan.miss.text;
    std::replace(reason.begin(), reason.end(), ',', ';');
    const bool found = plan.found();
    const MarginSummary margin = summarize_margin(plan.details.value("margin", json()));
    const bool numbers = margin.present && margin.witnessed;
    csv_ << plan.id << "," << (found ? 1 : 0) << "," << margin.flag() << ","
         << (numbers ? message_number(margin.least_mm) : std::string()) << ","
         << (numbers ? message_number(margin.direction_deg) : std::string()) << ","
         << (found ? plan.time_to_first_plan_s : 0.0) << "," << (found ? plan.cost : 0.0) << "," << plan.planning_time_s
         << "," << status << "," << reason << "\n";
  }

  BatchResult finish() {
    fs::write_text_atomic(out_ / artifacts::plan_summary.name, csv_.str());
    r_.files.emplace_back(artifacts::plan_summary.name);
    return r_;
  }

 private:
  std::filesystem::path out_;
  RobotSettings robot_;
  TubeRule rule_;
  const Provenance& provenance_;
  std::ostringstream csv_;
  BatchResult r_;
};

}  // namespace

Plan invalid_plan(const Target& t, const std::string& message) {
  Plan plan;
  plan.id = t.id;
  plan.target = t.lps;
  plan.status = PlanStatus::invalid_target;
  plan.miss = {MissReason::invalid_target, message};
  return plan;
}

BatchResult plan_targets(const Environment& env, const std::vector<Target>& targets, const Settings& s, int threads,
                         const std::filesystem::path& out, const Provenance& provenance) {
  // Each id names a file in `out` and nothing else, and no two the same one: checked before any
  // planning, whoever calls.
  check_target_ids(targets);
  BatchWriter batch(out, env.robot(), env.tube_rule(), provenance);
  Progress progress("planning", targets.size());
  for (const auto& t : targets) {
    try {
      batch.add(planner::plan(env, {t.id, t.lps, s, threads}));
    } catch (const Error& e) {
      if (e.code() != ExitCode::input) throw;
      batch.add(invalid_plan(t, e.what()));
    }
    progress.advance();
  }
  return batch.finish();
}

BatchResult write_plans(std::vector<Plan> plans, const RobotSettings& robot, const TubeRule& rule,
                        const std::filesystem::path& out, const Provenance& provenance) {
  std::vector<Target> ids;
  for (const auto& p : plans) ids.push_back({p.id, p.target, "plan " + p.id});
  check_target_ids(ids);
  BatchWriter batch(out, robot, rule, provenance);
  for (auto& p : plans) batch.add(std::move(p));
  return batch.finish();
}

BatchResult reject_targets(const std::vector<Target>& targets, const std::vector<std::string>& problems,
                           const RobotSettings& robot, const TubeRule& rule, const std::filesystem::path& out,
                           const Provenance& provenance) {
  check_target_ids(targets);
  if (problems.size() != targets.size()) throw_internal("reject_targets: one problem per target expected");
  BatchWriter batch(out, robot, rule, provenance);
  for (std::size_t i = 0; i < targets.size(); ++i) batch.add(invalid_plan(targets[i], problems[i]));
  return batch.finish();
}

StageResult plan_workspace(const Workspace& ws, const std::vector<Target>& targets, const Settings& settings,
                           const RobotSettings& robot, Frame frame, int threads, const std::filesystem::path& out_dir,
                           const Provenance& provenance, std::shared_ptr<const CtVolume> ct) {
  // Before the distance fields and the rest are built: when the lung and obstacle masks alone rule
  // out every target, say so at once.
  auto placement = Environment::read_placement(ws);
  const auto problems = Environment::quick_target_problems(placement, targets);
  const bool all_invalid =
      !targets.empty() && std::all_of(problems.begin(), problems.end(), [](const auto& p) { return !p.empty(); });
  // A given start pose (the needle-only problem) read and placed before anything heavy as well.
  const std::optional<Pose> start = given_start_pose(settings, frame, placement.lungs, placement.obstacles);
  std::optional<Environment> env;
  if (!all_invalid) {
    std::optional<NeedleStart> needle_start;
    if (start) needle_start = NeedleStart{*start, kStartClearanceWaivedMm};
    EnvironmentInputs in = Environment::read(ws, &placement);
    in.ct = std::move(ct);
    in.clearance_margin_mm = settings.clearance_margin_mm;
    env.emplace(std::move(in), robot, settings.tube_rule(), needle_start);
  }
  StageResult out;
  out.batch = all_invalid ? reject_targets(targets, problems, robot, settings.tube_rule(), out_dir, provenance)
                          : plan_targets(*env, targets, settings, threads, out_dir, provenance);
  const BatchResult& r = out.batch;
  out.report = {{"targets", r.targets},
                {"targets_found", r.found},
                {"invalid_targets", r.invalid},
                {"misses", r.misses},
                {"planner", settings.planner},
                // Every target ruled out by the lung and obstacle masks alone: nothing else was loaded.
                {"rejected_before_loading", all_invalid},
                // Each plan checked in the CT itself too, at this soft-tissue threshold.
                {"ct_check", env && env->tissue() ? env->tissue()->to_json() : json("off: no CT (masks alone)")},
                // Distance fields mapped from reach/fields/ rather than built in this run.
                {"distance_fields_mapped", env ? env->fields_mapped() : 0},
                // The risk map mapped from reach/fields/risk.nii rather than decompressed.
                {"risk_map_mapped", env ? env->risk_mapped() : false}};
  return out;
}

}  // namespace lungplan::planner
