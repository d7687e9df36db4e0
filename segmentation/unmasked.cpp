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
  const Mask wall_zone = airway_wall_zone(crop(airways, box));
  Mask explained(cg, 0);
  {
    // Next to a large vessel: its own partial-volume shell, one voxel (the vessel explains it).
    const Mask near_vessel = dilate(crop(vessels, box), cg.spacing.maxCoeff() * 1.01);
    for (std::size_t n = 0; n < explained.data.size(); ++n) explained.data[n] |= near_vessel.data[n];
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
  // In an airway's wall zone it is that airway's wall: the needle's obstacle, not the tube's.
  for (std::size_t n = 0; n < tissue.data.size(); ++n)
    if (tissue.data[n]) tissue.data[n] = wall_zone.data[n] ? kUnmaskedWall : kUnmaskedTissue;
  paste(out, tissue, box);
  log["unmasked_tissue"] = {
      {"ml", double(count_nonzero(out)) * g.voxel_volume_mm3() / 1000.0},
      {"pieces", std::count_if(cc.sizes.begin(), cc.sizes.end(), [](std::uint64_t v) { return v >= kMinVoxels; })},
      {"ct", stats.to_json()}};
  return out;
}

}  // namespace lungplan::segmentation::detail
