// Soft tissue the masks do not hold: what a needle must not cross although no mask says so (a
// vessel the vessel finder left out, the wall of an airway the airway mask did not reach). The CT
// is the last word on what is tissue; the masks say only what kind.
#include <algorithm>

#include "core/edt.hpp"
#include "core/filters.hpp"
#include "core/morphology.hpp"
#include "core/progress.hpp"
#include "segmentation/internal.hpp"

namespace lungplan::segmentation::detail {

namespace {

constexpr double kNoduleMarginMm = 2.0;  // a nodule's rim (partial volume, lobulation) is the nodule's
constexpr std::size_t kMinVoxels = 2;    // single voxels above the threshold are noise
// The lung's rim: the chest wall's and the mediastinum's partial volume, which "outside the lungs"
// accounts for (on a render of Med-MPD P5, 84 % of the voxels above the threshold far from any
// expert vessel lay within 1.5 mm of the lungs' edge, and blocked the tubes near the hilum).
constexpr double kRimMm = 1.0;

}  // namespace

Mask find_unmasked_tissue(const CtVolume& ct, const Mask& lungs, const Mask& airways, const Mask& vessels,
                          const Mask& nodules, TissueStats& stats, json& log) {
  const Grid& g = ct.grid;
  Progress progress("unmasked tissue");
  Mask out(g, 0);
  const Box box = bounding_box(lungs).grown(2, g);
  if (box.empty()) return out;
  {
    Mask exclude(g, 0);
    for (std::size_t n = 0; n < exclude.data.size(); ++n)
      exclude.data[n] = airways.data[n] || vessels.data[n] || (!nodules.empty() && nodules.data[n]);
    stats = tissue_stats(ct, lungs, &exclude, &vessels);
  }
  const Grid cg = crop_grid(g, box);
  Mask explained = airway_wall_zone(crop(airways, box));
  {
    // Next to a large vessel: its own partial-volume shell, one voxel (the vessel explains it).
    const Mask near_vessel = dilate(crop(vessels, box), cg.spacing.maxCoeff() * 1.01);
    for (std::size_t n = 0; n < explained.data.size(); ++n) explained.data[n] |= near_vessel.data[n];
  }
  {
    Mask inside(cg, 0);
    const Mask lung_c = crop(lungs, box);
    for (std::size_t n = 0; n < inside.data.size(); ++n) inside.data[n] = lung_c.data[n] != 0;
    const FloatVolume to_outside = distance_transform(inside, Feature::zero);
    for (std::size_t n = 0; n < explained.data.size(); ++n) explained.data[n] |= to_outside.data[n] <= kRimMm;
  }
  if (!nodules.empty()) {
    const Mask near_nodule = dilate(crop(nodules, box), kNoduleMarginMm);
    for (std::size_t n = 0; n < explained.data.size(); ++n) explained.data[n] |= near_nodule.data[n];
  }
  Mask tissue(cg, 0);
  {
    const Mask lung_c = crop(lungs, box);
    const CtVolume hu = crop(ct, box);
    const double t = stats.threshold_hu;
    for (std::size_t n = 0; n < tissue.data.size(); ++n)
      tissue.data[n] = lung_c.data[n] && !explained.data[n] && double(hu.data[n]) > t;
  }
  explained = Mask();
  const Components cc = connected_components(tissue, Connectivity::full26);
  tissue = paint_components(cg, cc, [&](std::uint32_t l) { return cc.sizes[l] >= kMinVoxels; });
  paste(out, tissue, box);
  log["unmasked_tissue"] = {
      {"ml", double(count_nonzero(out)) * g.voxel_volume_mm3() / 1000.0},
      {"pieces", std::count_if(cc.sizes.begin(), cc.sizes.end(), [](std::uint64_t v) { return v >= kMinVoxels; })},
      {"ct", stats.to_json()}};
  return out;
}

Mask interlung_pleura(const Mask& lungs, json& log) {
  const Grid& g = lungs.grid;
  const bool two = std::find(lungs.data.begin(), lungs.data.end(), 2) != lungs.data.end();
  if (!two) return Mask();
  const double reach = 1.5 * g.spacing.maxCoeff();
  Mask band(g, 0);
  for (const std::uint8_t side : {std::uint8_t(1), std::uint8_t(2)}) {
    Mask other(g, 0);
    for (std::size_t n = 0; n < other.data.size(); ++n) other.data[n] = lungs.data[n] != 0 && lungs.data[n] != side;
    const Box box = bounding_box(other).grown(std::int64_t(std::ceil(reach / g.spacing.minCoeff())) + 1, g);
    const FloatVolume d = distance_transform(crop(other, box), Feature::nonzero);
    const Grid cg = d.grid;
    for (std::int64_t k = 0; k < cg.size[2]; ++k)
      for (std::int64_t j = 0; j < cg.size[1]; ++j)
        for (std::int64_t i = 0; i < cg.size[0]; ++i) {
          const std::int64_t x = box.lo[0] + i, y = box.lo[1] + j, z = box.lo[2] + k;
          if (lungs(x, y, z) == side && d(i, j, k) <= reach) band(x, y, z) = 1;
        }
  }
  log["interlung_pleura_ml"] = double(count_nonzero(band)) * g.voxel_volume_mm3() / 1000.0;
  return band;
}

}  // namespace lungplan::segmentation::detail
