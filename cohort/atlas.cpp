#include "cohort/atlas.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <map>
#include <sstream>

#include <opencv2/imgproc.hpp>

#include "core/error.hpp"
#include "core/fs.hpp"
#include "core/io.hpp"
#include "draw/draw.hpp"
#include "planner/targets.hpp"

namespace lungplan::cohort {

namespace stdfs = std::filesystem;
namespace a = artifacts;

namespace {

json region_names(const Workspace& ws) {
  if (!stdfs::exists(ws(a::label_names))) return json::object();
  return read_json_file(ws(a::label_names)).value("lungs", json::object());
}

std::string name_of(const json& names, int label) {
  if (label == 0) return "outside the lungs";
  const std::string k = std::to_string(label);
  return names.contains(k) ? names[k].get<std::string>() : "region " + k;
}

// No obstacle and no other label within r of the point p (voxel centres), where p's own voxel n
// has the label.
bool clear_around(const Mask& lungs, const Mask& obstacles, const Vec3& p, const Index3& n, double r) {
  const Grid& g = lungs.grid;
  const int label = lungs(n[0], n[1], n[2]);
  Index3 h{};
  for (int ax = 0; ax < 3; ++ax) h[std::size_t(ax)] = std::int64_t(std::ceil(r / g.spacing[ax])) + 1;
  for (std::int64_t k = n[2] - h[2]; k <= n[2] + h[2]; ++k)
    for (std::int64_t j = n[1] - h[1]; j <= n[1] + h[1]; ++j)
      for (std::int64_t i = n[0] - h[0]; i <= n[0] + h[0]; ++i) {
        if ((g.to_world(i, j, k) - p).norm() > r) continue;
        if (!g.contains(i, j, k) || obstacles(i, j, k) != 0 || lungs(i, j, k) != label) return false;
      }
  return true;
}

std::string fixed(double v, int digits = 3) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.*f", digits, v);
  return buf;
}

std::vector<std::string> split_csv(const std::string& line) {
  std::vector<std::string> out;
  std::string cell;
  std::istringstream is(line);
  while (std::getline(is, cell, ',')) out.push_back(cell);
  if (!line.empty() && line.back() == ',') out.emplace_back();
  return out;
}

std::vector<CohortTarget> read_cohort_targets(const stdfs::path& csv) {
  std::ifstream in(csv);
  if (!in) throw_input("cannot read '" + csv.string() + "'");
  std::string line;
  std::getline(in, line);
  if (line != "id,x,y,z,region,region_name")
    throw_input("'" + csv.string() + "' is not a cohort target list (its header is '" + line + "')");
  std::vector<CohortTarget> out;
  while (std::getline(in, line)) {
    const auto c = split_csv(line);
    if (c.size() < 6) throw_input("'" + csv.string() + "': a row with " + std::to_string(c.size()) + " cells");
    std::string name = c[5];
    for (std::size_t i = 6; i < c.size(); ++i) name += "," + c[i];
    out.push_back({c[0], Vec3(std::stod(c[1]), std::stod(c[2]), std::stod(c[3])), std::stoi(c[4]), name});
  }
  return out;
}

}  // namespace

std::vector<CohortTarget> atlas_targets(const Workspace& ws, double spacing, double clearance) {
  const Mask lungs = io::read_mask(ws(a::lungs));
  const Mask obstacles = io::read_mask_on_grid(ws(a::obstacles), lungs.grid);
  const Grid& g = lungs.grid;
  const json names = region_names(ws);
  // The planner's collision distance (the needle's radius and half a voxel diagonal), measured
  // from the point to obstacle voxels' centres, and half a diagonal more for where the
  // distance field's bound puts an obstacle voxel's surface.
  const double r = clearance + 2 * g.half_diagonal();
  // The lattice's extent: the volume's corners in LPS.
  Vec3 lo = Vec3::Constant(1e30), hi = Vec3::Constant(-1e30);
  for (int c = 0; c < 8; ++c) {
    const Vec3 w = g.to_world(
        Vec3(c & 1 ? double(g.size[0] - 1) : 0, c & 2 ? double(g.size[1] - 1) : 0, c & 4 ? double(g.size[2] - 1) : 0));
    lo = lo.cwiseMin(w), hi = hi.cwiseMax(w);
  }
  std::vector<CohortTarget> out;
  const auto first = [&](int ax) { return std::int64_t(std::ceil(lo[ax] / spacing)); };
  const auto last = [&](int ax) { return std::int64_t(std::floor(hi[ax] / spacing)); };
  for (std::int64_t z = first(2); z <= last(2); ++z)
    for (std::int64_t y = first(1); y <= last(1); ++y)
      for (std::int64_t x = first(0); x <= last(0); ++x) {
        const Vec3 p = spacing * Vec3(double(x), double(y), double(z));
        const Index3 n = g.nearest_index(p);
        if (!g.contains(n[0], n[1], n[2]) || lungs(n[0], n[1], n[2]) == 0 || obstacles(n[0], n[1], n[2]) != 0) continue;
        if (!clear_around(lungs, obstacles, p, n, r)) continue;
        char id[16];
        std::snprintf(id, sizeof id, "a%05zu", out.size() + 1);
        const int label = lungs(n[0], n[1], n[2]);
        out.push_back({id, p, label, name_of(names, label)});
      }
  return out;
}

std::vector<CohortTarget> request_targets(const Workspace& ws, const TargetRequest& req) {
  if (req.kind == TargetKind::atlas) return atlas_targets(ws, req.spacing_mm, req.clearance_mm);
  std::vector<planner::Target> list;
  if (req.kind == TargetKind::file) {
    list = planner::read_targets_csv(req.file, req.frame);
  } else {
    for (const auto& found : {a::phantom_targets, a::segmentation_targets})
      if (stdfs::exists(ws(found))) {
        list = planner::read_targets_csv(ws(found), Frame::LPS);
        break;
      }
  }
  if (list.empty()) throw_input("workspace '" + ws.root().string() + "': the scan has no targets");
  const Mask lungs = io::read_mask(ws(a::lungs));
  const json names = region_names(ws);
  std::vector<CohortTarget> out;
  for (const auto& t : list) {
    const int label = lungs.at_world(t.lps, 0);
    out.push_back({t.id, t.lps, label, name_of(names, label)});
  }
  return out;
}

void write_targets(const stdfs::path& dir, const std::vector<CohortTarget>& targets, const TargetRequest& req,
                   const Workspace& ws, const Provenance& provenance) {
  if (targets.empty())
    throw_input("workspace '" + ws.root().string() + "': no target lies in a lobe clear of obstacles" +
                (req.kind == TargetKind::atlas ? " at spacing " + fixed(req.spacing_mm, 1) + " mm" : ""));
  const stdfs::path tmp = dir.string() + ".partial";
  std::error_code ec;
  stdfs::remove_all(tmp, ec);
  fs::ensure_dir(tmp / "shards");
  std::string all = "id,x,y,z,region,region_name\n", shard;
  json per = json::object();
  std::size_t n_shards = 0;
  for (std::size_t i = 0; i < targets.size(); ++i) {
    const auto& t = targets[i];
    const std::string xyz = fixed(t.lps.x()) + "," + fixed(t.lps.y()) + "," + fixed(t.lps.z());
    all += t.id + "," + xyz + "," + std::to_string(t.region) + "," + t.region_name + "\n";
    shard += t.id + "," + xyz + "\n";
    per[t.region_name] = per.value(t.region_name, 0) + 1;
    if ((i + 1) % req.shard_size == 0 || i + 1 == targets.size()) {
      char name[32];
      std::snprintf(name, sizeof name, "%04zu.csv", n_shards++);
      fs::write_text_atomic(tmp / "shards" / name, "id,x,y,z\n" + shard);
      shard.clear();
    }
  }
  fs::write_text_atomic(tmp / "targets.csv", all);
  const Grid g = io::read_grid(ws(a::lungs));
  json j = {{"format", "lungplan.cohort-targets/1"},
            {"kind", req.kind == TargetKind::atlas  ? "atlas"
                     : req.kind == TargetKind::file ? "file"
                                                    : "nodules"},
            {"targets", targets.size()},
            {"shards", n_shards},
            {"shard_size", req.shard_size},
            {"per_region", per},
            {"grid_voxels", g.voxel_count()},
            {"coordinate_system", "LPS"}};
  if (req.kind == TargetKind::atlas) j.update({{"spacing_mm", req.spacing_mm}, {"clearance_mm", req.clearance_mm}});
  write_json_atomic(tmp / "targets.json", stamped(j, provenance));
  stdfs::remove_all(dir, ec);
  stdfs::rename(tmp, dir);
}

std::string outcome_name(Outcome o) {
  switch (o) {
    case Outcome::reached:
      return "reached";
    case Outcome::out_of_reach:
      return "out_of_reach";
    case Outcome::walled_in:
      return "walled_in";
    case Outcome::not_plannable:
      return "not_plannable";
    default:
      return "none";
  }
}

Outcome outcome_of(const json& plan) {
  const std::string status = plan.value("status", "");
  if (status == "found") return Outcome::reached;
  if (status == "invalid_target") return Outcome::not_plannable;
  const json& d = plan.value("details", json::object());
  const std::string miss = d.value("miss", "");
  if (miss == "out_of_reach" || miss == "no_tube_end" || miss == "never_reached_p") return Outcome::out_of_reach;
  if (miss == "tubes_failed") {
    // Most tubes from P ended short of B: the robot's lengths, not obstacles, stopped it.
    const json& c = d.value("counters", json::object());
    long no_b = c.value("tube_no_B", 0L), other = 0;
    for (const char* k : {"tube_vessel_near", "tube_vessel_mid", "tube_vessel_far", "tube_left_airway", "tube_angle",
                          "tube_left_region"})
      other = std::max(other, c.value(k, 0L));
    return no_b >= other ? Outcome::out_of_reach : Outcome::walled_in;
  }
  return Outcome::walled_in;  // walled_in, tube_leaves_lobe, a forward planner's misses
}

namespace {

struct Row {
  const CohortTarget* target = nullptr;
  std::vector<std::string> summary;  // id, found, time_to_first_plan_s, best_cost, planning_time_s, status, reason
  Outcome outcome = Outcome::none;
  std::string miss;
};

// Every shard's summary row by target id, and where its plan file lies. The row's cells by the
// header's names, in the order kShardColumns gives (a column the shard lacks is empty; reason, the
// last, keeps any commas).
constexpr std::array<const char*, 10> kShardColumns{
    "id",     "found",  "time_to_first_plan_s", "best_cost",           "planning_time_s", "status",
    "reason", "margin", "margin_least_mm",      "margin_direction_deg"};
std::map<std::string, std::pair<std::vector<std::string>, stdfs::path>> shard_rows(const stdfs::path& shards) {
  std::map<std::string, std::pair<std::vector<std::string>, stdfs::path>> out;
  std::vector<stdfs::path> dirs;
  for (const auto& e : stdfs::directory_iterator(shards))
    if (e.is_directory()) dirs.push_back(e.path());
  std::sort(dirs.begin(), dirs.end());
  for (const auto& d : dirs) {
    const stdfs::path file = d / a::plan_summary.name;
    std::ifstream in(file);
    if (!in) throw_input("shard '" + d.string() + "' has no " + std::string(a::plan_summary.name) + "; rerun it");
    std::string line;
    std::getline(in, line);
    const auto header = split_csv(line);
    std::vector<int> at(kShardColumns.size(), -1);
    for (std::size_t k = 0; k < kShardColumns.size(); ++k)
      for (std::size_t i = 0; i < header.size(); ++i)
        if (header[i] == kShardColumns[k]) at[k] = int(i);
    for (std::size_t k = 0; k < 7; ++k)
      if (at[k] < 0) throw_input("'" + file.string() + "': no column '" + kShardColumns[k] + "'");
    const auto reason_at = std::size_t(at[6]);
    while (std::getline(in, line)) {
      auto c = split_csv(line);
      if (c.size() < header.size()) throw_input("'" + file.string() + "': a short row");
      for (std::size_t i = header.size(); i < c.size(); ++i) c[reason_at] += "," + c[i];  // the reason's commas
      std::vector<std::string> row(kShardColumns.size());
      for (std::size_t k = 0; k < kShardColumns.size(); ++k)
        if (at[k] >= 0) row[k] = c[std::size_t(at[k])];
      const std::string id = row[0];
      out[id] = {std::move(row), d / (id + std::string(a::plan_extension))};
    }
  }
  return out;
}

// The label of a target reached with a fragile margin (under 2 mm or 3 degrees against some
// error, or not verified: summary.csv's margin is not "robust"), beside the outcomes' 1-4.
constexpr std::uint8_t kReachedFragile = 5;

// The cell of each target (a cube of the lattice spacing, or a ball for listed targets), inside
// the target's own lobe, painted with its label.
void paint(Mask& atlas, const Mask& lungs, const CohortTarget& t, double half, bool cube, std::uint8_t label) {
  const Grid& g = atlas.grid;
  const Vec3 c = g.to_index(t.lps);
  const Mat3 m = g.index_to_world_matrix();
  Index3 lo{}, hi{};
  for (int ax = 0; ax < 3; ++ax) {
    const double h = half / g.spacing[ax] + 1;
    lo[std::size_t(ax)] = std::max<std::int64_t>(0, std::int64_t(std::floor(c[ax] - h)));
    hi[std::size_t(ax)] = std::min<std::int64_t>(g.size[std::size_t(ax)] - 1, std::int64_t(std::ceil(c[ax] + h)));
  }
  for (std::int64_t k = lo[2]; k <= hi[2]; ++k)
    for (std::int64_t j = lo[1]; j <= hi[1]; ++j)
      for (std::int64_t i = lo[0]; i <= hi[0]; ++i) {
        const Vec3 d = m * (Vec3(double(i), double(j), double(k)) - c);
        const bool in = cube ? d.cwiseAbs().maxCoeff() <= half : d.norm() <= half;
        if (in && lungs(i, j, k) == t.region) atlas(i, j, k) = label;
      }
}

// The image axis nearest a world direction.
int axis_along(const Grid& g, const Vec3& w) {
  int best = 0;
  for (int ax = 1; ax < 3; ++ax)
    if (std::abs(g.direction.col(ax).dot(w)) > std::abs(g.direction.col(best).dot(w))) best = ax;
  return best;
}

// One lobe seen from the front: each pixel the commonest label along the line of sight
// through the lobe (green reached robustly, yellow reached with a fragile margin, orange out of
// reach, red walled in, blue not plannable);
// the lobe's voxels without a target cell light grey, the other lobes dark grey.
cv::Mat lobe_view(const Mask& atlas, const Mask& lungs, int label) {
  const Grid& g = lungs.grid;
  const int u = axis_along(g, Vec3::UnitX()), v = axis_along(g, Vec3::UnitZ()), w = 3 - u - v;
  const bool flip_u = g.direction.col(u).dot(Vec3::UnitX()) < 0;  // the patient's right on the left
  const bool flip_v = g.direction.col(v).dot(Vec3::UnitZ()) > 0;  // superior at the top
  const auto nu = int(g.size[std::size_t(u)]), nv = int(g.size[std::size_t(v)]), nw = int(g.size[std::size_t(w)]);
  cv::Mat img(nv, nu, CV_8UC3, cv::Scalar(0, 0, 0));
  static const cv::Vec3b colour[] = {{200, 200, 200}, {60, 180, 60},  {40, 150, 250},
                                     {50, 50, 220},   {220, 120, 40}, {40, 220, 230}};  // BGR
  constexpr int kLabels = 6;
  for (int iv = 0; iv < nv; ++iv)
    for (int iu = 0; iu < nu; ++iu) {
      int counts[kLabels] = {0, 0, 0, 0, 0, 0}, other = 0;
      for (int iw = 0; iw < nw; ++iw) {
        Index3 n{};
        n[std::size_t(u)] = iu, n[std::size_t(v)] = iv, n[std::size_t(w)] = iw;
        const int l = lungs(n[0], n[1], n[2]);
        if (l == label)
          ++counts[atlas(n[0], n[1], n[2])];
        else if (l != 0)
          ++other;
      }
      const int best = int(std::max_element(counts + 1, counts + kLabels) - counts);
      cv::Vec3b px = counts[best] > 0 ? colour[best] : counts[0] > 0 ? colour[0] : cv::Vec3b(70, 70, 70);
      if (counts[0] + counts[best] == 0 && other == 0) px = cv::Vec3b(0, 0, 0);
      img.at<cv::Vec3b>(flip_v ? nv - 1 - iv : iv, flip_u ? nu - 1 - iu : iu) = px;
    }
  // Square pixels of 1 mm, or 2 for a small volume.
  const double px = nu * g.spacing[u] < 400 ? 2 : 1;
  cv::Mat out;
  cv::resize(img, out, cv::Size(std::max(1, int(px * nu * g.spacing[u])), std::max(1, int(px * nv * g.spacing[v]))), 0,
             0, cv::INTER_NEAREST);
  return out;
}

// The share reached per lobe, and each lobe's PNG (named in `per`).
void write_lobe_views(const AtlasRequest& req, const Mask& atlas, const Mask& lungs, json& per) {
  for (auto& [name, r] : per.items()) {
    const int n = r["targets"].get<int>(), reached = r.value("reached", 0);
    r["reached_share"] = n > 0 ? double(reached) / n : 0.0;
    if (r["label"].get<int>() == 0) continue;
    std::string file = "atlas-" + name + ".png";
    std::replace(file.begin(), file.end(), ' ', '_');
    const std::string title = req.scan + ", robot " + req.robot + ", " + name + ": " +
                              fixed(100.0 * r["reached_share"].get<double>(), 0) + " % of " + std::to_string(n) +
                              " reached, green reached, orange out of reach, red walled in, blue not plannable";
    draw::write_png(req.out / file, draw::titled(lobe_view(atlas, lungs, r["label"].get<int>()), title));
    r["png"] = file;
  }
}

std::string csv_cell(std::string s) {
  std::replace(s.begin(), s.end(), ',', ';');
  return s;
}

}  // namespace

json write_atlas(const Workspace& ws, const AtlasRequest& req, const Provenance& provenance) {
  const auto targets = read_cohort_targets(req.targets_dir / "targets.csv");
  const json tj = read_json_file(req.targets_dir / "targets.json");
  const bool lattice = tj.value("kind", "") == "atlas";
  const double half = lattice ? 0.5 * tj.value("spacing_mm", 10.0) : 2.5;
  const auto rows = shard_rows(req.shards_dir);
  const Mask lungs = io::read_mask(ws(a::lungs));
  Mask atlas(lungs.grid, 0);
  json per = json::object();
  std::string csv =
      "scan,robot,target,x,y,z,found,time_to_first_plan_s,cost,reason,region,outcome,miss,planning_time_s,margin,"
      "margin_least_mm,margin_direction_deg\n";
  for (const auto& t : targets) {
    const auto it = rows.find(t.id);
    if (it == rows.end())
      throw_input("no shard in '" + req.shards_dir.string() + "' planned target " + t.id + "; rerun the workflow");
    const auto& c = it->second.first;
    json plan = {{"status", c[5]}};
    if (c[5] != "found" && c[5] != "invalid_target") plan = read_json_file(it->second.second);
    const Outcome o = outcome_of(plan);
    const std::string miss = c[5] == "found" ? "" : plan.value("details", json::object()).value("miss", c[5]);
    // Reached robustly: its plan's margin reaches the fragile limits (planner/margin.hpp, summary.csv).
    const bool robust = o == Outcome::reached && c[7] == "robust";
    paint(atlas, lungs, t, half, lattice, o == Outcome::reached && !robust ? kReachedFragile : std::uint8_t(o));
    json& r = per[t.region_name];
    if (r.is_null()) r = {{"label", t.region}, {"targets", 0}, {"misses", json::object()}};
    r["targets"] = r["targets"].get<int>() + 1;
    r[outcome_name(o)] = r.value(outcome_name(o), 0) + 1;
    if (robust) r["reached_robust"] = r.value("reached_robust", 0) + 1;
    if (!miss.empty()) r["misses"][miss] = r["misses"].value(miss, 0) + 1;
    const bool found = c[1] == "1";
    csv += req.scan + "," + req.robot + "," + t.id + "," + fixed(t.lps.x()) + "," + fixed(t.lps.y()) + "," +
           fixed(t.lps.z()) + "," + c[1] + "," + (found ? c[2] : "") + "," + (found ? c[3] : "") + "," +
           csv_cell(c[6]) + "," + csv_cell(t.region_name) + "," + outcome_name(o) + "," + miss + "," + c[4] + "," +
           c[7] + "," + c[8] + "," + c[9] + "\n";
  }
  fs::ensure_dir(req.out);
  fs::write_text_atomic(req.out / "results.csv", csv);
  io::write(req.out / "atlas.nii.gz", atlas, provenance);
  write_lobe_views(req, atlas, lungs, per);
  json out = {{"format", "lungplan.cohort-atlas/1"},
              {"scan", req.scan},
              {"robot", req.robot},
              {"targets", targets.size()},
              {"kind", tj.value("kind", "")},
              {"labels",
               {{"0", "no target"},
                {"1", "reached, robust margin (at least 2 mm and 3 deg against every error)"},
                {"5", "reached, fragile margin (under 2 mm or 3 deg, or not verified)"},
                {"2", "out of reach"},
                {"3", "walled in"},
                {"4", "not plannable (too near an obstacle)"}}},
              {"per_region", per}};
  if (lattice) out["spacing_mm"] = tj["spacing_mm"];
  write_json_atomic(req.out / "atlas.json", stamped(out, provenance));
  return out;
}

}  // namespace lungplan::cohort
