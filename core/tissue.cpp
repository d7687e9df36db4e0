#include "core/tissue.hpp"

#include <algorithm>
#include <vector>

#include "core/error.hpp"

namespace lungplan {

namespace {

constexpr std::size_t kStride = 5;
constexpr double kBloodHu = 40.0;  // soft tissue when the CT's own vessels are too few
constexpr std::size_t kMinSoftSamples = 200;
constexpr double kMinSpreads = 6.0;

double median(std::vector<float>& v) {
  const auto mid = v.begin() + std::ptrdiff_t(v.size() / 2);
  std::nth_element(v.begin(), mid, v.end());
  return double(*mid);
}

}  // namespace

json TissueStats::to_json() const {
  return {{"parenchyma_hu", parenchyma_hu},
          {"noise_hu", noise_hu},
          {"soft_hu", soft_hu},
          {"threshold_hu", threshold_hu},
          {"parenchyma_samples", parenchyma_samples},
          {"soft_samples", soft_samples}};
}

TissueStats tissue_stats(const CtVolume& ct, const Mask& lungs, const Mask* exclude, const Mask* soft) {
  const Grid& g = lungs.grid;
  if (!ct.grid.same_as(g)) throw_internal("tissue_stats: the CT and the lungs are on different grids");
  std::vector<float> par, tissue;
  const std::int64_t nx = g.size[0], ny = g.size[1], nz = g.size[2];
  for (std::size_t n = 0; n < lungs.data.size(); n += kStride) {
    if (!lungs.data[n]) continue;
    if (!exclude || !exclude->data[n]) par.push_back(float(ct.data[n]));
    if (soft && soft->data[n]) {
      const Index3 p = g.unlinear(n);
      if (p[0] < 1 || p[1] < 1 || p[2] < 1 || p[0] >= nx - 1 || p[1] >= ny - 1 || p[2] >= nz - 1) continue;
      bool core = true;
      g.for_each_face_neighbour(n, [&](std::size_t m) { core = core && soft->data[m]; });
      if (core) tissue.push_back(float(ct.data[n]));
    }
  }
  if (par.size() < 100) throw_input("the lungs hold no parenchyma to measure the CT's soft tissue against");
  TissueStats s;
  s.parenchyma_samples = par.size();
  s.soft_samples = tissue.size();
  s.parenchyma_hu = median(par);
  std::vector<float> dev(par.size());
  for (std::size_t i = 0; i < par.size(); ++i) dev[i] = float(std::abs(double(par[i]) - s.parenchyma_hu));
  s.noise_hu = 1.4826 * median(dev);
  s.soft_hu = tissue.size() >= kMinSoftSamples ? median(tissue) : kBloodHu;
  // Soft tissue below the parenchyma (a CT of another kind): the blood's value instead.
  if (s.soft_hu <= s.parenchyma_hu + 100) s.soft_hu = kBloodHu;
  s.threshold_hu =
      std::max(s.parenchyma_hu + 0.5 * (s.soft_hu - s.parenchyma_hu), s.parenchyma_hu + kMinSpreads * s.noise_hu);
  return s;
}

}  // namespace lungplan
