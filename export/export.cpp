#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <future>
#include <map>

#include <opencv2/imgproc.hpp>

#include "core/error.hpp"
#include "core/fs.hpp"
#include "core/io.hpp"
#include "core/morphology.hpp"
#include "core/progress.hpp"
#include "core/version.hpp"
#include "draw/draw.hpp"
#include "export/dicom_seg.hpp"
#include "export/page.hpp"
#include "export/scene.hpp"
#include "export/surface.hpp"
#include "export/write.hpp"

namespace lungplan::exporter {

namespace a = artifacts;
namespace stdfs = std::filesystem;

namespace {

std::vector<std::pair<Format, std::string>> formats(const Settings& s) {
  std::vector<std::pair<Format, std::string>> f;
  if (s.obj) f.push_back({Format::obj, ".obj"});
  if (s.stl) f.push_back({Format::stl, ".stl"});
  if (s.ply) f.push_back({Format::ply, ".ply"});
  return f;
}

}  // namespace

namespace {

void draw_path(draw::SliceView& v, const std::vector<planner::Pose>& poses, std::array<float, 3> c, int thickness) {
  if (poses.size() < 2) return;
  std::vector<cv::Point> pts;
  for (const auto& q : poses) pts.push_back(v.project(q.p));
  cv::polylines(v.image, pts, false, cv::Scalar(255 * c[2], 255 * c[1], 255 * c[0]), thickness, cv::LINE_AA);
}

}  // namespace

namespace {

// Every plan file, read before anything is written: one that does not parse stops the export
// naming it. Found plans are drawn; every plan's target names its nodule.
struct Plans {
  std::vector<planner::Plan> all;       // by id
  std::vector<std::string> cost_kinds;  // per plan, from its provenance
  std::vector<std::size_t> found;       // which of them were found
  std::vector<std::pair<std::string, Vec3>> targets() const {
    std::vector<std::pair<std::string, Vec3>> t;
    for (const auto& p : all) t.push_back({p.id, p.target});
    return t;
  }
};

// A workspace whose plan stage never ran (a config without targets: only the masks and the
// anatomy are wanted) has no plans, and is exported without; one whose plan stage ran but whose
// plan files are gone is refused.
Plans read_plans(const Workspace& ws) {
  const auto files = ws.plan_files();
  if (files.empty() && !stdfs::exists(ws.folder(a::plans_dir) / "manifest.json")) return {};
  if (files.empty())
    throw_input("no plan files in '" + ws.folder(a::plans_dir).string() +
                "': run lungplan-plan first (the export draws the plans)");
  std::vector<std::pair<planner::Plan, std::string>> read;
  for (const auto& file : files) {
    const json j = read_json_file(file);
    std::string kind = "risk";
    if (j.contains("provenance") && j["provenance"].is_object())
      kind = j["provenance"].value("settings", json::object()).value("planner.cost", std::string("risk"));
    read.push_back({planner::Plan::from_json(j, file.string()), kind});
  }
  std::stable_sort(read.begin(), read.end(), [](const auto& x, const auto& y) { return x.first.id < y.first.id; });
  Plans p;
  for (auto& [plan, kind] : read) {
    if (plan.found()) p.found.push_back(p.all.size());
    p.all.push_back(std::move(plan));
    p.cost_kinds.push_back(kind);
  }
  return p;
}

// The nodule mask's components: those holding a target (or within 5 mm of one) get labels
// 1..n named by the target, the others (lesions the segmentation found that no plan targets)
// label 255.
constexpr std::uint8_t kUntargeted = 255;
Mask label_nodules(const Mask& nodules, const std::vector<std::pair<std::string, Vec3>>& targets,
                   std::vector<std::string>& names) {
  const Components cc = connected_components(nodules, Connectivity::full26);
  const Grid& g = nodules.grid;
  const std::int64_t ny = g.size[1];
  std::vector<std::uint8_t> label(cc.count(), kUntargeted);
  for (const auto& [id, t] : targets) {
    double best = 5.0;
    std::int64_t which = -1;
    for (const auto& run : cc.runs)
      for (std::int32_t i = run.i0; i < run.i1; ++i)
        if (const double d = (g.to_world(i, run.row % ny, run.row / ny) - t).norm(); d <= best)
          best = d, which = run.label;
    if (which >= 0 && label[std::size_t(which)] == kUntargeted && names.size() < 250) {
      names.push_back(id);
      label[std::size_t(which)] = std::uint8_t(names.size());
    }
  }
  Mask out(g, 0);
  for (const auto& run : cc.runs)
    std::fill(out.data.begin() + run.row * g.size[0] + run.i0, out.data.begin() + run.row * g.size[0] + run.i1,
              label[run.label]);
  return out;
}

// One anatomy object: which file it goes to, its name, and the voxels it is the surface of.
struct Job {
  std::string file, name;
  const Mask* mask;
  int label;
  std::array<float, 3> colour;
  float opacity;
};

// The anatomy's meshes, two at a time; objects without triangles are left out.
std::vector<Mesh> surfaces(const std::vector<Job>& jobs, const Settings& s) {
  SurfaceOptions so;
  so.smoothing_iterations = int(s.smoothing_iterations);
  so.keep_ratio = s.decimation_ratio;
  so.cgal = s.decimator == Decimator::cgal;
  std::vector<Mesh> anatomy(jobs.size());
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
  return anatomy;
}

// The legend of the sheets and the pages up to the needle, which the sheet shows as its two
// risk shades and the page as a gradient; the target comes after it.
std::vector<std::pair<std::string, std::array<float, 3>>> legend_before_needle() {
  return {{"airways", palette::airways},
          {"vessels", palette::vessels},
          {"lungs", palette::lungs},
          {"nodules (targets)", palette::nodules},
          {"other lesions", palette::lesions},
          {"bronchoscope", palette::bronchoscope},
          {"tube", palette::tube}};
}

// The review sheet of one plan: slices through the target (plan projected), two 3D close-ups
// with the plan drawn over the anatomy, a legend and the caption.
cv::Mat review_sheet(const planner::Plan& plan, const std::vector<Mesh>& plan_set,
                     const std::vector<const Mesh*>& anatomy, const draw::SliceLayers& layers, const Grid& g,
                     const std::string& caption, json& panel_boxes) {
  std::vector<cv::Mat> slices;
  const std::pair<const char*, std::pair<Vec3, Vec3>> planes[] = {{"axial", {Vec3::UnitX(), Vec3::UnitY()}},
                                                                  {"coronal", {Vec3::UnitX(), -Vec3::UnitZ()}},
                                                                  {"sagittal", {Vec3::UnitY(), -Vec3::UnitZ()}}};
  for (const auto& [name, axes] : planes) {
    auto v = draw::render_slice(layers, g, plan.target, axes.first, axes.second);
    draw_path(v, plan.bronchoscope, palette::bronchoscope, 3);
    draw_path(v, plan.tube, palette::tube, 2);
    draw_path(v, plan.needle, palette::needle, 2);
    cv::circle(v.image, v.project(plan.target), 5,
               cv::Scalar(255 * palette::target[2], 255 * palette::target[1], 255 * palette::target[0]), 2,
               cv::LINE_AA);
    slices.push_back(draw::titled(v.image, plan.id + " " + name + " (plan projected)"));
  }
  RenderOptions ro;
  ro.frame = review_frame(plan);
  for (const auto& m : plan_set) ro.overlay.push_back(&m);
  std::vector<cv::Mat> panels;
  for (const auto& view : review_views(plan)) {
    char title[160];
    std::snprintf(title, sizeof title, "%s 3D, %s (%s, %.0f mm around)", plan.id.c_str(), view.name.c_str(),
                  plan.tube.empty() ? "the needle" : "the tube and needle", ro.frame_margin_mm);
    panels.push_back(render(anatomy, view.direction, view.up, title, ro));
  }
  const cv::Mat renders = draw::side_by_side(panels);
  const cv::Mat row = draw::side_by_side(slices);
  const int width = std::max(row.cols, renders.cols);
  auto entries = legend_before_needle();
  entries.push_back({"needle, low risk", palette::needle_at_risk(0)});
  entries.push_back({"needle, high risk", palette::needle_at_risk(1)});
  entries.push_back({"target", palette::target});
  const cv::Mat key = legend(entries, width);
  cv::Mat sheet(row.rows + renders.rows + key.rows + 8, width, CV_8UC3, cv::Scalar(30, 30, 30));
  row.copyTo(sheet(cv::Rect(0, 0, row.cols, row.rows)));
  renders.copyTo(sheet(cv::Rect(0, row.rows + 4, renders.cols, renders.rows)));
  key.copyTo(sheet(cv::Rect(0, row.rows + renders.rows + 8, key.cols, key.rows)));
  cv::Mat out = draw::titled(sheet, caption);
  // Where the 3D images are on the sheet (x, y, width, height), for tests that count the plan's
  // pixels in them.
  panel_boxes = json::array();
  int x = 0;
  for (const auto& p : panels) {
    const int image = RenderOptions{}.size;
    panel_boxes.push_back({x, out.rows - sheet.rows + row.rows + 4 + p.rows - image, image, image});
    x += p.cols + 4;
  }
  return out;
}

// "lungs_right_lung" -> "right lung", "nodule_nodule1" -> "nodule nodule1".
std::string object_label(const std::string& name) {
  if (name == "lesions_untargeted") return "other lesions";
  std::string l = name.rfind("lungs_", 0) == 0 ? name.substr(6) : name;
  std::replace(l.begin(), l.end(), '_', ' ');
  return l;
}

json page_legend() {
  json legend = json::array();
  for (const auto& [n, c] : legend_before_needle()) legend.push_back({n, c});
  legend.push_back({"needle, risk low to high", {palette::needle_at_risk(0), palette::needle_at_risk(1)}});
  legend.push_back({"target", palette::target});
  return legend;
}

// The review pages and their index; what happened, for the report. The first page is opened in
// `shot` (when there is one), which the caller finishes.
// What the pages say of anatomy corrected by hand ("airways corrected by hand, adopted ..."), one
// phrase per mask edited (not the maps rebuilt from them), or "" when none was.
std::string hand_edit_notice(const Provenance& provenance) {
  std::string text;
  for (const auto& e : provenance.hand_edits) {
    if (e.contains("rebuilt_from")) continue;
    std::string what = stdfs::path(e.value("file", "")).filename().string();
    for (const char* suffix : {".nii.gz", ".nii", ".json"})
      if (what.size() > std::strlen(suffix) && what.rfind(suffix) == what.size() - std::strlen(suffix)) {
        what.resize(what.size() - std::strlen(suffix));
        break;
      }
    text += (text.empty() ? "" : "; ") + what + " corrected by hand (" + e.value("file", "") + ", adopted " +
            e.value("adopted_at", "") + ")";
  }
  return text.empty() ? text : "Built on anatomy edited by hand: " + text + ".";
}

json write_pages(const Workspace& ws, const Plans& plans, const std::vector<std::vector<Mesh>>& plan_sets,
                 const std::vector<const Mesh*>& anatomy, const CtVolume* ct, const Mask& lungs, const Mask& airways,
                 const Mask& vessels, const std::string& notice, std::vector<std::string>& files, PageShot* shot) {
  std::string why;
  const auto three = find_three(why);
  if (!three) return {{"written", 0}, {"skipped", why}};
  const stdfs::path review = ws.folder(a::review_dir);
  fs::ensure_dir(review);
  // Lighter anatomy for the browser, shared by every page.
  std::vector<Mesh> light;
  light.reserve(anatomy.size());
  for (const Mesh* m : anatomy) light.push_back(lighter(*m, 40000));
  std::vector<IndexRow> rows;
  std::size_t k = 0;
  for (std::size_t i = 0; i < plans.all.size(); ++i) {
    const auto& plan = plans.all[i];
    const CaptionContext context{plan.details.value("region", std::string()), plans.cost_kinds[i]};
    IndexRow row{plan.id,
                 std::string(planner::to_string(plan.status)),
                 context.region,
                 plan.found() ? "" : plan.details.value("reason", std::string()),
                 index_numbers(plan, context),
                 plan.found()};
    rows.push_back(row);
    if (!plan.found()) continue;
    ReviewPage page;
    page.id = plan.id;
    page.title = plan.id + (context.region.empty() ? "" : " in the " + context.region);
    page.numbers = plan_numbers(plan, context);
    if (const json in_ct = plan.details.value("verification", json::object()).value("ct", json::object());
        in_ct.contains("needle_hu")) {
      HuProfile hu;
      hu.step_mm = in_ct.value("profile_step_mm", 0.5);
      hu.threshold_hu = in_ct.value("threshold_hu", 0.0);
      hu.parenchyma_hu = in_ct.value("parenchyma_hu", 0.0);
      for (const auto& v : in_ct["needle_hu"]) hu.hu.push_back(v.get<double>());
      page.hu = std::move(hu);
    }
    page.legend = page_legend();
    page.notice = notice;
    for (const auto& m : light) page.objects.push_back({m.name, object_label(m.name), "anatomy", &m});
    for (const auto& m : plan_sets[k]) page.objects.push_back({m.name, object_label(m.name), "plan", &m});
    const auto frame = review_frame(plan);
    Vec3 lo = frame.front(), hi = frame.front();
    for (const auto& q : frame) lo = lo.cwiseMin(q), hi = hi.cwiseMax(q);
    page.camera_target = 0.5 * (lo + hi);
    page.camera_direction = review_views(plan).front().direction;
    page.camera_distance = 2.2 * std::max(50.0, (hi - lo).norm()) + 20;
    page.slices = ct ? ct_crop(*ct, plan.target) : mask_crop(lungs, airways, vessels, plan.target);
    const std::string file = plan.id + std::string(a::review_page_extension);
    fs::write_text_atomic(review / file, review_page_html(page, *three));
    files.push_back(rel(a::review_dir, file));
    if (k == 0 && shot) shot->open(review / file, review / (plan.id + std::string(a::review_page_shot_suffix)));
    ++k;
  }
  fs::write_text_atomic(ws(a::review_index), review_index_html(ws.root().filename().string(), rows, notice));
  files.push_back(a::review_index.rel());
  return {{"written", k}, {"three_js", three->version}};
}

// Waits for the first page's screenshot; the report says where it is or why there is none.
void finish_shot(PageShot& shot, const Plans& plans, json& report, std::vector<std::string>& files) {
  std::string why;
  const std::string file = plans.all[plans.found.front()].id + std::string(a::review_page_shot_suffix);
  if (shot.finish(why)) {
    files.push_back(rel(a::review_dir, file));
    report["screenshot"] = rel(a::review_dir, file);
  } else {
    report["screenshot"] = "skipped: " + why;
  }
}

// The anatomy as read from the workspace, on the lungs' grid.
struct Anatomy {
  Mask lungs, airways, vessels, nodules;  // nodules: labelled by target (label_nodules), or empty
  std::vector<std::string> nodule_names;
  FloatVolume risk;
  json lung_names = json::object();  // label -> name (label_names.json)
};

Anatomy read_anatomy(const Workspace& ws, const Plans& plans) {
  Anatomy an;
  an.lungs = io::read_mask(ws(a::lungs));
  an.airways = io::read_mask_on_grid(ws(a::airways), an.lungs.grid);
  an.vessels = io::read_mask_on_grid(ws(a::vessels), an.lungs.grid);
  if (stdfs::exists(ws(a::nodules)))
    an.nodules = label_nodules(io::read_mask_on_grid(ws(a::nodules), an.lungs.grid), plans.targets(), an.nodule_names);
  an.risk = io::read_float(ws(a::risk));
  if (stdfs::exists(ws(a::label_names)))
    an.lung_names = read_json_file(ws(a::label_names)).value("lungs", json::object());
  return an;
}

// One surface per object: airways, vessels, each lung or lobe, each targeted nodule, the lesions
// no target names.
std::vector<Job> anatomy_jobs(const Anatomy& an) {
  std::vector<Job> jobs{{"airways", "airways", &an.airways, 0, palette::airways, 1.0f},
                        {"vessels", "vessels", &an.vessels, 0, palette::vessels, 1.0f}};
  std::uint8_t top = 0;
  for (auto v : an.lungs.data) top = std::max(top, v);
  for (int l = 1; l <= top; ++l) {
    const std::string key = std::to_string(l);
    std::string n = an.lung_names.contains(key) ? an.lung_names[key].get<std::string>() : "lung " + key;
    std::replace(n.begin(), n.end(), ' ', '_');
    jobs.push_back({"lungs_" + n, "lungs_" + n, &an.lungs, l, palette::lungs, palette::lung_opacity});
  }
  for (std::size_t k = 0; k < an.nodule_names.size(); ++k)
    jobs.push_back({"nodules", "nodule_" + an.nodule_names[k], &an.nodules, int(k + 1), palette::nodules, 1.0f});
  if (!an.nodules.empty())
    jobs.push_back({"lesions", "lesions_untargeted", &an.nodules, kUntargeted, palette::lesions, 1.0f});
  return jobs;
}

// The masks as one DICOM SEG referring to the series the CT was read from (meshes/segmentation.seg.dcm):
// each lung or lobe, the airways, the vessels, each targeted nodule and the other lesions.
json write_dicom_seg(const Workspace& ws, const Anatomy& an, const DicomSource& source,
                     std::vector<std::string>& files) {
  namespace c = dicomseg::codes;
  const io::DicomFolder folder = io::scan_dicom_folder(source.folder);
  const io::DicomSeries& series = folder.series[io::choose_series(folder, source.series, source.resample).index];
  std::vector<dicomseg::Segment> segments;
  std::uint8_t top = 0;
  for (auto v : an.lungs.data) top = std::max(top, v);
  for (int l = 1; l <= top; ++l) {
    const std::string key = std::to_string(l);
    const std::string name = an.lung_names.contains(key) ? an.lung_names[key].get<std::string>() : "lung " + key;
    segments.push_back({name, "lung region " + key + " of lungs.nii.gz", c::anatomical_structure, c::lung_region(name),
                        std::nullopt, &an.lungs, l, palette::lungs});
  }
  segments.push_back({"airways", "airway lumen", c::anatomical_structure, c::bronchus, std::nullopt, &an.airways, 0,
                      palette::airways});
  segments.push_back({"pulmonary vessels", "large vessels", c::anatomical_structure, c::blood_vessel, c::lung,
                      &an.vessels, 0, palette::vessels});
  for (std::size_t k = 0; k < an.nodule_names.size(); ++k)
    segments.push_back({"nodule " + an.nodule_names[k], "the target of plan " + an.nodule_names[k],
                        c::altered_structure, c::nodule, c::lung, &an.nodules, int(k + 1), palette::nodules});
  if (!an.nodules.empty())
    segments.push_back({"other lesions", "lesions no plan targets", c::altered_structure, c::nodule, c::lung,
                        &an.nodules, kUntargeted, palette::lesions});
  // Empty segments (no lesion left untargeted, a lobe that is not there) are left out.
  std::erase_if(segments, [](const dicomseg::Segment& s) {
    return std::none_of(s.mask->data.begin(), s.mask->data.end(),
                        [&](std::uint8_t v) { return s.value == 0 ? v != 0 : v == s.value; });
  });
  if (const std::string why = dicomseg::misfit(series, an.lungs.grid); !why.empty()) {
    std::fprintf(stderr, "warning: no DICOM SEG (%s): %s\n", std::string(a::dicom_seg.rel()).c_str(), why.c_str());
    return "not written: " + why;
  }
  const stdfs::path out = ws(a::dicom_seg);
  const auto w = dicomseg::write(out, series, an.lungs.grid, segments, kVersion);
  files.push_back(std::string(a::dicom_seg.rel()));
  json names = json::array();
  for (const auto& sg : segments) names.push_back(sg.label);
  return {{"file", a::dicom_seg.rel()}, {"series_uid", series.uid}, {"segments", names}, {"frames", w.frames}};
}

json dicom_seg_if_asked(const Workspace& ws, const Anatomy& an, const Settings& s, const DicomSource* dicom,
                        std::vector<std::string>& files) {
  if (!s.dicom_seg) return "not written: export.dicom_seg is off";
  if (!dicom) return "not written: the CT was not read from a DICOM series";
  fs::ensure_dir(ws.folder(a::meshes_dir));
  return write_dicom_seg(ws, an, *dicom, files);
}

// Where the export writes, and what it has written: the files (workspace-relative) and the
// Slicer scene's models and markups.
struct Writer {
  stdfs::path dir;  // meshes/
  const Settings& s;
  const Provenance& provenance;
  std::vector<std::string>& files;
  std::vector<SceneModel> models;
  std::vector<SceneMarkup> markups;
  // The scene loads each object's PLY (colours in the file), else its OBJ or STL.
  std::string model_ext() const { return s.ply ? ".ply" : s.obj ? ".obj" : s.stl ? ".stl" : ""; }
  void add(const std::string& file) { files.push_back(rel(a::meshes_dir, file)); }
  void meshes(const std::string& stem, const std::vector<const Mesh*>& ms) {
    for (const auto& [f, ext] : formats(s))
      for (const auto& written : write_meshes(dir / (stem + ext), ms, f, provenance)) add(written);
  }
};

// The anatomy's meshes, one file per object kind in each format, and their scene models.
void write_anatomy(Writer& w, const std::vector<std::string>& file_order,
                   std::map<std::string, std::vector<const Mesh*>>& by_file) {
  for (const auto& file : file_order) {
    w.meshes(file, by_file[file]);
    const Mesh& first = *by_file[file].front();
    if (!w.model_ext().empty()) w.models.push_back({file, file + w.model_ext(), first.colour, first.opacity, false});
  }
}

// B and P as meshes (export.cylinders), for the GLB.
std::vector<Mesh> cylinder_meshes(const Workspace& ws) {
  const auto reach = skeleton::Reach::read(ws(a::reach));
  Mesh b, p;
  b.name = "B";
  p.name = "P";
  for (const auto& c : reach.b) b.append(cylinder("B", c, {1.0f, 0.9f, 0.1f}, 0.5f));
  for (const auto& c : reach.p) p.append(cylinder("P", c, {0.1f, 0.5f, 0.1f}, 0.15f));
  b.colour = {1.0f, 0.9f, 0.1f}, b.opacity = 0.5f, p.colour = {0.1f, 0.5f, 0.1f}, p.opacity = 0.15f;
  std::vector<Mesh> out;
  out.push_back(std::move(b));
  out.push_back(std::move(p));
  return out;
}

// A plan's meshes, a Slicer curve per stage it has and a point at its target.
void write_plan(Writer& w, const planner::Plan& plan, const std::vector<Mesh>& set) {
  std::vector<const Mesh*> ptrs;
  for (const auto& m : set) ptrs.push_back(&m);
  w.meshes("plan_" + plan.id, ptrs);
  if (!w.model_ext().empty())
    w.models.push_back(
        {"plan_" + plan.id, "plan_" + plan.id + w.model_ext(), palette::needle, 1.0f, w.model_ext() == ".ply"});
  for (const planner::PlanStage& stage : plan.stages()) {
    const std::string name = plan.id + "_" + std::string(stage.name);
    const std::array<float, 3> colour = stage.name == "bronchoscope" ? palette::bronchoscope
                                        : stage.name == "tube"       ? palette::tube
                                                                     : palette::needle;
    const std::string file = "plan_" + name + ".mrk.json";
    write_json_atomic(w.dir / file, markup_curve(name, *stage.poses, colour, 1.0));
    w.add(file);
    w.markups.push_back({name, file, colour, true});
  }
  const std::string target_file = "plan_" + plan.id + "_target.mrk.json";
  write_json_atomic(w.dir / target_file, markup_point(plan.id + "_target", plan.target, palette::target));
  w.add(target_file);
  w.markups.push_back({plan.id + "_target", target_file, palette::target, false});
}

// The Slicer scene, the CT referenced relative to meshes/ where it can be.
void write_scene(Writer& w, const stdfs::path* ct_path) {
  std::string ct_file;
  if (ct_path && stdfs::exists(*ct_path)) {
    std::error_code ec;
    const stdfs::path r = stdfs::relative(stdfs::absolute(*ct_path), stdfs::absolute(w.dir), ec);
    ct_file = ec || r.empty() ? stdfs::absolute(*ct_path).string() : r.string();
  }
  fs::write_text_atomic(w.dir / a::slicer_scene.name, slicer_scene(w.models, w.markups, ct_file));
  w.add(std::string(a::slicer_scene.name));
}

// A review sheet per found plan, on the CT where there is one; returns each sheet's panel boxes.
json write_review_images(const Workspace& ws, const Plans& plans, const std::vector<std::vector<Mesh>>& plan_sets,
                         const std::vector<const Mesh*>& scene, const Anatomy& an, const CtVolume& ct,
                         std::vector<std::string>& files) {
  json panels = json::object();
  Progress progress("review images", plans.found.size());
  const stdfs::path review = ws.folder(a::review_dir);
  fs::ensure_dir(review);
  draw::SliceLayers layers;
  layers.ct = ct.empty() ? nullptr : &ct;
  layers.lungs = &an.lungs;
  layers.airways = &an.airways;
  layers.vessels = &an.vessels;
  const Grid& g = ct.empty() ? an.lungs.grid : ct.grid;
  for (std::size_t k = 0; k < plans.found.size(); ++k) {
    const auto& plan = plans.all[plans.found[k]];
    CaptionContext context{plan.details.value("region", std::string()), plans.cost_kinds[plans.found[k]]};
    json& boxes = panels[plan.id];
    draw::write_png(review / (plan.id + ".png"),
                    review_sheet(plan, plan_sets[k], scene, layers, g, review_caption(plan, context), boxes));
    files.push_back(rel(a::review_dir, plan.id + ".png"));
    progress.advance();
  }
  return panels;
}

// Each found plan's meshes, the needle coloured by the risk along it.
std::vector<std::vector<Mesh>> plan_mesh_sets(const Plans& plans, const RobotSettings& robot, const FloatVolume& risk) {
  std::vector<std::vector<Mesh>> sets;
  for (const std::size_t i : plans.found) {
    std::vector<float> needle_risk;
    for (const auto& q : plans.all[i].needle) needle_risk.push_back(risk.at_world(q.p, 0.0f));
    sets.push_back(plan_meshes(plans.all[i], robot, needle_risk));
  }
  return sets;
}

}  // namespace

ExportReport export_workspace(const Workspace& ws, const stdfs::path* ct_path, const Settings& s,
                              const RobotSettings& robot, const Provenance& provenance, const DicomSource* dicom) {
  ExportReport out;
  // Plans first: a broken plan file stops the export before anything is written.
  const Plans plans = read_plans(ws);
  // The browser for the first page's screenshot starts up while the surfaces are made.
  std::unique_ptr<PageShot> shot;
  if (s.pages && s.page_screenshot && !plans.found.empty()) shot = std::make_unique<PageShot>();
  const Anatomy an = read_anatomy(ws, plans);
  const std::vector<Job> jobs = anatomy_jobs(an);
  const std::vector<Mesh> anatomy = surfaces(jobs, s);
  Writer w{ws.folder(a::meshes_dir), s, provenance, out.files, {}, {}};
  fs::ensure_dir(w.dir);
  json counts = json::object();
  std::vector<const Mesh*> scene;
  std::map<std::string, std::vector<const Mesh*>> by_file;
  std::vector<std::string> file_order;
  for (std::size_t i = 0; i < anatomy.size(); ++i) {
    if (anatomy[i].triangles.empty()) continue;
    counts[anatomy[i].name] = anatomy[i].triangles.size();
    scene.push_back(&anatomy[i]);
    if (!by_file.count(jobs[i].file)) file_order.push_back(jobs[i].file);
    by_file[jobs[i].file].push_back(&anatomy[i]);
  }
  const std::vector<std::vector<Mesh>> plan_sets = plan_mesh_sets(plans, robot, an.risk);
  // The review pages first, so that the browser taking the first one's screenshot starts up
  // while the mesh files and review images are written; the pages and images use the CT where
  // there is one.
  json review_panels = json::object(), pages = json::object();
  CtVolume ct;
  if ((s.images || s.pages) && !plans.found.empty() && ct_path && stdfs::exists(*ct_path)) ct = io::read_ct(*ct_path);
  if (s.pages) {
    Progress progress("review pages", 1);
    pages = write_pages(ws, plans, plan_sets, scene, ct.empty() ? nullptr : &ct, an.lungs, an.airways, an.vessels,
                        hand_edit_notice(provenance), out.files, shot.get());
    progress.advance();
  }
  write_anatomy(w, file_order, by_file);
  const std::vector<Mesh> extras = s.cylinders ? cylinder_meshes(ws) : std::vector<Mesh>();
  for (std::size_t k = 0; k < plans.found.size(); ++k) write_plan(w, plans.all[plans.found[k]], plan_sets[k]);
  write_scene(w, ct_path);
  if (s.gltf) {
    std::vector<const Mesh*> all = scene;
    for (const auto& set : plan_sets)
      for (const auto& m : set) all.push_back(&m);
    for (const auto& m : extras) all.push_back(&m);
    for (const auto& file : write_meshes(w.dir / a::scene.name, all, Format::glb, provenance)) w.add(file);
  }
  if (s.images && !plans.found.empty())
    review_panels = write_review_images(ws, plans, plan_sets, scene, an, ct, out.files);
  if (shot && pages.value("written", 0) > 0) finish_shot(*shot, plans, pages, out.files);
  const json seg = dicom_seg_if_asked(ws, an, s, dicom, out.files);
  const json nodule_counts = {{"targeted", an.nodule_names.size()},
                              {"untargeted_lesions_shown", counts.contains("lesions_untargeted")}};
  out.summary = {{"triangles", counts},      {"plans", plans.found.size()},    {"files", out.files.size()},
                 {"nodules", nodule_counts}, {"review_panels", review_panels}, {"pages", pages},
                 {"dicom_seg", seg}};
  if (plans.all.empty()) out.summary["no_plans"] = "the workspace has no plan stage (no targets): the anatomy alone";
  return out;
}

}  // namespace lungplan::exporter
