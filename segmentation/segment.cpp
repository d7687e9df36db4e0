#include "segmentation/segment.hpp"

#include <cmath>
#include <optional>

#include "core/error.hpp"
#include "core/io.hpp"
#include "core/morphology.hpp"
#include "core/progress.hpp"
#include "segmentation/internal.hpp"

namespace lungplan::segmentation {

namespace stdfs = std::filesystem;

namespace {

// A single lung with more than this share of it on the body's other side is two lungs unparted.
constexpr double kBothSidesShare = 0.2;

// Writes the QC images that show a failure, then throws the input error naming them.
[[noreturn]] void fail_with_qc(const std::string& message, const stdfs::path& qc_dir, const CtVolume& ct,
                               const Result& partial, const std::vector<std::pair<std::string, Vec3>>& centres) {
  std::string where;
  if (!qc_dir.empty()) {
    try {
      const auto files = write_qc(qc_dir, &ct, partial, centres);
      if (!files.empty()) where = "; see " + (qc_dir / files.front()).string();
    } catch (const std::exception&) {
      // The message matters more than the picture.
    }
  }
  throw_input(message + where);
}

Vec3 grid_centre(const Grid& g) {
  return g.to_world(Vec3(0.5 * double(g.size[0] - 1), 0.5 * double(g.size[1] - 1), 0.5 * double(g.size[2] - 1)));
}

Vec3 mask_centroid(const Mask& m, std::uint8_t label) {
  Vec3 c = Vec3::Zero();
  double n = 0;
  const Grid& g = m.grid;
  for (std::int64_t k = 0; k < g.size[2]; k += 2)
    for (std::int64_t j = 0; j < g.size[1]; j += 2)
      for (std::int64_t i = 0; i < g.size[0]; i += 2)
        if (m(i, j, k) == label) c += g.to_world(i, j, k), n += 1;
  return n > 0 ? Vec3(c / n) : grid_centre(g);
}

}  // namespace

namespace detail {

// The self-checks of the lungs found (recorded in the report, `checks`): a band of axial slices
// with no lung between slices with lung, and one lung spread over both sides of the body where two
// are expected. Empty when they pass; else what is wrong and where.
std::string check_lungs(const Mask& lungs, const Mask& body, json& checks) {
  const Grid& g = lungs.grid;
  const std::int64_t nxy = g.size[0] * g.size[1], nz = g.size[2];
  std::vector<std::uint64_t> per_slice(std::size_t(nz), 0);
  for (std::int64_t k = 0; k < nz; ++k)
    for (std::int64_t n = k * nxy; n < (k + 1) * nxy; ++n) per_slice[std::size_t(k)] += lungs.data[std::size_t(n)] != 0;
  std::int64_t first = -1, last = -1;
  for (std::int64_t k = 0; k < nz; ++k)
    if (per_slice[std::size_t(k)]) last = k, first = first < 0 ? k : first;
  std::int64_t gap_from = -1, gap_to = -1, run_from = -1;
  for (std::int64_t k = first; first >= 0 && k <= last; ++k) {
    if (!per_slice[std::size_t(k)]) {
      if (run_from < 0) run_from = k;
      if (gap_from < 0 || k - run_from > gap_to - gap_from) gap_from = run_from, gap_to = k;
    } else {
      run_from = -1;
    }
  }
  checks["lung_band"] = gap_from < 0 ? json("none") : json({{"slices", {gap_from, gap_to}}});
  if (gap_from >= 0) {
    const double z0 = g.to_world(0, 0, gap_from).z(), z1 = g.to_world(0, 0, gap_to).z();
    return "no lung in axial slices " + std::to_string(gap_from) + " to " + std::to_string(gap_to) + " (z " +
           message_number(z0) + " to " + message_number(z1) + " mm, " + std::to_string(gap_to - gap_from + 1) +
           " slices) between slices with lung: the lungs were lost there (a chest wall the body outline did not "
           "close?); give the lung mask (input.masks) or a CT whose body is whole";
  }
  // One lung over both sides of the body's middle, where a split should have made two.
  const bool two = std::find(lungs.data.begin(), lungs.data.end(), 2) != lungs.data.end();
  if (!two && first >= 0) {
    double xs = 0, nb = 0;
    for (std::size_t n = 0; n < body.data.size(); n += 7)
      if (body.data[n]) xs += g.to_world(std::int64_t(n % std::size_t(g.size[0])), 0, 0).x(), nb += 1;
    const double mid = nb > 0 ? xs / nb : 0;
    double left = 0, right = 0;
    for (std::size_t n = 0; n < lungs.data.size(); n += 7)
      if (lungs.data[n]) (g.to_world(std::int64_t(n % std::size_t(g.size[0])), 0, 0).x() > mid ? left : right) += 1;
    const double smaller = std::min(left, right) / std::max(1.0, left + right);
    checks["one_lung_both_sides"] = smaller;
    if (smaller > kBothSidesShare)
      return "one lung was found, with " + std::to_string(int(std::lround(100 * smaller))) +
             " % of it on the body's other side: the two lungs were not parted; give the lung mask (input.masks)";
  }
  return {};
}

}  // namespace detail

// Long because it is the segmentation's steps in order (docs/segmentation.md, "From a CT"), each a
// call into its own file, with the failures that stop it and the self-checks between them.
Result segment_ct(const CtVolume& ct, const Settings& s, const stdfs::path& qc_dir) {
  const Grid& g = ct.grid;
  Result r;
  r.report["grid"] = g.describe();
  try {
    detail::check_is_ct(ct);
  } catch (const Error& e) {
    fail_with_qc(std::string("not a CT: ") + e.what(), qc_dir, ct, r, {{"centre", grid_centre(g)}});
  }
  const Mask body = detail::find_body(ct, &r.report);
  r.report["body_ml"] = double(count_nonzero(body)) * g.voxel_volume_mm3() / 1000.0;
  // The trachea seed: given, or found.
  std::size_t seed = 0;
  if (s.airway_seed) {
    Vec3 p((*s.airway_seed)[0], (*s.airway_seed)[1], (*s.airway_seed)[2]);
    p = to_lps(p, s.airway_seed_frame);
    const Index3 idx = g.nearest_index(p);
    if (!g.contains(idx[0], idx[1], idx[2]))
      fail_with_qc("the trachea seed (" + std::to_string(p.x()) + ", " + std::to_string(p.y()) + ", " +
                       std::to_string(p.z()) + ") LPS lies outside the volume (" + g.describe() + ")",
                   qc_dir, ct, r, {{"centre", grid_centre(g)}});
    seed = g.linear(idx[0], idx[1], idx[2]);
    r.report["trachea"] = {{"seed", to_json(p)}, {"given", true}};
    r.airways = body.clone();  // shown in the QC image as the body outline
    if (!body.data[seed])
      fail_with_qc("the trachea seed (" + std::to_string(p.x()) + ", " + std::to_string(p.y()) + ", " +
                       std::to_string(p.z()) + ") LPS lies outside the body; give a point inside the trachea's lumen",
                   qc_dir, ct, Result{}, {{"seed", p}});
    if (ct.data[seed] > -500)
      fail_with_qc("the trachea seed lies in tissue (" + std::to_string(ct.data[seed]) +
                       " HU), not in the air of the trachea's lumen",
                   qc_dir, ct, Result{}, {{"seed", p}});
    r.airways = Mask();
  } else {
    const auto found = detail::find_trachea(ct, body, r.report);
    if (!found) {
      Result shown;
      shown.lungs = body.clone();
      fail_with_qc(
          "no trachea found: looked for a round air-filled tube 8 to 32 mm wide, at least 20 mm long, in the "
          "top 45% of the body and centred left-right; give segmentation.airway.seed",
          qc_dir, ct, shown, {{"top", grid_centre(g)}});
    }
    seed = *found;
  }
  const Index3 si = g.unlinear(seed);
  const Vec3 seed_world = g.to_world(si[0], si[1], si[2]);
  r.airways = detail::grow_airways(ct, body, seed, s, r.report);
  {
    Mask low;
    std::optional<detail::LumenStats> lumen;
    if (s.airway_refine) {
      low = Mask(g, 0);
      for (std::size_t n = 0; n < low.data.size(); ++n) low.data[n] = body.data[n] && ct.data[n] < s.lung_threshold_hu;
      lumen = detail::refine_airways(ct, low, r.airways, s, r.report);
    }
    // One connected tree, without the small pockets noise and mucus leave inside the lumen (they
    // would stop the perpendicular rays that measure where the bronchoscope fits).
    keep_largest_component(r.airways, Connectivity::face6);
    r.report["airway_holes_filled_ml"] =
        double(fill_small_holes(r.airways, s.airway_hole_mm2)) * g.voxel_volume_mm3() / 1000.0;
    if (lumen && s.airway_track) {
      detail::track_airway_tips(ct, low, r.airways, *lumen, s, r.report);
      keep_largest_component(r.airways, Connectivity::face6);
    }
  }
  r.report["airway_ml"] = double(count_nonzero(r.airways)) * g.voxel_volume_mm3() / 1000.0;

  Mask lung_core;
  r.lungs = detail::find_lungs(ct, body, r.airways, s, r.report, &lung_core);
  json checks = json::object();
  if (const std::string wrong = detail::check_lungs(r.lungs, body, checks); !wrong.empty())
    fail_with_qc("the lungs found fail a self-check: " + wrong, qc_dir, ct, r, {{"centre", grid_centre(g)}});
  r.report["self_checks"] = checks;
  r.pleura = detail::interlung_pleura(r.lungs, r.report);
  const bool two = std::find(r.lungs.data.begin(), r.lungs.data.end(), 2) != r.lungs.data.end();
  if (count_nonzero(r.lungs) == 0) {
    r.lung_labels = {};
    r.report["warning"] = "no lung larger than " + std::to_string(int(s.min_lung_volume_ml)) + " ml was found";
  } else {
    r.lung_labels = two ? std::vector<std::string>{"right lung", "left lung"} : std::vector<std::string>{"lung"};
  }
  r.planning_regions = "lungs";
  r.report["planning_regions"] = "left and right lung (no fissures were given, lobes are not separated)";
  if (!s.fissures.empty() && !r.lung_labels.empty()) {
    r.fissures = with_context("reading the fissure mask '" + s.fissures + "'",
                              [&] { return io::read_mask_on_grid(s.fissures, g); });
    for (auto& v : r.fissures.data) v = v ? 1 : 0;
    if (detail::lobes_from_fissures(r.lungs, r.fissures, r.lung_labels, r.report)) {
      r.planning_regions = "lobes";
      r.report["planning_regions"] = "lobes, from the fissure mask " + s.fissures;
    }
  }
  Mask lesions;
  r.vessels = detail::find_large_vessels(ct, lung_core, r.airways, s, r.report, &lesions);
  if (count_nonzero(lesions) > 0) r.nodules = std::move(lesions);
  lung_core = Mask();
  r.risk = detail::vesselness(ct, r.lungs, s, r.report);
  if (s.fissures.empty() && s.lobes_from_ct && !r.lung_labels.empty()) detail::lobes_from_ct(r, ct, s);
  if (s.unmasked_tissue && !r.lung_labels.empty()) {
    TissueStats stats;
    r.unmasked = detail::find_unmasked_tissue(ct, r.lungs, r.airways, r.vessels, r.nodules, stats, r.report);
  }
  if (!qc_dir.empty() && s.qc_images) {
    std::vector<std::pair<std::string, Vec3>> centres = {{"trachea", seed_world}};
    if (!r.lung_labels.empty()) centres.push_back({"right_lung", mask_centroid(r.lungs, 1)});
    if (two) centres.push_back({"left_lung", mask_centroid(r.lungs, 2)});
    const auto files = write_qc(qc_dir, &ct, r, centres);
    r.report["qc_images"] = files;
  }
  return r;
}

Mask obstacle_volume(const Result& r) {
  Mask o(r.lungs.grid, obstacle::outside_lung);
  for (std::size_t n = 0; n < o.data.size(); ++n) {
    if (r.airways.data[n])
      o.data[n] = obstacle::airway;
    else if (r.vessels.data[n])
      o.data[n] = obstacle::vessel;
    else if ((!r.fissures.empty() && r.fissures.data[n]) ||
             (!r.fissure_sheets.empty() && r.fissure_sheets.data[n] && r.lungs.data[n]) ||
             (!r.pleura.empty() && r.pleura.data[n] && r.lungs.data[n]))
      o.data[n] = obstacle::fissure;
    else if (!r.unmasked.empty() && r.unmasked.data[n] && r.lungs.data[n])
      o.data[n] = obstacle::unmasked_tissue;
    else if (r.lungs.data[n])
      o.data[n] = obstacle::free;
  }
  return o;
}

}  // namespace lungplan::segmentation
