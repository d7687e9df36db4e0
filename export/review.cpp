// Review sheets: software renderings of the anatomy with the plan drawn over it, slices through
// the target, a legend, orientation letters, a scale bar and the plan's numbers.
#include <algorithm>
#include <cmath>
#include <cstdio>

#include <opencv2/imgproc.hpp>

#include "draw/draw.hpp"
#include "export/scene.hpp"
#include "planner/margin.hpp"

namespace lungplan::exporter {

namespace {

cv::Scalar bgr(std::array<float, 3> c) { return {255.0 * c[2], 255.0 * c[1], 255.0 * c[0]}; }

// The anatomical letters of a direction in LPS (L +x, P +y, S +z), strongest first: "L", "PS".
std::string letters(const Vec3& d) {
  const char pos[3] = {'L', 'P', 'S'}, neg[3] = {'R', 'A', 'I'};
  std::array<int, 3> order{0, 1, 2};
  std::sort(order.begin(), order.end(), [&](int a, int b) { return std::abs(d[a]) > std::abs(d[b]); });
  std::string s;
  for (int k : order)
    if (std::abs(d[k]) > 0.38) s += d[k] > 0 ? pos[k] : neg[k];
  return s;
}

struct Projection {
  Vec3 right, up, depth;
  Vec3 lo, hi;  // the framed box in (right, up, depth)
  double scale = 1;
  int size = 512;
  Vec3 operator()(const Vec3& v) const {
    return {10 + (v.dot(right) - lo.x()) * scale, 10 + (hi.y() - v.dot(up)) * scale, v.dot(depth)};
  }
};

// Fills one mesh into the image with a z-buffer; see-through meshes blend and leave the depth.
void rasterise(const Mesh& m, const Projection& pr, double shade_floor, cv::Mat& img, cv::Mat& depth) {
  const bool see_through = m.opacity < 0.99f;
  const int size = img.cols;
  for (const auto& t : m.triangles) {
    Vec3 p[3];
    for (int k = 0; k < 3; ++k) p[k] = pr(m.vertices[std::size_t(t[std::size_t(k)])]);
    const Vec3 wn = (m.vertices[std::size_t(t[1])] - m.vertices[std::size_t(t[0])])
                        .cross(m.vertices[std::size_t(t[2])] - m.vertices[std::size_t(t[0])]);
    if (wn.norm() < 1e-12) continue;
    const double shade = shade_floor + (1 - shade_floor) * std::abs(wn.normalized().dot(pr.depth));
    const auto c = m.has_vertex_colours() ? m.colours[std::size_t(t[0])] : m.colour;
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

void put_text(cv::Mat& img, const std::string& s, cv::Point at, double scale = 0.5) {
  cv::putText(img, s, at, cv::FONT_HERSHEY_SIMPLEX, scale, cv::Scalar(0, 0, 0), 3, cv::LINE_AA);
  cv::putText(img, s, at, cv::FONT_HERSHEY_SIMPLEX, scale, cv::Scalar(235, 235, 235), 1, cv::LINE_AA);
}

// Letters at the four edges: what lies that way in the patient.
void orientation_letters(cv::Mat& img, const Projection& pr) {
  const int s = img.cols;
  put_text(img, letters(pr.right), {s - 10 - 12 * int(letters(pr.right).size()), s / 2}, 0.6);
  put_text(img, letters(-pr.right), {6, s / 2}, 0.6);
  put_text(img, letters(pr.up), {s / 2 - 6, 22}, 0.6);
  put_text(img, letters(-pr.up), {s / 2 - 6, s - 8}, 0.6);
}

// A bar of a round length (1, 2 or 5 times a power of ten) near a fifth of the width.
void scale_bar(cv::Mat& img, double px_per_mm) {
  const double want = img.cols / 5.0 / px_per_mm;
  const double p10 = std::pow(10.0, std::floor(std::log10(want)));
  double mm = p10;
  for (double f : {1.0, 2.0, 5.0})
    if (f * p10 <= want) mm = f * p10;
  const int len = int(std::lround(mm * px_per_mm)), y = img.rows - 30;
  cv::line(img, {14, y}, {14 + len, y}, cv::Scalar(0, 0, 0), 5);
  cv::line(img, {14, y}, {14 + len, y}, cv::Scalar(240, 240, 240), 3);
  char buf[32];
  std::snprintf(buf, sizeof buf, "%g mm", mm);
  put_text(img, buf, {14, y - 8});
}

}  // namespace

cv::Mat render(const std::vector<const Mesh*>& meshes, const Vec3& view, const Vec3& up, const std::string& title,
               const RenderOptions& options) {
  // Seen from -view: patient right on the image's left from the front, anterior on the right from the right.
  Projection pr;
  pr.depth = view.normalized();
  pr.right = pr.depth.cross(up).normalized();
  pr.up = pr.right.cross(pr.depth).normalized();
  pr.size = options.size;
  pr.lo = Vec3::Constant(1e30), pr.hi = Vec3::Constant(-1e30);
  const auto extend = [&](const Vec3& v) {
    const Vec3 q(v.dot(pr.right), v.dot(pr.up), v.dot(pr.depth));
    pr.lo = pr.lo.cwiseMin(q), pr.hi = pr.hi.cwiseMax(q);
  };
  if (!options.frame.empty()) {
    for (const auto& v : options.frame) extend(v);
    const double grow = std::max(0.0, options.frame_min_mm - 2 * options.frame_margin_mm);
    for (int k = 0; k < 2; ++k) {
      const double short_by = std::max(0.0, grow - (pr.hi[k] - pr.lo[k]));
      pr.lo[k] -= options.frame_margin_mm + 0.5 * short_by, pr.hi[k] += options.frame_margin_mm + 0.5 * short_by;
    }
  } else {
    for (const Mesh* m : meshes)
      for (const auto& v : m->vertices) extend(v);
    for (const Mesh* m : options.overlay)
      for (const auto& v : m->vertices) extend(v);
  }
  const double w = pr.hi.x() - pr.lo.x(), h = pr.hi.y() - pr.lo.y();
  pr.scale = (pr.size - 20) / std::max(std::max(w, h), 1e-6);
  // Centre the box in the square.
  pr.lo.x() -= 0.5 * (std::max(w, h) - w), pr.hi.y() += 0.5 * (std::max(w, h) - h);
  cv::Mat img(pr.size, pr.size, CV_8UC3, cv::Scalar(25, 25, 25));
  cv::Mat depth(pr.size, pr.size, CV_32F, cv::Scalar(1e30f));
  for (const Mesh* m : meshes) rasterise(*m, pr, 0.35, img, depth);
  // The plan last, over the anatomy (its own depth test among its stages), lightly shaded so its
  // colours stay those of the legend.
  depth.setTo(cv::Scalar(1e30f));
  for (const Mesh* m : options.overlay) rasterise(*m, pr, 0.75, img, depth);
  if (options.annotate) {
    orientation_letters(img, pr);
    scale_bar(img, pr.scale);
  }
  return draw::titled(img, title);
}

cv::Mat legend(const std::vector<std::pair<std::string, std::array<float, 3>>>& entries, int width) {
  const int row = 22, per_row = std::max(1, width / 170);
  const int rows = int(entries.size() + std::size_t(per_row) - 1) / per_row;
  cv::Mat img(rows * row + 8, width, CV_8UC3, cv::Scalar(30, 30, 30));
  for (std::size_t i = 0; i < entries.size(); ++i) {
    const int x = 8 + int(i % std::size_t(per_row)) * 170, y = 6 + int(i / std::size_t(per_row)) * row;
    cv::rectangle(img, {x, y}, {x + 24, y + 14}, bgr(entries[i].second), cv::FILLED);
    cv::putText(img, entries[i].first, {x + 30, y + 12}, cv::FONT_HERSHEY_SIMPLEX, 0.45, cv::Scalar(230, 230, 230), 1,
                cv::LINE_AA);
  }
  return img;
}

std::vector<ReviewView> review_views(const planner::Plan& plan) {
  // The stages' directions the views should see across: the tube's and the needle's chord.
  std::vector<Vec3> dirs;
  const auto chord = [&](const std::vector<planner::Pose>& poses) {
    if (poses.size() >= 2 && (poses.back().p - poses.front().p).norm() > 1e-6)
      dirs.push_back((poses.back().p - poses.front().p).normalized());
  };
  chord(plan.tube);
  chord(plan.needle);
  if (!plan.bronchoscope.empty()) {
    std::vector<planner::Pose> tail(
        plan.bronchoscope.end() - std::ptrdiff_t(std::min<std::size_t>(plan.bronchoscope.size(), 12)),
        plan.bronchoscope.end());
    chord(tail);
  }
  // Candidates: eight around the patient, level and 45 degrees above and below; camera names.
  const char* around[8] = {"front", "front-left", "left", "back-left", "back", "back-right", "right", "front-right"};
  std::vector<ReviewView> candidates;
  for (int e = -1; e <= 1; ++e)
    for (int k = 0; k < 8; ++k) {
      const double a = M_PI / 4 * k, el = M_PI / 4 * e;
      // Camera at angle a from the front (-y, anterior) toward the patient's left (+x).
      const Vec3 camera(std::sin(a) * std::cos(el), -std::cos(a) * std::cos(el), std::sin(el));
      const std::string where = std::string(around[k]) + (e > 0 ? ", above" : e < 0 ? ", below" : "");
      candidates.push_back({-camera, Vec3::UnitZ(), "from the " + where});
    }
  const auto score = [&](const Vec3& v) {
    double s = 1;
    for (const Vec3& d : dirs) s = std::min(s, std::sqrt(std::max(0.0, 1 - std::pow(d.dot(v), 2))));
    return s;
  };
  // Level views first among equals (the reviewer's usual ones); the second at least 60 degrees off.
  std::size_t best = 8;
  for (std::size_t i = 0; i < candidates.size(); ++i)
    if (score(candidates[i].direction) > score(candidates[best].direction) + 0.05) best = i;
  std::size_t second = best;
  double second_score = -1;
  for (std::size_t i = 0; i < candidates.size(); ++i) {
    if (std::abs(candidates[i].direction.dot(candidates[best].direction)) > 0.5) continue;
    const double s = score(candidates[i].direction) + (i >= 8 && i < 16 ? 0.05 : 0.0);
    if (s > second_score) second_score = s, second = i;
  }
  return {candidates[best], candidates[second]};
}

std::vector<Vec3> review_frame(const planner::Plan& plan) {
  std::vector<Vec3> points{plan.target};
  for (const auto* stage : {&plan.tube, &plan.needle})
    for (const auto& q : *stage) points.push_back(q.p);
  return points;
}

namespace {

std::string fixed(double v, int digits) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.*f", digits, v);
  return buf;
}

// One of the verifier's measures in a plan file, or `fallback` where it has none.
double measure(const json& m, const char* key, double fallback) {
  return m.contains(key) && m[key].is_number() ? m[key].get<double>() : fallback;
}

double path_length(const std::vector<planner::Pose>& poses) {
  double s = 0;
  for (std::size_t i = 1; i < poses.size(); ++i) s += (poses[i].p - poses[i - 1].p).norm();
  return s;
}

}  // namespace

std::string cost_unit(const std::string& cost_kind) {
  if (cost_kind == "length") return "mm";
  if (cost_kind == "clearance") return "mm x clearance penalty";
  if (cost_kind == "margin") return "(mm x vessel risk + 1) / (1 + margin)";
  if (cost_kind == "robust") return "mm x vessel risk, robust";
  return "mm x vessel risk";
}

std::vector<std::pair<std::string, std::string>> plan_numbers(const planner::Plan& plan,
                                                              const CaptionContext& context) {
  const json m = plan.details.value("verification", json::object());
  const Vec3& t = plan.target;
  std::vector<std::pair<std::string, std::string>> out;
  if (!context.region.empty()) out.push_back({"region", context.region});
  out.push_back({"target (LPS)", "(" + fixed(t.x(), 1) + ", " + fixed(t.y(), 1) + ", " + fixed(t.z(), 1) + ") mm"});
  out.push_back({"target (RAS)", "(" + fixed(-t.x(), 1) + ", " + fixed(-t.y(), 1) + ", " + fixed(t.z(), 1) + ") mm"});
  if (!plan.found()) return out;
  // The robustness margin first: whether the plan survives the procedure's errors.
  if (const auto margin = planner::summarize_margin(plan.details.value("margin", json())); margin.present)
    out.push_back({"margin", margin.text()});
  // The stages the plan has: a plan from a given needle pose has the needle alone.
  if (plan.given_start)
    out.push_back(
        {"needle only", "from its start pose (" + fixed(plan.start_clearance_waived_mm(), 1) + " mm round it waived)"});
  if (!plan.bronchoscope.empty()) {
    out.push_back({"bronchoscope", fixed(path_length(plan.bronchoscope), 1) + " mm"});
    if (m.contains("bronchoscope_min_bend_radius_mm"))
      out.push_back({"bronchoscope's tightest bend",
                     fixed(measure(m, "bronchoscope_min_bend_radius_mm", 0), 1) + " mm, " +
                         fixed(measure(m, "bronchoscope_min_clearance_mm", 0), 1) + " mm of room to the wall"});
  }
  if (!plan.tube.empty()) out.push_back({"tube", fixed(measure(m, "tube_length_mm", plan.tube_length()), 1) + " mm"});
  out.push_back({"needle", fixed(measure(m, "needle_length_mm", plan.needle_length()), 1) + " mm"});
  if (m.contains("piercing_angle_deg"))
    out.push_back({"piercing angle", fixed(measure(m, "piercing_angle_deg", 0), 1) + " deg"});
  if (m.contains("needle_clearance_mm"))
    out.push_back({"needle clearance", fixed(measure(m, "needle_clearance_mm", 0), 2) + " mm"});
  if (m.contains("needle_min_radius_mm"))
    out.push_back({"needle's tightest radius", fixed(measure(m, "needle_min_radius_mm", 0), 1) + " mm"});
  out.push_back({"cost", fixed(plan.cost, 3) + " " + cost_unit(context.cost_kind)});
  if (m.contains("tube_outside_region_mm"))
    out.push_back({"tube outside the lobe", fixed(measure(m, "tube_outside_region_mm", 0), 1) + " mm (rule " +
                                                m.value("tube_region_rule", std::string("vessels")) + ")"});
  return out;
}

std::vector<std::pair<std::string, std::string>> index_numbers(const planner::Plan& plan,
                                                               const CaptionContext& context) {
  std::vector<std::pair<std::string, std::string>> out;
  if (!plan.found()) return out;
  const json m = plan.details.value("verification", json::object());
  if (const auto margin = planner::summarize_margin(plan.details.value("margin", json())); margin.present) {
    // A margin cut short by its time limit is a lower bound; one without witnesses is no number.
    const std::string at_least = margin.complete ? "" : ">= ";
    const bool numbers = margin.witnessed;
    out.push_back({"margin, least (mm)", numbers ? at_least + fixed(margin.least_mm, 1) : "unverified"});
    out.push_back({"margin, direction (deg)", numbers ? at_least + fixed(margin.direction_deg, 1) : "unverified"});
    out.push_back({"margin", margin.flag()});
  }
  if (!plan.bronchoscope.empty()) out.push_back({"bronchoscope (mm)", fixed(path_length(plan.bronchoscope), 1)});
  if (!plan.tube.empty()) out.push_back({"tube (mm)", fixed(measure(m, "tube_length_mm", plan.tube_length()), 1)});
  out.push_back({"needle (mm)", fixed(measure(m, "needle_length_mm", plan.needle_length()), 1)});
  if (m.contains("piercing_angle_deg"))
    out.push_back({"piercing angle (deg)", fixed(measure(m, "piercing_angle_deg", 0), 1)});
  if (m.contains("needle_clearance_mm"))
    out.push_back({"needle clearance (mm)", fixed(measure(m, "needle_clearance_mm", 0), 2)});
  out.push_back({"cost (" + cost_unit(context.cost_kind) + ")", fixed(plan.cost, 3)});
  const Vec3& t = plan.target;
  out.push_back({"target, LPS (mm)", fixed(t.x(), 1) + ", " + fixed(t.y(), 1) + ", " + fixed(t.z(), 1)});
  return out;
}

std::string review_caption(const planner::Plan& plan, const CaptionContext& context) {
  const json m = plan.details.value("verification", json::object());
  std::string c = plan.id;
  if (!context.region.empty()) c += " in the " + context.region;
  if (const auto margin = planner::summarize_margin(plan.details.value("margin", json())); margin.present)
    c += ", margin " + margin.text();
  const Vec3& t = plan.target;
  c += ", target LPS (" + fixed(t.x(), 1) + ", " + fixed(t.y(), 1) + ", " + fixed(t.z(), 1) + ") mm, RAS (" +
       fixed(-t.x(), 1) + ", " + fixed(-t.y(), 1) + ", " + fixed(t.z(), 1) + ") mm: ";
  if (!plan.bronchoscope.empty()) c += "bronchoscope " + fixed(path_length(plan.bronchoscope), 1) + " mm, ";
  if (!plan.tube.empty())
    c += "tube " + fixed(measure(m, "tube_length_mm", plan.tube_length()), 1) + " mm, ";
  else
    c += "needle only, ";
  c += "needle " + fixed(measure(m, "needle_length_mm", plan.needle_length()), 1) + " mm";
  if (m.contains("piercing_angle_deg")) c += ", piercing " + fixed(measure(m, "piercing_angle_deg", 0), 0) + " deg";
  if (m.contains("needle_clearance_mm"))
    c += ", needle clearance " + fixed(measure(m, "needle_clearance_mm", 0), 1) + " mm";
  c += ", cost " + fixed(plan.cost, 2) + " " + cost_unit(context.cost_kind);
  if (const int f = int(measure(m, "tube_fissure_crossings", 0)); f > 0)
    c += ", tube crosses " + std::to_string(f) + (f == 1 ? " fissure" : " fissures");
  // The tube outside the lung or the target's lobe beyond the airway wall (0 under the lobe rule),
  // always shown, with the rule it was planned under.
  if (m.contains("tube_outside_region_mm"))
    c += ", tube outside the lobe " + fixed(measure(m, "tube_outside_region_mm", 0), 1) +
         " mm beyond the airway wall (rule " + m.value("tube_region_rule", std::string("vessels")) + ")";
  else if (const double out = measure(m, "tube_outside_lung_mm", 0); out >= 1.0)
    c += ", tube " + fixed(out, 0) + " mm outside the lung";
  return c;
}

}  // namespace lungplan::exporter
