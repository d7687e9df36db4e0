#include "serve/station.hpp"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <iostream>
#include <thread>

#include "core/artifacts.hpp"
#include "core/error.hpp"
#include "core/io.hpp"
#include "export/igtl.hpp"
#include "export/surface.hpp"
#include "pipeline/driver.hpp"
#include "planner/batch.hpp"
#include "planner/planner.hpp"

namespace lungplan::serve {

namespace stdfs = std::filesystem;
namespace a = artifacts;

namespace {

// The most plans a station keeps for saving (the oldest go first).
constexpr std::size_t kKeptPlans = 1000;
// A request's time limit (s): what planner.time_limit allows, capped so that one request cannot
// hold a planner for long.
constexpr double kMinTimeLimit = 0.001, kMaxTimeLimit = 600;

[[noreturn]] void bad(const std::string& message, int status = 400) { throw BadRequest{status, message}; }

double number(const json& j, const std::string& key) {
  if (!j.is_number()) bad("key '" + key + "': a number expected, got " + j.dump());
  const double x = j.get<double>();
  if (!std::isfinite(x)) bad("key '" + key + "': a finite number expected");
  return x;
}

// The views on a grid: each screen direction along the grid axis nearest the LPS axis it shows.
std::vector<View> make_views(const Grid& g) {
  int axis[3] = {0, 1, 2};
  bool positive[3] = {true, true, true};
  for (int w = 0; w < 3; ++w) {
    int best = 0;
    for (int c = 1; c < 3; ++c)
      if (std::abs(g.direction(w, c)) > std::abs(g.direction(w, best))) best = c;
    axis[w] = best;
    positive[w] = g.direction(w, best) > 0;
  }
  if (axis[0] == axis[1] || axis[1] == axis[2] || axis[0] == axis[2]) {  // oblique beyond telling: index order
    for (int w = 0; w < 3; ++w) axis[w] = w, positive[w] = true;
  }
  // Screen right is +x (the patient's left) and screen down +y (posterior) in the axial view;
  // screen down is -z (inferior) in the others; sagittal's screen right is +y.
  return {{"axial", axis[2], axis[0], axis[1], !positive[0], !positive[1]},
          {"coronal", axis[1], axis[0], axis[2], !positive[0], positive[2]},
          {"sagittal", axis[0], axis[1], axis[2], !positive[1], positive[2]}};
}

json vec(const Vec3& v) { return json::array({v.x(), v.y(), v.z()}); }

std::uint8_t windowed(double hu, double level, double window) {
  const double g = (hu - (level - 0.5 * window)) / window * 255.0;
  return std::uint8_t(std::clamp(std::lround(g), 0L, 255L));
}

std::string encode_mesh(const exporter::Mesh& m) {
  const std::uint32_t nv = std::uint32_t(m.vertices.size()), nt = std::uint32_t(m.triangles.size());
  std::string out(8 + 12 * std::size_t(nv) + 12 * std::size_t(nt), '\0');
  char* p = out.data();
  std::memcpy(p, &nv, 4), std::memcpy(p + 4, &nt, 4);
  p += 8;
  for (const auto& v : m.vertices) {
    const float f[3] = {float(v.x()), float(v.y()), float(v.z())};
    std::memcpy(p, f, 12), p += 12;
  }
  for (const auto& t : m.triangles) {
    const std::uint32_t i[3] = {std::uint32_t(t[0]), std::uint32_t(t[1]), std::uint32_t(t[2])};
    std::memcpy(p, i, 12), p += 12;
  }
  return out;
}

}  // namespace

PlanQuery parse_plan_query(const std::string& body) {
  json j;
  try {
    j = json::parse(body);
  } catch (const json::parse_error& e) {
    bad(std::string("the body is not JSON: ") + e.what());
  }
  if (!j.is_object()) bad("the body must be a JSON object with a key 'target'");
  PlanQuery q;
  static const std::vector<std::string> known = {"target", "frame", "time_limit", "seed", "first_only", "id", "robot"};
  for (const auto& [key, value] : j.items())
    if (std::find(known.begin(), known.end(), key) == known.end())
      bad("unknown key '" + key + "' (known: target, frame, time_limit, seed, first_only, id, robot)");
  if (!j.contains("target")) bad("key 'target' missing: [x, y, z] in mm");
  const json& t = j["target"];
  if (!t.is_array() || t.size() != 3) bad("key 'target': [x, y, z] in mm expected, got " + t.dump());
  q.target = Vec3(number(t[0], "target"), number(t[1], "target"), number(t[2], "target"));
  if (j.contains("frame")) {
    const json& f = j["frame"];
    if (f == "LPS")
      q.frame = Frame::LPS;
    else if (f == "RAS")
      q.frame = Frame::RAS;
    else
      bad("key 'frame': \"LPS\" or \"RAS\" expected, got " + f.dump());
  }
  if (j.contains("time_limit")) {
    const double s = number(j["time_limit"], "time_limit");
    if (s < kMinTimeLimit || s > kMaxTimeLimit)
      bad("key 'time_limit': " + message_number(s) + " s is outside [0.001, 600]");
    q.time_limit = s;
  }
  if (j.contains("seed")) {
    const json& s = j["seed"];
    if (!s.is_number_integer() || s.get<double>() < 0 || s.get<double>() > 4294967295.0)
      bad("key 'seed': an integer in [0, 4294967295] expected, got " + s.dump());
    q.seed = s.get<std::int64_t>();
  }
  if (j.contains("first_only")) {
    if (!j["first_only"].is_boolean()) bad("key 'first_only': true or false expected");
    q.first_only = j["first_only"].get<bool>();
  }
  if (j.contains("id")) {
    if (!j["id"].is_string()) bad("key 'id': a string expected");
    q.id = j["id"].get<std::string>();
  }
  if (j.contains("robot")) {
    if (!j["robot"].is_string()) bad("key 'robot': a robot's name expected (GET /api/workspace lists them)");
    q.robot = j["robot"].get<std::string>();
  }
  return q;
}

struct Station::Robot {
  std::size_t index = 0;  // in robots_
  std::string name;
  pipeline::LoadedConfig cfg;  // the config with this robot and its workspace
  Provenance provenance;       // the plan stage's, for its plan files
  std::mutex loading;          // env
  std::unique_ptr<planner::Environment> env;
};

namespace {

pipeline::LoadedConfig robot_config(const pipeline::LoadedConfig& cfg, const pipeline::RobotVariant& v) {
  pipeline::LoadedConfig out = cfg;
  out.robots.clear();
  out.config.robot = v.robot;
  out.config.workspace = (stdfs::path(cfg.config.workspace) / "robots" / v.name).string();
  return out;
}

// The workspace's environment, each planning region's needle field made now rather than by the
// region's first request (a station answers clicks; the plan stage builds only the fields its
// targets need).
// `ct`: the CT the masks were made from (shared with the slices), or null: each plan is checked in
// it, as the plan stage checks its own.
std::unique_ptr<planner::Environment> load_environment(const pipeline::LoadedConfig& cfg,
                                                       std::shared_ptr<const CtVolume> ct) {
  planner::EnvironmentInputs in = planner::Environment::read(Workspace(cfg.config.workspace));
  if (cfg.config.segmentation.unmasked_tissue) in.ct = std::move(ct);
  in.clearance_margin_mm = cfg.config.planner.clearance_margin_mm;
  auto env = std::make_unique<planner::Environment>(std::move(in), cfg.config.robot, cfg.config.planner.tube_rule());
  const json regions = env->region_names();  // kept: items() refers into it
  for (const auto& [label, name] : regions.items()) {
    const int region = std::atoi(label.c_str());
    if (region > 0 && region < 256) env->needle_field(region);
  }
  return env;
}

}  // namespace

void prepare_workspaces(const pipeline::LoadedConfig& cfg) {
  pipeline::RunOptions until_reach;
  until_reach.until = "reach";
  pipeline::run(cfg, until_reach);
  for (const auto& v : cfg.robots) {
    const pipeline::LoadedConfig rc = robot_config(cfg, v);
    pipeline::seed_robot_independent(cfg.config.workspace, rc.config.workspace);
    pipeline::run(rc, until_reach);
  }
}

Station::Station(const pipeline::LoadedConfig& cfg) : cfg_(cfg) {
  const Workspace ws(cfg.config.workspace);
  std::vector<std::pair<std::string, pipeline::LoadedConfig>> configs = {{"default", cfg}};
  configs.front().second.robots.clear();
  for (const auto& v : cfg.robots) configs.emplace_back(v.name, robot_config(cfg, v));
  for (auto& [name, rc] : configs) {
    if (!pipeline::read_manifest(stdfs::path(rc.config.workspace) / pipeline::find_stage("reach").folders.front()))
      throw_usage("workspace '" + rc.config.workspace + "' (robot " + name +
                  ") has no completed reach stage; lungplan serve prepares it first");
    auto r = std::make_unique<Robot>();
    r->index = robots_.size();
    r->name = name;
    r->cfg = std::move(rc);
    const auto key = pipeline::stage_key(r->cfg, pipeline::find_stage("plan"));
    r->provenance = {"plan", key.fingerprint(), key.settings};
    robots_.push_back(std::move(r));
  }
  ct_ = pipeline::read_input_ct(cfg);
  robots_.front()->env = load_environment(cfg, ct_);
  env_ = robots_.front()->env.get();
  if (stdfs::exists(ws(a::nodules))) nodules_ = io::read_mask(ws(a::nodules));
  if (!nodules_.empty() && nodules_.grid.size != env_->grid().size) nodules_ = Mask();
  targets_ = pipeline::plan_stage_targets(cfg);
  views_ = make_views(env_->grid());
  threads_ = cfg.config.threads > 0 ? int(cfg.config.threads) : int(std::max(1u, std::thread::hardware_concurrency()));
}

Station::~Station() = default;

json Station::workspace() const {
  const Grid& g = env_->grid();
  const Mat3 m = g.index_to_world_matrix();
  json affine = json::array();
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) affine.push_back(m(r, c));
    affine.push_back(g.origin[r]);
  }
  for (double x : {0.0, 0.0, 0.0, 1.0}) affine.push_back(x);
  json views = json::object();
  for (const View& v : views_)
    views[v.name] = {{"slice_axis", v.slice_axis},
                     {"h_axis", v.h_axis},
                     {"v_axis", v.v_axis},
                     {"h_flip", v.h_flip},
                     {"v_flip", v.v_flip},
                     {"width", g.size[v.h_axis]},
                     {"height", g.size[v.v_axis]},
                     {"count", g.size[v.slice_axis]},
                     {"h_spacing", g.spacing[v.h_axis]},
                     {"v_spacing", g.spacing[v.v_axis]}};
  json nodules = json::array();
  for (const auto& t : targets_) nodules.push_back({{"id", t.id}, {"lps", vec(t.lps)}});
  const auto& p = cfg_.config.planner;
  json robots = json::array();
  for (const auto& r : robots_)
    robots.push_back({{"name", r->name},
                      {"robot", planner::Plan::robot_json(r->cfg.config.robot)},
                      {"workspace", r->cfg.config.workspace}});
  return {
      {"workspace", cfg_.config.workspace},
      {"grid", {{"size", {g.size[0], g.size[1], g.size[2]}}, {"spacing", vec(g.spacing)}, {"index_to_lps", affine}}},
      {"views", views},
      {"ct", ct_ != nullptr},
      {"regions", env_->region_names()},
      {"nodules", nodules},
      {"robot", planner::Plan::robot_json(env_->robot())},
      {"robots", robots},
      {"planner", {{"time_limit", p.time_limit}, {"cost", p.cost}, {"threads", threads_}}}};
}

Slice Station::slice(const std::string& name, std::int64_t index, double level, double window) const {
  const auto it = std::find_if(views_.begin(), views_.end(), [&](const View& v) { return v.name == name; });
  if (it == views_.end()) bad("no view '" + name + "' (axial, coronal, sagittal)", 404);
  if (!std::isfinite(level) || !std::isfinite(window) || window <= 0)
    bad("level and window must be finite, the window above 0");
  const View& v = *it;
  const Grid& g = env_->grid();
  if (index < 0 || index >= g.size[v.slice_axis])
    bad("slice " + std::to_string(index) + " is outside the " + name + " view's 0.." +
            std::to_string(g.size[v.slice_axis] - 1),
        404);
  Slice s;
  s.width = int(g.size[v.h_axis]), s.height = int(g.size[v.v_axis]);
  const std::size_t n = std::size_t(s.width) * std::size_t(s.height);
  s.bytes.assign(2 * n, 0);
  const bool same_grid = ct_ && ct_->grid.size == g.size;
  const Mask &lungs = env_->lungs(), &obstacles = env_->obstacles();
  for (int row = 0; row < s.height; ++row)
    for (int col = 0; col < s.width; ++col) {
      Index3 ijk;
      ijk[v.slice_axis] = index;
      ijk[v.h_axis] = v.h_flip ? s.width - 1 - col : col;
      ijk[v.v_axis] = v.v_flip ? s.height - 1 - row : row;
      const std::size_t at = std::size_t(row) * std::size_t(s.width) + std::size_t(col);
      const std::uint8_t o = obstacles(ijk[0], ijk[1], ijk[2]);
      const bool lung = lungs(ijk[0], ijk[1], ijk[2]) != 0;
      std::uint8_t flags = lung ? kFlagLung : 0;
      if (o == obstacle::airway) flags |= kFlagAirway;
      if (o == obstacle::vessel) flags |= kFlagVessel;
      if (o == obstacle::fissure) flags |= kFlagFissure;
      if (!nodules_.empty() && nodules_(ijk[0], ijk[1], ijk[2])) flags |= kFlagNodule;
      s.bytes[n + at] = flags;
      if (same_grid)
        s.bytes[at] = windowed((*ct_)(ijk[0], ijk[1], ijk[2]), level, window);
      else if (ct_)
        s.bytes[at] = windowed(ct_->at_world(g.to_world(ijk[0], ijk[1], ijk[2]), -1024), level, window);
      else  // the masks' shades: air in the lungs dark, airway walls and vessels bright
        s.bytes[at] = (flags & (kFlagVessel | kFlagNodule)) ? 200 : (flags & kFlagAirway) ? 110 : lung ? 40 : 90;
    }
  return s;
}

const std::string& Station::mesh(const std::string& name) {
  std::lock_guard<std::mutex> lock(mesh_mutex_);
  if (const auto it = meshes_.find(name); it != meshes_.end()) return *it->second;
  const Mask* mask = name == "airways"                        ? &env_->airways()
                     : name == "vessels"                      ? &env_->vessels()
                     : name == "lungs"                        ? &env_->lungs()
                     : name == "nodules" && !nodules_.empty() ? &nodules_
                                                              : nullptr;
  if (!mask) bad("no mesh '" + name + "' (airways, vessels, lungs" + (nodules_.empty() ? "" : ", nodules") + ")", 404);
  exporter::SurfaceOptions o;
  o.smoothing_iterations = 2;
  o.keep_ratio = name == "nodules" ? 1.0 : 0.15;
  const exporter::Mesh m = exporter::surface(*mask, 0, o);
  return *(meshes_[name] = std::make_shared<std::string>(encode_mesh(m)));
}

stdfs::path Station::volume_file(const std::string& name) const {
  const Workspace ws(cfg_.config.workspace);
  const Artifact* art = name == "lungs"     ? &a::lungs
                        : name == "airways" ? &a::airways
                        : name == "vessels" ? &a::vessels
                        : name == "nodules" ? &a::nodules
                                            : nullptr;
  if (!art) bad("no volume '" + name + "' (lungs, airways, vessels, nodules)", 404);
  if (!stdfs::exists(ws(*art))) bad("the workspace has no " + ws(*art).string(), 404);
  return ws(*art);
}

std::string Station::next_id(const std::string& wanted) {
  std::lock_guard<std::mutex> lock(mutex_);
  if (wanted.empty()) return "serve-" + std::to_string(++counter_);
  try {
    planner::check_target_ids({{wanted, Vec3::Zero(), "key 'id'"}});
  } catch (const Error& e) {
    bad(e.what());
  }
  return wanted;
}

Station::Robot& Station::robot(const std::string& name) {
  if (name.empty()) return *robots_.front();
  std::string names;
  for (const auto& r : robots_) {
    if (r->name == name) return *r;
    names += (names.empty() ? "" : ", ") + r->name;
  }
  bad("key 'robot': no robot '" + name + "' (the config's robots: " + names + ")");
}

const planner::Environment& Station::environment(Robot& r) {
  std::lock_guard<std::mutex> lock(r.loading);
  if (!r.env) r.env = load_environment(r.cfg, ct_);
  return *r.env;
}

json Station::plan(const PlanQuery& query, const std::function<void(const json&)>& on_kept,
                   const std::atomic<bool>* cancel) {
  const Vec3 lps = to_lps(query.target, query.frame);
  Robot& r = robot(query.robot);
  const Grid& g = env_->grid();
  const Vec3 idx = g.to_index(lps);
  for (int c = 0; c < 3; ++c)
    if (idx[c] < -0.5 || idx[c] > double(g.size[c]) - 0.5)
      bad("target (" + message_number(lps.x()) + ", " + message_number(lps.y()) + ", " + message_number(lps.z()) +
          ") LPS lies outside the volume");
  const planner::Environment& env = environment(r);
  planner::Settings s = r.cfg.config.planner;
  if (query.time_limit) s.time_limit = *query.time_limit;
  if (query.seed) s.seed = *query.seed;
  if (query.first_only) s.first_only = *query.first_only;
  const std::string id = next_id(query.id);
  planner::PlanRequest req{id, lps, s, threads_, std::nullopt};
  if (on_kept) req.on_kept = [&](const planner::Plan& p) { on_kept(as_file(p, r)); };
  req.cancel = cancel;
  planner::Plan p;
  try {
    p = planner::plan(env, req);
  } catch (const Error& e) {
    if (e.code() != ExitCode::input) throw;
    p = planner::invalid_plan({id, lps, "the request"}, e.what());
  }
  json out = as_file(p, r);
  if (igtl_ && p.found()) {
    try {
      igtlink::send(igtlink::Catalogue(std::vector<json>{out}), {igtl_->first, igtl_->second}, 5.0);
    } catch (const Error& e) {
      std::cerr << "lungplan serve: plan " << id << " not sent over OpenIGTLink: " << e.what() << "\n";
    }
  }
  std::lock_guard<std::mutex> lock(mutex_);
  plans_[id] = {std::move(p), r.index};
  order_.push_back(id);
  while (order_.size() > kKeptPlans) {
    plans_.erase(order_.front());
    order_.pop_front();
  }
  return out;
}

json Station::as_file(planner::Plan p, const Robot& r) const {
  p.tube_rule = r.env->tube_rule();
  return stamped(p.to_json(r.env->robot()), r.provenance);
}

json Station::plan_file(const std::string& id) const {
  std::lock_guard<std::mutex> lock(mutex_);
  const auto it = plans_.find(id);
  if (it == plans_.end()) bad("no plan '" + id + "' made by this server", 404);
  return as_file(it->second.plan, *robots_[it->second.robot]);
}

void Station::send_plans_to(const std::string& host, int port) { igtl_ = std::make_pair(host, port); }

json Station::plans() const {
  std::lock_guard<std::mutex> lock(mutex_);
  json out = json::array();
  for (const auto& id : order_) {
    const auto it = plans_.find(id);
    if (it == plans_.end()) continue;
    const planner::Plan& p = it->second.plan;
    out.push_back({{"id", id},
                   {"status", to_string(p.status)},
                   {"target", vec(p.target)},
                   {"robot", robots_[it->second.robot]->name}});
  }
  return out;
}

json Station::save(const std::vector<std::string>& ids) {
  std::lock_guard<std::mutex> saving(save_mutex_);
  std::vector<std::vector<planner::Plan>> chosen(robots_.size());
  {
    std::lock_guard<std::mutex> lock(mutex_);
    std::vector<std::string> wanted = ids;
    if (wanted.empty())
      for (const auto& id : order_)
        if (plans_.count(id)) wanted.push_back(id);
    for (const auto& id : wanted) {
      const auto it = plans_.find(id);
      if (it == plans_.end()) bad("no plan '" + id + "' made by this server", 404);
      chosen[it->second.robot].push_back(it->second.plan);
    }
  }
  if (std::all_of(chosen.begin(), chosen.end(), [](const auto& c) { return c.empty(); }))
    bad("no plans to save: plan a target first", 409);
  json written = json::array(), where = json::array();
  int saved = 0, found = 0;
  for (std::size_t i = 0; i < robots_.size(); ++i) {
    if (chosen[i].empty()) continue;
    const Robot& r = *robots_[i];
    planner::BatchResult b;
    pipeline::run_stage_with(r.cfg, "plan", [&](pipeline::StageContext& ctx) {
      b = planner::write_plans(chosen[i], r.env->robot(), r.env->tube_rule(), ctx.folder(a::plans_dir),
                               ctx.provenance());
      for (const auto& f : b.files) written.push_back(ctx.output(std::string(a::plans_dir) + "/" + f).string());
      ctx.report = {{"source", "lungplan serve"},   {"robot", r.name},
                    {"targets", b.targets},         {"targets_found", b.found},
                    {"invalid_targets", b.invalid}, {"misses", b.misses}};
    });
    saved += b.targets, found += b.found;
    where.push_back({{"robot", r.name}, {"workspace", r.cfg.config.workspace}, {"saved", b.targets}});
  }
  return {{"saved", saved}, {"found", found}, {"files", written}, {"workspaces", where}};
}

}  // namespace lungplan::serve
