#include "planner/margin.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>

#include "core/error.hpp"
#include "planner/kinematics.hpp"
#include "planner/search.hpp"
#include "planner/verify.hpp"

namespace lungplan::planner {

namespace {

bool pieces_free(const Environment& env, int region, const std::vector<Arc>& pieces) {
  for (const Arc& piece : pieces)
    if (piece.length > 0 && !check_arc(env, region, CostKind::length, piece, 0.0, piece.length).free) return false;
  return true;
}

// The largest level every direction of `model` survives, each counted start's needle kept as a
// witness. Stops at the first failure, or when `out_of_time()`.
template <class Clock>
double survived(const MarginModel& model, const Plan& plan, const Environment& env, int region, Margin& m,
                Clock out_of_time) {
  double kept = 0;
  for (const double level : margin_levels(model)) {
    std::vector<Witness> found;
    for (int k = 0; k < model.directions; ++k) {
      if (out_of_time()) {
        m.complete = false;
        return kept;
      }
      ++m.starts_planned;
      const Pose start = margin_start(plan, model.kind, level, k);
      auto pieces = needle_to(env, region, start, plan.target);
      if (!pieces) return kept;
      found.push_back({model.kind, level, k, start, std::move(*pieces)});
    }
    kept = level;
    m.witnesses.insert(m.witnesses.end(), found.begin(), found.end());
  }
  return kept;
}

}  // namespace

double margin_weighted(double risk, const Margin& m) { return (risk + 1) / (1 + m.base_mm + 0.5 * m.direction_deg); }

double margin_shortfall(const Margin& m, double min_mm, double min_deg) {
  double least = m.base_mm;
  for (const MarginModel& model : margin_models()) {
    if (model.degrees) continue;
    if (!m.tip_errors && (model.kind == MarginKind::tip_along || model.kind == MarginKind::tip_across)) continue;
    least = std::min(least, m.value(model.kind));
  }
  const auto short_of = [](double v, double want) { return want > 0 ? std::max(0.0, 1.0 - v / want) : 0.0; };
  return short_of(least, min_mm) + short_of(m.direction_deg, min_deg);
}

double robust_cost(double risk, const Margin& m, double min_mm, double min_deg) {
  return (risk + 1.0) * (1.0 + kRobustPenalty * margin_shortfall(m, min_mm, min_deg)) - 1.0;
}

const std::array<MarginModel, 5>& margin_models() {
  static const std::array<MarginModel, 5> models{{
      {MarginKind::base, "base", "base_mm", "mm", kMarginDirections, false,
       "the tube's base moved along the tube and both ways across it, the needle's start with it"},
      {MarginKind::direction, "direction", "direction_deg", "deg", kMarginDirections, true,
       "the tube turned about its base (its deflection, the tip's angle)"},
      {MarginKind::tip_along, "tip_along", "tip_along_mm", "mm", 2, false,
       "the bronchoscope's tip off along its axis (navigation along the airway: CT-to-body divergence, breathing)"},
      {MarginKind::tip_across, "tip_across", "tip_across_mm", "mm", 4, false,
       "the bronchoscope's tip off across its axis"},
      {MarginKind::depth, "depth", "depth_mm", "mm", 2, false,
       "the tube inserted deeper or shallower than planned (its base kept)"},
  }};
  return models;
}

const MarginModel& margin_model(MarginKind kind) { return margin_models()[std::size_t(kind)]; }

double& Margin::value(MarginKind kind) {
  switch (kind) {
    case MarginKind::base:
      return base_mm;
    case MarginKind::direction:
      return direction_deg;
    case MarginKind::tip_along:
      return tip_along_mm;
    case MarginKind::tip_across:
      return tip_across_mm;
    case MarginKind::depth:
      break;
  }
  return depth_mm;
}

double Margin::value(MarginKind kind) const { return const_cast<Margin&>(*this).value(kind); }

namespace {

json vec_json(const Vec3& v) { return {v.x(), v.y(), v.z()}; }

Vec3 vec_from(const json& j, std::size_t at) {
  return {j.at(at).get<double>(), j.at(at + 1).get<double>(), j.at(at + 2).get<double>()};
}

}  // namespace

json Witness::to_json() const {
  json arcs_json = json::array();
  for (const Arc& a : arcs) {
    json row = json::array();
    for (const Vec3* v : {&a.start, &a.dir, &a.normal})
      for (int i = 0; i < 3; ++i) row.push_back((*v)[i]);
    row.push_back(std::isfinite(a.radius) ? a.radius : 0.0);  // 0: straight
    row.push_back(a.length);
    arcs_json.push_back(row);
  }
  json st = vec_json(start.p);
  for (int i = 0; i < 3; ++i) st.push_back(start.t[i]);
  return {{"error", margin_model(kind).name}, {"level", level}, {"k", k}, {"start", st}, {"arcs", arcs_json}};
}

Witness Witness::from_json(const json& j, const std::string& what) {
  Witness w;
  try {
    const std::string name = j.at("error").get<std::string>();
    const auto& models = margin_models();
    const auto it = std::find_if(models.begin(), models.end(), [&](const MarginModel& m) { return m.name == name; });
    if (it == models.end()) throw_input(what + ": a witness of an unknown error '" + name + "'");
    w.kind = it->kind;
    w.level = j.at("level").get<double>();
    w.k = j.at("k").get<int>();
    const json& st = j.at("start");
    if (!st.is_array() || st.size() != 6)
      throw_input(what + ": a witness's start must be 6 numbers (point, direction)");
    w.start = {vec_from(st, 0), vec_from(st, 3)};
    for (const json& row : j.at("arcs")) {
      if (!row.is_array() || row.size() != 11) throw_input(what + ": a witness's arc must be 11 numbers");
      Arc a;
      a.start = vec_from(row, 0), a.dir = vec_from(row, 3), a.normal = vec_from(row, 6);
      const double r = row.at(9).get<double>();
      a.radius = r > 0 ? r : INFINITY;
      a.length = row.at(10).get<double>();
      w.arcs.push_back(a);
    }
  } catch (const json::exception& e) {
    throw_input(what + ": a witness that is not one (" + std::string(e.what()) + ")");
  }
  return w;
}

json Margin::to_json() const {
  json j = {{"base_mm", base_mm},          {"direction_deg", direction_deg},
            {"own_start_shot", own_start}, {"starts_planned", starts_planned},
            {"complete", complete},        {"time_s", time_s}};
  if (tip_errors) j.update({{"tip_along_mm", tip_along_mm}, {"tip_across_mm", tip_across_mm}});
  j["depth_mm"] = depth_mm;
  json w = json::array();
  for (const auto& x : witnesses) w.push_back(x.to_json());
  j["witnesses"] = std::move(w);
  j["witnesses_refused"] = witnesses_refused;
  return j;
}

std::optional<std::vector<Arc>> needle_to(const Environment& env, int region, const Pose& start, const Vec3& target) {
  const RobotSettings& rb = env.robot();
  if (!env.needle_free(region, start.p)) return std::nullopt;
  if (shortest_needle(start, target, rb.needle_min_radius_mm) > rb.needle_max_length_mm) return std::nullopt;
  // Clear of the masks, and, from a CT, of the tissue the CT shows (the checker's own test of a
  // needle from a pose: planner/ct_check.hpp).
  const auto ct = env.ct_check();
  const auto clear = [&](const std::vector<Arc>& pieces) {
    if (!pieces_free(env, region, pieces)) return false;
    if (!ct) return true;
    Plan alone;
    alone.status = PlanStatus::found;
    alone.given_start = GivenStart{};
    alone.target = target;
    for (const auto& piece : pieces)
      if (piece.length > 0) append_arc(alone.needle, piece);
    alone.needle.insert(alone.needle.begin(), start);
    return ct_clear(alone, *ct);
  };
  for (auto& pieces : one_piece_needles(start, target, rb.needle_min_radius_mm, rb.needle_max_length_mm))
    if (clear(pieces)) return pieces;
  for (auto& pieces : two_arc_needles(start, target, rb.needle_min_radius_mm, rb.needle_max_length_mm))
    if (clear(pieces)) return pieces;
  return std::nullopt;
}

namespace {

struct TubeAxis {
  Vec3 base, start, u;
  double length;
};

TubeAxis tube_axis(const Plan& plan) {
  const Vec3 base = plan.tube.front().p, start = plan.needle.front().p;
  const double length = (start - base).norm();
  return {base, start, length > 1e-9 ? Vec3((start - base) / length) : plan.needle.front().t, length};
}

}  // namespace

Pose moved_start(const Plan& plan, double mm, int k) {
  const TubeAxis a = tube_axis(plan);
  const Vec3 e1 = perpendicular(a.u), e2 = a.u.cross(e1);
  const Vec3 shifts[kMarginDirections] = {a.u, -a.u, e1, -e1, e2, -e2};
  return {a.start + mm * shifts[k % kMarginDirections], a.u};
}

Pose turned_start(const Plan& plan, double deg, int k) {
  const TubeAxis a = tube_axis(plan);
  const double angle = deg * M_PI / 180.0;
  const Vec3 d = tilted(a.u, std::cos(angle), std::sin(angle), 2.0 * M_PI * k / kMarginDirections);
  return {a.base + a.length * d, d};
}

Pose margin_start(const Plan& plan, MarginKind kind, double level, int k) {
  switch (kind) {
    case MarginKind::base:
      return moved_start(plan, level, k);
    case MarginKind::direction:
      return turned_start(plan, level, k);
    case MarginKind::depth: {
      const TubeAxis a = tube_axis(plan);
      return {a.start + (k % 2 == 0 ? level : -level) * a.u, a.u};
    }
    case MarginKind::tip_along:
    case MarginKind::tip_across:
      break;
  }
  // The tip's axis: the bronchoscope's last pose, which lies along its cylinder of B.
  const TubeAxis a = tube_axis(plan);
  const Vec3 axis = plan.bronchoscope.empty() ? a.u : Vec3(plan.bronchoscope.back().t.normalized());
  Vec3 shift;
  if (kind == MarginKind::tip_along) {
    shift = k % 2 == 0 ? axis : Vec3(-axis);
  } else {
    const Vec3 e1 = perpendicular(axis), e2 = axis.cross(e1);
    const Vec3 across[4] = {e1, -e1, e2, -e2};
    shift = across[k % 4];
  }
  return {a.start + level * shift, a.u};
}

Plan witness_plan(const Witness& w, const Vec3& target) {
  Plan alone;
  alone.id = std::string(margin_model(w.kind).name) + " " + message_number(w.level) + " toward " + std::to_string(w.k);
  alone.status = PlanStatus::found;
  alone.given_start = GivenStart{};
  alone.target = target;
  for (const auto& piece : w.arcs)
    if (piece.length > 0) append_arc(alone.needle, piece);
  alone.needle.insert(alone.needle.begin(), w.start);
  return alone;
}

Margin robustness_margin(const Environment& env, int region, const Plan& plan, double budget_s) {
  Margin m;
  if (!plan.found() || plan.tube.empty() || plan.needle.empty()) return m;
  const auto t0 = std::chrono::steady_clock::now();
  const auto elapsed = [&] { return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count(); };
  const auto out_of_time = [&] { return elapsed() > budget_s; };
  m.own_start = needle_to(env, region, plan.needle.front(), plan.target).has_value();
  m.tip_errors = !plan.bronchoscope.empty();
  for (const MarginModel& model : margin_models()) {
    if (!m.tip_errors && (model.kind == MarginKind::tip_along || model.kind == MarginKind::tip_across)) continue;
    m.value(model.kind) = survived(model, plan, env, region, m, out_of_time);
  }
  m.time_s = elapsed();
  return m;
}

MarginSummary summarize_margin(const json& margin) {
  MarginSummary s;
  if (!margin.is_object()) return s;
  s.present = true;
  s.witnessed = margin.contains("witnesses");
  s.complete = margin.value("complete", true);
  s.least_mm = INFINITY;
  for (const MarginModel& m : margin_models()) {
    if (!margin.contains(m.field)) continue;
    const double v = margin[m.field].get<double>();
    s.figures[m.field] = v;
    if (m.degrees) {
      s.direction_deg = v;
    } else if (v < s.least_mm) {
      s.least_mm = v, s.least_of = m.name;
    }
  }
  if (!std::isfinite(s.least_mm)) s.least_mm = 0;
  return s;
}

std::string MarginSummary::flag() const {
  if (!present) return "";
  if (!witnessed) return "unverified";
  return least_mm < kFragileMm || direction_deg < kFragileDeg ? "fragile" : "robust";
}

std::string MarginSummary::text() const {
  if (!present) return "";
  if (!witnessed) return "unverified (no witnesses)";
  const std::string at_least = complete ? "" : "at least ";
  std::string out;
  for (const MarginModel& m : margin_models())
    if (figures.contains(m.field)) {
      std::string name(m.name);
      std::replace(name.begin(), name.end(), '_', ' ');
      out += (out.empty() ? "" : ", ") + name + " " + at_least + message_number(figures[m.field].get<double>()) + " " +
             std::string(m.unit);
    }
  return out + (flag() == "fragile" ? " (fragile: under " + message_number(kFragileMm) + " mm or " +
                                          message_number(kFragileDeg) + " deg)"
                                    : " (robust)");
}

void settle_margin(const Environment& env, const Plan& plan, Margin& m) {
  std::vector<Witness> kept;
  for (const MarginModel& model : margin_models()) {
    double supported = 0;
    for (const double at : margin_levels(model)) {
      if (at > m.value(model.kind)) break;
      std::vector<Witness> level;
      for (const Witness& w : m.witnesses)
        if (w.kind == model.kind && w.level == at) level.push_back(w);
      bool all = int(level.size()) == model.directions;
      for (const Witness& w : level) {
        if (!all) break;
        if (!verify_in_env(env, witness_plan(w, plan.target)).ok) ++m.witnesses_refused, all = false;
      }
      if (!all) break;
      supported = at;
      kept.insert(kept.end(), level.begin(), level.end());
    }
    m.value(model.kind) = supported;
  }
  m.witnesses = std::move(kept);
}

}  // namespace lungplan::planner
