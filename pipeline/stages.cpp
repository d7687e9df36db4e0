// The stage graph: what each stage reads, writes and runs. Each body is a thin call into its
// stage's library.
#include "pipeline/stages.hpp"

#include <algorithm>
#include <cstdio>
#include <fstream>
#include <functional>

#include "core/error.hpp"
#include "core/fs.hpp"
#include "core/io.hpp"
#include "core/parallel.hpp"
#include "core/progress.hpp"
#include "draw/draw.hpp"
#include "export/scene.hpp"
#include "phantom/phantom.hpp"
#include "planner/batch.hpp"
#include "segmentation/segment.hpp"
#include "skeleton/reach.hpp"
#include "skeleton/tree_builder.hpp"

namespace lungplan::pipeline {

namespace stdfs = std::filesystem;
namespace a = artifacts;

namespace {

std::vector<stdfs::path> none(const LoadedConfig&) { return {}; }

void run_phantom(StageContext& ctx) {
  const auto anatomy = phantom::build_anatomy(ctx.config().input.phantom);
  const auto rendered = phantom::render(anatomy);
  for (const auto& name : phantom::write_phantom(ctx.folder(a::phantom_dir), anatomy, rendered, ctx.provenance()))
    ctx.output(rel(a::phantom_dir, name));
  ctx.report["grid"] = anatomy.grid.describe();
  ctx.report["airway_branches"] = anatomy.stats.airway_branches;
  ctx.report["airway_generations"] = anatomy.stats.airway_generations;
  ctx.report["nodules"] = anatomy.nodules.size();
}

std::vector<stdfs::path> segmentation_inputs(const LoadedConfig& c) {
  std::vector<stdfs::path> in;
  const auto& i = c.config.input;
  if (c.mode == InputMode::ct && i.ct) in.push_back(*i.ct);
  if (c.mode == InputMode::masks)
    for (const auto* p :
         {&i.masks.airways, &i.masks.vessels, &i.masks.lung, &i.masks.fissures, &i.masks.lobes, &i.masks.nodules})
      if (*p) in.push_back(**p);
  if (c.mode != InputMode::masks && !c.config.segmentation.fissures.empty())
    in.push_back(c.config.segmentation.fissures);
  return in;
}

segmentation::ImportPaths import_paths(const InputMasks& m) {
  segmentation::ImportPaths p;
  p.airways = *m.airways;
  if (!m.lung) throw_usage("input.masks needs 'lung' (the lung interior) as well as 'airways'");
  p.lung = *m.lung;
  auto opt = [](const std::optional<std::string>& s) { return s ? std::optional<stdfs::path>(*s) : std::nullopt; };
  p.vessels = opt(m.vessels);
  p.fissures = opt(m.fissures);
  p.lobes = opt(m.lobes);
  p.nodules = opt(m.nodules);
  return p;
}

// The DICOM folder's series and what was read, for the reviewer: qc/segmentation/dicom_series.txt
// (the manifest's report holds the same as JSON). A series resampled onto even steps is warned of.
void write_dicom_qc(StageContext& ctx, const io::CtInfo& info) {
  std::string text = "DICOM folder " + info.source + "\n\nread: " + info.series_uid + " (" +
                     (info.series_description.empty() ? "no description" : info.series_description) + "), " +
                     info.chosen_why + "\n\n" + info.table;
  for (const auto& s : info.skipped) text += "skipped " + s + "\n";
  fs::write_text_atomic(ctx.output(a::dicom_series_qc), text);
  if (info.chosen_why.find("resampled") != std::string::npos)
    std::fprintf(stderr, "warning: %s\n", info.chosen_why.c_str());
}

void run_segmentation(StageContext& ctx) {
  const auto& cfg = ctx.config();
  const stdfs::path qc = ctx.folder(a::segmentation_qc_dir);
  segmentation::Result r;
  if (ctx.cfg.mode == InputMode::masks) {
    r = segmentation::import_masks(import_paths(cfg.input.masks), cfg.segmentation, qc);
    r.report["mode"] = "imported masks";
  } else {
    const stdfs::path ct_path = ctx.cfg.mode == InputMode::phantom ? ctx.input(a::ct) : stdfs::path(*cfg.input.ct);
    io::CtInfo info;
    const io::DicomOptions dicom{cfg.input.series, cfg.input.dicom_resample};
    const CtVolume ct =
        with_context("reading the CT '" + ct_path.string() + "'", [&] { return io::read_ct(ct_path, &info, dicom); });
    if (info.format == "DICOM") write_dicom_qc(ctx, info);
    r = segmentation::segment_ct(ct, cfg.segmentation, qc);
    r.report["mode"] = "segmented from the CT";
    r.report["ct"] = {
        {"source", info.source}, {"format", info.format}, {"modality", info.modality}, {"kernel", info.kernel}};
    if (info.format == "DICOM")
      r.report["ct"].update({{"series_uid", info.series_uid},
                             {"series_description", info.series_description},
                             {"chosen", info.chosen_why},
                             {"series", info.series},
                             {"skipped", info.skipped}});
  }
  for (const auto& f : segmentation::write_result(r, ctx.folder(a::segmentation_dir), ctx.provenance()))
    ctx.output(rel(a::segmentation_dir, f));
  if (r.report.contains("qc_images"))
    for (const auto& f : r.report["qc_images"]) ctx.output(rel(a::segmentation_qc_dir, f.get<std::string>()));
  ctx.report = r.report;
  ctx.report["lung_labels"] = r.lung_labels;
  ctx.report["planning_regions_kind"] = r.planning_regions;
}

void run_skeleton(StageContext& ctx) {
  const Mask airways = io::read_mask(ctx.input(a::airways));
  skeleton::SkeletonResult r = skeleton::skeletonize(airways, ctx.config().skeleton);
  io::write(ctx.output(a::skeleton_mask), r.skeleton, ctx.provenance());
  r.tree.write(ctx.output(a::airway_tree), ctx.provenance());
  // QC: the tree coloured by the lobes its bronchi were named for.
  const std::string title = "airway tree by lobe: " + std::to_string(r.report.value("lobar_bronchi_found", 0)) +
                            " of 5 lobar bronchi, " + std::to_string(r.report.value("segmental_bronchi_found", 0)) +
                            " of 18 segmental, " + draw::lobe_colour_legend();
  draw::write_png(ctx.output(a::airway_lobes_qc), draw::tree_by_lobe(r.tree, airways.grid, title));
  ctx.report = std::move(r.report);
}

void run_reach(StageContext& ctx) {
  const Tree tree = Tree::read(ctx.input(a::airway_tree));
  const Mask airways = io::read_mask(ctx.input(a::airways));
  // The tree against the lungs it should serve (a workspace's: a tool alone on an airway mask has
  // no lungs).
  json tree_checks = json::object();
  if (!ctx.given(a::airways) && std::filesystem::exists(ctx.input(a::lungs)) &&
      std::filesystem::exists(ctx.input(a::label_names))) {
    const Mask lungs = io::read_mask(ctx.input(a::lungs));
    const json names = read_json_file(ctx.input(a::label_names)).value("lungs", json::object());
    if (const std::string wrong = skeleton::check_tree_serves_lungs(tree, lungs, names, tree_checks); !wrong.empty())
      throw_input("the airway tree fails a self-check: " + wrong);
  }
  const auto reach = skeleton::compute_reach(tree, airways, ctx.config().robot, ctx.config().reach);
  write_json_atomic(ctx.output(a::reach), stamped(reach.to_json(ctx.config().robot), ctx.provenance()));
  ctx.report = reach.stats;
  ctx.report["self_checks"] = tree_checks;
  if (reach.b.empty())
    throw_input("the bronchoscope (" + std::to_string(ctx.config().robot.bronchoscope_diameter_mm) +
                " mm) fits in no airway branch: B is empty");
  // The planner's distance fields, once, from the workspace's segmentation (a tool run alone on a
  // given airway mask has none): the plan stage maps them instead of building them every run.
  if (!ctx.given(a::airways) && std::filesystem::exists(ctx.input(a::lungs))) {
    const Stopwatch clock;
    for (const auto& f :
         planner::Environment::write_fields(ctx.ws(), airways, ctx.folder(a::reach_dir), ctx.provenance()))
      ctx.output(rel(a::reach_dir, f));
    ctx.report["distance_fields_time_s"] = clock.seconds();
  }
}

bool has_targets(const LoadedConfig& c) {
  return c.config.targets.file || !c.config.targets.points.empty() || c.mode == InputMode::phantom ||
         (c.mode == InputMode::masks && c.config.input.masks.nodules);
}

// The targets the config gives itself (a file, points), ids checked; empty when it gives none.
std::vector<planner::Target> config_targets(const Config& cfg) {
  const auto& t = cfg.targets;
  std::vector<planner::Target> out;
  if (t.file) out = planner::read_targets_csv(*t.file, t.frame);
  for (std::size_t i = 0; i < t.points.size(); ++i)
    out.push_back({"point" + std::to_string(i + 1),
                   to_lps(Vec3(t.points[i][0], t.points[i][1], t.points[i][2]), t.frame),
                   "targets.points[" + std::to_string(i) + "]"});
  planner::check_target_ids(out);  // a file's ids and the points' together
  return out;
}

// The config's own targets, else the nodules found upstream (in LPS; `at`: where an upstream
// artifact lies); empty when there are none.
std::vector<planner::Target> targets_from(const Config& cfg, const std::function<stdfs::path(const Artifact&)>& at) {
  if (auto out = config_targets(cfg); !out.empty()) return out;
  for (const auto& found : {a::phantom_targets, a::segmentation_targets})
    if (const stdfs::path f = at(found); std::filesystem::exists(f)) return planner::read_targets_csv(f, Frame::LPS);
  return {};
}

std::vector<planner::Target> stage_targets(const StageContext& ctx) {
  auto out = targets_from(ctx.config(), [&](const Artifact& art) { return ctx.input(art); });
  if (out.empty()) throw_usage("no targets: give targets.file or targets.points");
  return out;
}

std::optional<CtSource> ct_of(const LoadedConfig& cfg, const Workspace& ws) {
  std::error_code ec;
  if (cfg.mode == InputMode::phantom) return CtSource{ws(a::ct), {}, false};
  if (cfg.mode == InputMode::ct) {
    const stdfs::path p(*cfg.config.input.ct);
    return CtSource{p, {cfg.config.input.series, cfg.config.input.dicom_resample}, stdfs::is_directory(p, ec)};
  }
  if (cfg.mode == InputMode::masks && !cfg.config.input.masks.airways) return recorded_ct(ws);  // a workspace alone
  return std::nullopt;
}

void run_plan(StageContext& ctx) {
  const auto& cfg = ctx.config();
  // The CT the masks were made from: every plan is checked in it too.
  std::shared_ptr<const CtVolume> ct;
  if (const auto src = ct_of(ctx.cfg, ctx.ws()); src && ctx.cfg.config.segmentation.unmasked_tissue)
    ct = with_context("reading the CT '" + src->path.string() + "' for the plans' CT check",
                      [&] { return std::make_shared<const CtVolume>(io::read_ct(src->path, nullptr, src->dicom)); });
  const auto r = planner::plan_workspace(ctx.ws(), stage_targets(ctx), cfg.planner, cfg.robot, cfg.targets.frame,
                                         threads(), ctx.folder(a::plans_dir), ctx.provenance(), ct);
  for (const auto& f : r.batch.files) ctx.output(rel(a::plans_dir, f));
  ctx.outcome = r.batch.exit_code();
  ctx.report = r.report;
}

void run_export(StageContext& ctx) {
  std::optional<stdfs::path> ct = ctx.given(a::ct);  // lungplan-export --review-ct
  if (!ct && ctx.cfg.mode == InputMode::phantom) ct = ctx.input(a::ct);
  const auto src = ct_of(ctx.cfg, ctx.ws());
  if (!ct && src) ct = src->path;
  std::optional<exporter::DicomSource> dicom;
  if (src && src->dicom_folder) dicom = exporter::DicomSource{src->path, src->dicom.series, src->dicom.resample};
  const auto r = exporter::export_workspace(ctx.ws(), ct ? &*ct : nullptr, ctx.config().exporting, ctx.config().robot,
                                            ctx.provenance(), dicom ? &*dicom : nullptr);
  for (const auto& f : r.files) ctx.output(f);
  ctx.report = r.summary;
}

}  // namespace

std::vector<planner::Target> plan_stage_targets(const LoadedConfig& cfg) {
  const Workspace ws(cfg.config.workspace);
  return targets_from(cfg.config, [&](const Artifact& art) { return ws(art); });
}

// The CT a workspace's segmentation read, as its manifest records it (input.ct, input.series,
// input.dicom_resample and the series read): for a stage tool run on a workspace alone, with no
// config, so that it does what `lungplan run` would (the export's review images and SEG, the plans'
// CT check).
std::optional<CtSource> recorded_ct(const Workspace& ws) {
  std::error_code ec;
  if (stdfs::exists(ws(a::ct), ec)) return CtSource{ws(a::ct), {}, false};
  const auto m = read_manifest(ws.folder(a::segmentation_dir));
  if (!m || !m->settings.contains("input.ct") || !m->settings["input.ct"].is_string()) return std::nullopt;
  CtSource r{m->settings["input.ct"].get<std::string>(), {}, false};
  if (!stdfs::exists(r.path, ec)) return std::nullopt;
  const json ct = m->report.value("ct", json::object());
  if (ct.value("format", std::string()) == "DICOM" && stdfs::is_directory(r.path, ec)) {
    r.dicom_folder = true;
    r.dicom = {ct.value("series_uid", std::string()), m->settings.value("input.dicom_resample", false)};
  }
  return r;
}

std::optional<CtSource> input_ct(const LoadedConfig& cfg) {
  auto src = ct_of(cfg, Workspace(cfg.config.workspace));
  std::error_code ec;
  if (src && !stdfs::exists(src->path, ec)) return std::nullopt;
  return src;
}

std::shared_ptr<const CtVolume> read_input_ct(const LoadedConfig& cfg) {
  const auto src = input_ct(cfg);
  if (!src) return nullptr;
  return with_context("reading the CT '" + src->path.string() + "'",
                      [&] { return std::make_shared<const CtVolume>(io::read_ct(src->path, nullptr, src->dicom)); });
}

void check_config_targets(const LoadedConfig& cfg) {
  if (cfg.mode != InputMode::none) config_targets(cfg.config);
}

std::vector<StageDef> make_stages() {
  const auto any_input = [](const LoadedConfig& c) { return c.mode != InputMode::none; };
  std::vector<StageDef> s;
  s.push_back({.name = "phantom",
               .algorithm = phantom::kAlgorithmVersion,
               .folders = {a::phantom_dir},
               .upstream = {},
               .enabled = [](const LoadedConfig& c) { return c.mode == InputMode::phantom; },
               .external_inputs = none,
               .expected_outputs = {a::ct, a::phantom_targets, a::truth_labels},
               .run = run_phantom});
  s.push_back({.name = "segmentation",
               .algorithm = segmentation::kAlgorithmVersion,
               .folders = {a::segmentation_dir, a::segmentation_qc_dir},
               .upstream = {"phantom"},
               .enabled = any_input,
               .external_inputs = segmentation_inputs,
               .expected_outputs = {a::lungs, a::airways, a::vessels, a::risk, a::obstacles},
               .run = run_segmentation,
               .rederive = segmentation::rebuild_from_edits});
  s.push_back({.name = "skeleton",
               .algorithm = skeleton::kSkeletonAlgorithmVersion,
               .folders = {a::skeleton_dir, a::skeleton_qc_dir},
               .upstream = {"segmentation"},
               .enabled = any_input,
               .external_inputs = none,
               .expected_outputs = {a::skeleton_mask, a::airway_tree},
               .run = run_skeleton});
  s.push_back({.name = "reach",
               .algorithm = skeleton::kReachAlgorithmVersion,
               .folders = {a::reach_dir},
               .upstream = {"segmentation", "skeleton"},
               .enabled = any_input,
               .external_inputs = none,
               .expected_outputs = {a::reach},
               .run = run_reach});
  s.push_back({.name = "plan",
               .algorithm = planner::kAlgorithmVersion,
               .folders = {a::plans_dir},
               .upstream = {"phantom", "segmentation", "skeleton", "reach"},
               .enabled = [](const LoadedConfig& c) { return c.mode != InputMode::none && has_targets(c); },
               .external_inputs =
                   [](const LoadedConfig& c) {
                     std::vector<stdfs::path> in;
                     if (c.config.targets.file) in.push_back(*c.config.targets.file);
                     if (c.config.planner.start_pose) in.push_back(*c.config.planner.start_pose);
                     return in;
                   },
               .expected_outputs = {a::plan_summary},
               .run = run_plan});
  s.push_back({.name = "export",
               .algorithm = exporter::kAlgorithmVersion,
               .folders = {a::meshes_dir, a::review_dir},
               .upstream = {"segmentation", "reach", "plan"},
               .enabled = any_input,
               .external_inputs = none,
               .expected_outputs = {a::airways_obj, a::scene},
               .run = run_export});
  return s;
}

}  // namespace lungplan::pipeline
