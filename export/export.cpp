#include <algorithm>
#include <cmath>
#include <cstdio>
#include <future>

#include <opencv2/imgproc.hpp>

#include "core/error.hpp"
#include "core/fs.hpp"
#include "core/io.hpp"
#include "core/progress.hpp"
#include "export/scene.hpp"
#include "export/surface.hpp"
#include "export/write.hpp"
#include "segmentation/qc.hpp"

namespace lungplan::exporter {

namespace a = artifacts;
namespace stdfs = std::filesystem;

namespace {

const std::array<float, 3> kAirway{0.93f, 0.82f, 0.62f}, kVessel{0.8f, 0.1f, 0.1f}, kLung{0.7f, 0.72f, 0.78f},
    kNodule{1.0f, 0.55f, 0.1f}, kBronch{0.15f, 0.35f, 1.0f}, kTube{0.0f, 0.9f, 0.9f}, kNeedle{0.1f, 0.7f, 0.1f},
    kTarget{0.9f, 0.1f, 0.1f};

std::vector<std::pair<Format, std::string>> formats(const Settings& s) {
  std::vector<std::pair<Format, std::string>> f;
  if (s.obj) f.push_back({Format::obj, ".obj"});
  if (s.stl) f.push_back({Format::stl, ".stl"});
  if (s.ply) f.push_back({Format::ply, ".ply"});
  return f;
}

}  // namespace

cv::Mat render(const std::vector<const Mesh*>& meshes, const Vec3& view, const Vec3& up, const std::string& title) {
  // Seen from -view: patient right on the image's left from the front, anterior on the right from the right.
  const Vec3 d = view.normalized(), right = d.cross(up).normalized(), u = right.cross(d).normalized();
  Vec3 lo = Vec3::Constant(1e30), hi = Vec3::Constant(-1e30);
  for (const Mesh* m : meshes)
    for (const auto& v : m->vertices) {
      const Vec3 q(v.dot(right), v.dot(u), v.dot(d));
      lo = lo.cwiseMin(q), hi = hi.cwiseMax(q);
    }
  const int size = 512;
  const double scale = (size - 20) / std::max(hi.x() - lo.x(), hi.y() - lo.y());
  cv::Mat img(size, size, CV_8UC3, cv::Scalar(25, 25, 25));
  cv::Mat depth(size, size, CV_32F, cv::Scalar(1e30f));
  for (const Mesh* m : meshes) {
    const bool see_through = m->opacity < 0.99f;
    for (const auto& t : m->triangles) {
      Vec3 p[3];
      for (int k = 0; k < 3; ++k) {
        const Vec3& v = m->vertices[std::size_t(t[std::size_t(k)])];
        p[k] = Vec3(10 + (v.dot(right) - lo.x()) * scale, 10 + (hi.y() - v.dot(u)) * scale, v.dot(d));
      }
      const Vec3 wn = (m->vertices[std::size_t(t[1])] - m->vertices[std::size_t(t[0])])
                          .cross(m->vertices[std::size_t(t[2])] - m->vertices[std::size_t(t[0])]);
      if (wn.norm() < 1e-12) continue;
      const double shade = 0.35 + 0.65 * std::abs(wn.normalized().dot(d));
      const auto c = m->colours.size() == m->vertices.size() ? m->colours[std::size_t(t[0])] : m->colour;
      const cv::Vec3b col(uchar(255 * c[2] * shade), uchar(255 * c[1] * shade), uchar(255 * c[0] * shade));
      const int x0 = std::max(0, int(std::floor(std::min({p[0].x(), p[1].x(), p[2].x()})))),
                x1 = std::min(size - 1, int(std::ceil(std::max({p[0].x(), p[1].x(), p[2].x()})))),
                y0 = std::max(0, int(std::floor(std::min({p[0].y(), p[1].y(), p[2].y()})))),
                y1 = std::min(size - 1, int(std::ceil(std::max({p[0].y(), p[1].y(), p[2].y()}))));
      const double area = (p[1].x() - p[0].x()) * (p[2].y() - p[0].y()) - (p[2].x() - p[0].x()) * (p[1].y() - p[0].y());
      if (std::abs(area) < 1e-12) continue;
      for (int y = y0; y <= y1; ++y)
        for (int x = x0; x <= x1; ++x) {
          const double px = x + 0.5, py = y + 0.5;
          const double w0 = ((p[1].x() - px) * (p[2].y() - py) - (p[2].x() - px) * (p[1].y() - py)) / area;
          const double w1 = ((p[2].x() - px) * (p[0].y() - py) - (p[0].x() - px) * (p[2].y() - py)) / area;
          const double w2 = 1 - w0 - w1;
          if (w0 < 0 || w1 < 0 || w2 < 0) continue;
          const float z = float(w0 * p[0].z() + w1 * p[1].z() + w2 * p[2].z());
          if (z >= depth.at<float>(y, x)) continue;
          cv::Vec3b& out = img.at<cv::Vec3b>(y, x);
          if (see_through) {
            for (int ch = 0; ch < 3; ++ch) out[ch] = uchar(0.85 * out[ch] + 0.15 * col[ch]);
          } else {
            out = col;
            depth.at<float>(y, x) = z;
          }
        }
    }
  }
  return segmentation::titled(img, title);
}

namespace {

void draw_path(segmentation::SliceView& v, const std::vector<planner::Pose>& poses, std::array<float, 3> c,
               int thickness) {
  std::vector<cv::Point> pts;
  for (const auto& q : poses) pts.push_back(v.project(q.p));
  cv::polylines(v.image, pts, false, cv::Scalar(255 * c[2], 255 * c[1], 255 * c[0]), thickness, cv::LINE_AA);
}

}  // namespace

std::string review_caption(const planner::Plan& plan) {
  const json m = plan.details.value("verification", json::object());
  auto num = [&](const char* key, double fallback) {
    return m.contains(key) && m[key].is_number() ? m[key].get<double>() : fallback;
  };
  auto fixed = [](double v, int digits) {
    char buf[32];
    std::snprintf(buf, sizeof buf, "%.*f", digits, v);
    return std::string(buf);
  };
  std::string c = plan.id + ": tube " + fixed(num("tube_length_mm", plan.tube_length()), 1) + " mm, needle " +
                  fixed(num("needle_length_mm", plan.needle_length()), 1) + " mm";
  if (m.contains("piercing_angle_deg")) c += ", piercing " + fixed(num("piercing_angle_deg", 0), 0) + " deg";
  if (m.contains("needle_clearance_mm")) c += ", needle clearance " + fixed(num("needle_clearance_mm", 0), 1) + " mm";
  c += ", cost " + fixed(plan.cost, 2);
  if (const int f = int(num("tube_fissure_crossings", 0)); f > 0)
    c += ", tube crosses " + std::to_string(f) + (f == 1 ? " fissure" : " fissures");
  // The tube outside the lung or the target's lobe beyond the airway wall (0 under the lobe rule),
  // always shown, with the rule it was planned under.
  if (m.contains("tube_outside_region_mm"))
    c += ", tube outside the lobe " + fixed(num("tube_outside_region_mm", 0), 1) + " mm beyond the airway wall (rule " +
         m.value("tube_region_rule", std::string("vessels")) + ")";
  else if (const double out = num("tube_outside_lung_mm", 0); out >= 1.0)
    c += ", tube " + fixed(out, 0) + " mm outside the lung";
  return c;
}

ExportReport export_workspace(const Workspace& ws, const stdfs::path* ct_path, const Settings& s,
                              const RobotSettings& robot, const Provenance& provenance) {
  ExportReport out;
  const stdfs::path dir = ws.folder(a::meshes_dir);
  const auto mesh_rel = [](const std::string& file) { return rel(a::meshes_dir, file); };
  fs::ensure_dir(dir);
  const Mask lungs = io::read_mask(ws(a::lungs));
  const Mask airways = io::read_mask_on_grid(ws(a::airways), lungs.grid);
  const Mask vessels = io::read_mask_on_grid(ws(a::vessels), lungs.grid);
  const bool have_nodules = stdfs::exists(ws(a::nodules));
  const Mask nodules = have_nodules ? io::read_mask_on_grid(ws(a::nodules), lungs.grid) : Mask();
  const FloatVolume risk = io::read_float(ws(a::risk));
  json names = stdfs::exists(ws(a::label_names)) ? read_json_file(ws(a::label_names)).value("lungs", json::object())
                                                 : json::object();
  SurfaceOptions so;
  so.smoothing_iterations = int(s.smoothing_iterations);
  so.keep_ratio = s.decimation_ratio;
  so.cgal = s.decimator == Decimator::cgal;
  // Anatomy surfaces, two at a time.
  struct Job {
    std::string name;
    const Mask* mask;
    int label;
    std::array<float, 3> colour;
    float opacity;
  };
  std::vector<Job> jobs{{"airways", &airways, 0, kAirway, 1.0f}, {"vessels", &vessels, 0, kVessel, 1.0f}};
  std::uint8_t top = 0;
  for (auto v : lungs.data) top = std::max(top, v);
  for (int l = 1; l <= top; ++l) {
    std::string n =
        names.contains(std::to_string(l)) ? names[std::to_string(l)].get<std::string>() : "lung " + std::to_string(l);
    std::replace(n.begin(), n.end(), ' ', '_');
    jobs.push_back({"lungs_" + n, &lungs, l, kLung, 0.25f});
  }
  if (have_nodules) jobs.push_back({"nodules", &nodules, 0, kNodule, 1.0f});
  std::vector<Mesh> anatomy(jobs.size());
  {
    Progress progress("anatomy surfaces", jobs.size());
    std::vector<std::future<void>> running;
    for (std::size_t i = 0; i < jobs.size(); ++i) {
      running.push_back(std::async(std::launch::async, [&, i] {
        anatomy[i] = surface(*jobs[i].mask, jobs[i].label, so);
        anatomy[i].name = jobs[i].name;
        anatomy[i].colour = jobs[i].colour;
        anatomy[i].opacity = jobs[i].opacity;
        progress.advance();
      }));
      if (running.size() == 2 || i + 1 == jobs.size()) {
        for (auto& r : running) r.get();
        running.clear();
      }
    }
  }
  json counts = json::object();
  std::vector<const Mesh*> scene;
  for (const auto& m : anatomy) {
    if (m.triangles.empty()) continue;
    counts[m.name] = m.triangles.size();
    scene.push_back(&m);
    for (const auto& [f, ext] : formats(s))
      for (const auto& file : write_meshes(dir / (m.name + ext), {&m}, f, provenance))
        out.files.push_back(mesh_rel(file));
  }
  std::vector<Mesh> extras;
  if (s.cylinders) {
    const auto reach = skeleton::Reach::read(ws(a::reach));
    Mesh b, p;
    b.name = "B";
    p.name = "P";
    for (const auto& c : reach.b) b.append(cylinder("B", c, {1.0f, 0.9f, 0.1f}, 0.5f));
    for (const auto& c : reach.p) p.append(cylinder("P", c, {0.1f, 0.5f, 0.1f}, 0.15f));
    b.colour = {1.0f, 0.9f, 0.1f}, b.opacity = 0.5f, p.colour = {0.1f, 0.5f, 0.1f}, p.opacity = 0.15f;
    extras.push_back(std::move(b));
    extras.push_back(std::move(p));
  }
  // Plans.
  std::vector<planner::Plan> plans;
  for (const auto& file : ws.plan_files()) {
    const json j = read_json_file(file);
    if (j.value("status", "") == "found") plans.push_back(planner::Plan::from_json(j, file.string()));
  }
  std::sort(plans.begin(), plans.end(), [](const auto& a, const auto& b) { return a.id < b.id; });
  std::vector<std::vector<Mesh>> plan_sets;
  for (const auto& plan : plans) {
    std::vector<float> needle_risk;
    for (const auto& q : plan.needle) needle_risk.push_back(risk.at_world(q.p, 0.0f));
    plan_sets.push_back(plan_meshes(plan, robot, needle_risk));
    std::vector<const Mesh*> ptrs;
    for (const auto& m : plan_sets.back()) ptrs.push_back(&m);
    for (const auto& [f, ext] : formats(s))
      for (const auto& file : write_meshes(dir / ("plan_" + plan.id + ext), ptrs, f, provenance))
        out.files.push_back(mesh_rel(file));
    const std::pair<const char*, std::pair<const std::vector<planner::Pose>*, std::array<float, 3>>> stages[] = {
        {"bronchoscope", {&plan.bronchoscope, kBronch}},
        {"tube", {&plan.tube, kTube}},
        {"needle", {&plan.needle, kNeedle}}};
    for (const auto& [stage, what] : stages) {
      const std::string file = "plan_" + plan.id + "_" + stage + ".mrk.json";
      write_json_atomic(dir / file, markup_curve(plan.id + "_" + stage, *what.first, what.second, 1.0));
      out.files.push_back(mesh_rel(file));
    }
    const std::string target_file = "plan_" + plan.id + "_target.mrk.json";
    write_json_atomic(dir / target_file, markup_point(plan.id + "_target", plan.target, kTarget));
    out.files.push_back(mesh_rel(target_file));
  }
  if (s.gltf) {
    std::vector<const Mesh*> all = scene;
    for (const auto& set : plan_sets)
      for (const auto& m : set) all.push_back(&m);
    for (const auto& m : extras) all.push_back(&m);
    for (const auto& file : write_meshes(dir / a::scene.name, all, Format::glb, provenance))
      out.files.push_back(mesh_rel(file));
  }
  // Review images.
  if (s.images && !plans.empty()) {
    Progress progress("review images", plans.size());
    const stdfs::path review = ws.folder(a::review_dir);
    fs::ensure_dir(review);
    CtVolume ct;
    if (ct_path && stdfs::exists(*ct_path)) ct = io::read_ct(*ct_path);
    segmentation::SliceLayers layers;
    layers.ct = ct.empty() ? nullptr : &ct;
    layers.lungs = &lungs;
    layers.airways = &airways;
    layers.vessels = &vessels;
    const Grid& g = ct.empty() ? lungs.grid : ct.grid;
    for (std::size_t i = 0; i < plans.size(); ++i) {
      const auto& plan = plans[i];
      std::vector<cv::Mat> slices;
      const std::pair<const char*, std::pair<Vec3, Vec3>> views[] = {{"axial", {Vec3::UnitX(), Vec3::UnitY()}},
                                                                     {"coronal", {Vec3::UnitX(), -Vec3::UnitZ()}},
                                                                     {"sagittal", {Vec3::UnitY(), -Vec3::UnitZ()}}};
      for (const auto& [name, axes] : views) {
        auto v = segmentation::render_slice(layers, g, plan.target, axes.first, axes.second);
        draw_path(v, plan.bronchoscope, kBronch, 3);
        draw_path(v, plan.tube, kTube, 2);
        draw_path(v, plan.needle, kNeedle, 2);
        cv::circle(v.image, v.project(plan.target), 5, cv::Scalar(30, 30, 230), 2, cv::LINE_AA);
        slices.push_back(segmentation::titled(v.image, plan.id + " " + name + " (plan projected)"));
      }
      std::vector<const Mesh*> view_meshes = scene;
      for (const auto& m : plan_sets[i]) view_meshes.push_back(&m);
      const cv::Mat renders = segmentation::side_by_side(
          {render(view_meshes, Vec3::UnitY(), Vec3::UnitZ(), plan.id + " 3D, from the front"),
           render(view_meshes, Vec3::UnitX(), Vec3::UnitZ(), plan.id + " 3D, from the right")});
      const cv::Mat row = segmentation::side_by_side(slices);
      cv::Mat sheet(row.rows + renders.rows + 4, std::max(row.cols, renders.cols), CV_8UC3, cv::Scalar(30, 30, 30));
      row.copyTo(sheet(cv::Rect(0, 0, row.cols, row.rows)));
      renders.copyTo(sheet(cv::Rect(0, row.rows + 4, renders.cols, renders.rows)));
      segmentation::write_png(review / (plan.id + ".png"), segmentation::titled(sheet, review_caption(plan)));
      out.files.push_back(rel(a::review_dir, plan.id + ".png"));
      progress.advance();
    }
  }
  out.summary = {{"triangles", counts}, {"plans", plans.size()}, {"files", out.files.size()}};
  return out;
}

}  // namespace lungplan::exporter
