#include <algorithm>
#include <cmath>
#include <vector>

#include "core/filters.hpp"
#include "core/parallel.hpp"
#include "core/progress.hpp"
#include "phantom/geometry.hpp"
#include "phantom/noise.hpp"
#include "phantom/phantom.hpp"

namespace lungplan::phantom {

namespace {

std::uint64_t splitmix(std::uint64_t x) {
  x += 0x9E3779B97F4A7C15ull;
  x = (x ^ (x >> 30)) * 0xBF58476D1CE4E5B9ull;
  x = (x ^ (x >> 27)) * 0x94D049BB133111EBull;
  return x ^ (x >> 31);
}

}  // namespace

double hash_normal(std::uint64_t key) {
  const std::uint64_t h = splitmix(key);
  const double u1 = (double(h >> 40) + 0.5) / double(1ull << 24);
  const double u2 = (double(h & 0xFFFFFF) + 0.5) / double(1ull << 24);
  return std::sqrt(-2.0 * std::log(u1)) * std::cos(2.0 * M_PI * u2);
}

// Smooth random texture: hashed values on a coarse lattice, trilinearly interpolated. A cell
// spans several voxels along a row, so each thread keeps the last cell's eight corner values
// per texture (seed and cell size) instead of hashing them again for every voxel.
double texture(const Vec3& p, std::uint64_t seed, double cell) {
  struct Corners {
    std::uint64_t seed = 0;
    double cell = 0;
    std::int64_t i0 = 0, j0 = 0, k0 = 0;
    bool valid = false;
    double value[8] = {};
  };
  thread_local Corners cache[2];
  const Vec3 q = p / cell + Vec3::Constant(512.0);
  const auto i0 = std::int64_t(std::floor(q.x())), j0 = std::int64_t(std::floor(q.y())),
             k0 = std::int64_t(std::floor(q.z()));
  Corners& c = cache[cache[0].valid && (cache[0].seed != seed || cache[0].cell != cell) ? 1 : 0];
  if (!c.valid || c.seed != seed || c.cell != cell || c.i0 != i0 || c.j0 != j0 || c.k0 != k0) {
    c = Corners{seed, cell, i0, j0, k0, true, {}};
    for (int n = 0; n < 8; ++n) {
      const std::int64_t i = i0 + (n & 1), j = j0 + ((n >> 1) & 1), k = k0 + ((n >> 2) & 1);
      c.value[n] = hash_normal(seed ^ std::uint64_t(i + 4096 * (j + 4096 * k)) * 0x2545F4914F6CDD1Dull);
    }
  }
  const double fx = q.x() - double(i0), fy = q.y() - double(j0), fz = q.z() - double(k0);
  double v = 0;
  for (int n = 0; n < 8; ++n) {
    const double w = ((n & 1) ? fx : 1 - fx) * (((n >> 1) & 1) ? fy : 1 - fy) * (((n >> 2) & 1) ? fz : 1 - fz);
    v += w * c.value[n];
  }
  return v;
}

namespace {

// HU of each tissue.
constexpr float kHuAir = -1000, kHuSkin = 30, kHuFat = -100, kHuMuscle = 50, kHuSoft = 40, kHuLiver = 55,
                kHuMediastinalFat = -80, kHuBlood = 40, kHuParenchyma = -850, kHuFissure = -250, kHuWall = 30,
                kHuLumen = -1000, kHuNodule = 30, kHuCortical = 1100, kHuCancellous = 280, kHuDisc = 80, kHuCsf = 15;

struct Tube {
  Vec3 a, b;
  double r;
  float hu;
  int kind;  // 0 bone/other: fixed label; 1 pulmonary vessel: label by position; 2 airway wall; 3 lumen
  std::uint8_t label;
};

class Canvas {
 public:
  Canvas(const Grid& g, std::vector<float>& hu, Mask& labels, const Mask& lobes)
      : g_(g), hu_(hu), labels_(labels), lobes_(lobes) {}

  // Draws tubes in order, slab by slab in parallel; the order within a slab is the list's.
  void draw(const std::vector<Tube>& tubes) {
    const std::int64_t nz = g_.size[2], slab = 8;
    const std::int64_t slabs = (nz + slab - 1) / slab;
    std::vector<std::vector<int>> per_slab(static_cast<std::size_t>(slabs));
    for (std::size_t t = 0; t < tubes.size(); ++t) {
      const double reach = tubes[t].r + g_.spacing.maxCoeff();
      const double zlo = std::min(tubes[t].a.z(), tubes[t].b.z()) - reach,
                   zhi = std::max(tubes[t].a.z(), tubes[t].b.z()) + reach;
      const std::int64_t k0 =
          std::max<std::int64_t>(0, std::int64_t(std::floor((zlo - g_.origin.z()) / g_.spacing.z())));
      const std::int64_t k1 =
          std::min<std::int64_t>(nz - 1, std::int64_t(std::ceil((zhi - g_.origin.z()) / g_.spacing.z())));
      for (std::int64_t s = k0 / slab; s <= k1 / slab && k0 <= k1; ++s) per_slab[std::size_t(s)].push_back(int(t));
    }
    parallel_for(0, slabs, [&](std::int64_t b, std::int64_t e) {
      for (std::int64_t s = b; s < e; ++s)
        for (int t : per_slab[std::size_t(s)]) draw_one(tubes[std::size_t(t)], s * slab, std::min(nz, (s + 1) * slab));
    });
  }

 private:
  void draw_one(const Tube& t, std::int64_t kz0, std::int64_t kz1) {
    const double reach = t.r + g_.spacing.maxCoeff();
    const Vec3 lo = t.a.cwiseMin(t.b) - Vec3::Constant(reach), hi = t.a.cwiseMax(t.b) + Vec3::Constant(reach);
    std::int64_t b0[3], b1[3];
    for (int d = 0; d < 3; ++d) {
      b0[d] = std::max<std::int64_t>(0, std::int64_t(std::floor((lo[d] - g_.origin[d]) / g_.spacing[d])));
      b1[d] = std::min<std::int64_t>(g_.size[std::size_t(d)] - 1,
                                     std::int64_t(std::ceil((hi[d] - g_.origin[d]) / g_.spacing[d])));
    }
    b0[2] = std::max(b0[2], kz0);
    b1[2] = std::min(b1[2], kz1 - 1);
    const Vec3 ab = t.b - t.a;
    const double l2 = ab.squaredNorm();
    for (std::int64_t k = b0[2]; k <= b1[2]; ++k)
      for (std::int64_t j = b0[1]; j <= b1[1]; ++j)
        for (std::int64_t i = b0[0]; i <= b1[0]; ++i) {
          const Vec3 p = g_.origin + Vec3(double(i), double(j), double(k)).cwiseProduct(g_.spacing);
          const double s = l2 > 0 ? std::clamp((p - t.a).dot(ab) / l2, 0.0, 1.0) : 0.0;
          const Vec3 rad = p - (t.a + s * ab);
          const double d = rad.norm();
          const double h = d > 1e-9 ? (g_.spacing.cwiseProduct(rad.cwiseAbs()) / d).sum() : g_.spacing.minCoeff();
          const double cover = std::clamp((t.r - d) / h + 0.5, 0.0, 1.0);
          if (cover <= 0) continue;
          const std::size_t n = g_.linear(i, j, k);
          hu_[n] += float(cover) * (t.hu - hu_[n]);
          if (d > t.r) continue;
          std::uint8_t label = t.label;
          if (t.kind == 1)
            label = lobes_.data[n] ? (t.r >= kLargeVesselRadiusMm ? kLargeVessel : kSmallVessel) : kHeartVessels;
          labels_.data[n] = label;
        }
  }

  const Grid& g_;
  std::vector<float>& hu_;
  Mask& labels_;
  const Mask& lobes_;
};

}  // namespace

// Long because it is one pass over the voxels, each labelled by the first structure that claims it
// (fissures, spine, sternum, vessels, nodules) in that order; the structures are marked below.
Rendered render(const Anatomy& an) {
  const Grid& g = an.grid;
  const std::uint64_t seed = std::uint64_t(an.settings.seed);
  Rendered out;
  out.labels = Mask(g, kAir);
  out.lobes = Mask(g, 0);
  std::vector<float> hu(g.voxel_count(), kHuAir);
  const std::int64_t nx = g.size[0], ny = g.size[1], nz = g.size[2];

  {  // Base tissues, voxel by voxel.
    Progress progress("tissues", std::uint64_t(nz));
    const double sk = 2.0, fat = 14.0, muscle = 24.0;
    parallel_for(0, nz, [&](std::int64_t kb, std::int64_t ke) {
      for (std::int64_t k = kb; k < ke; ++k) {
        for (std::int64_t j = 0; j < ny; ++j)
          for (std::int64_t i = 0; i < nx; ++i) {
            const Vec3 p = g.origin + Vec3(double(i), double(j), double(k)).cwiseProduct(g.spacing);
            const std::size_t n = g.linear(i, j, k);
            const double rho = an.body_rho(p);
            if (rho > 1.0) continue;
            const double r_local = rho > 1e-6 ? std::hypot(p.x(), p.y() - an.body_cy) / rho : 1e9;
            const double depth = (1.0 - rho) * r_local;
            float h;
            std::uint8_t label;
            if (depth < sk)
              h = kHuSkin, label = kSoftTissue;
            else if (depth < fat)
              h = kHuFat, label = kFat;
            else if (depth < muscle)
              h = kHuMuscle, label = kSoftTissue;
            else if (const int lobe = an.lobe_of(p); lobe != kNoLobe) {
              out.lobes.data[n] = std::uint8_t(lobe);
              h = float(kHuParenchyma + 18.0 * texture(p, seed, 5.0) + 8.0 * texture(p, seed + 7, 2.0));
              label = std::uint8_t(kParenchymaRUL + lobe - 1);
              // Fissures: thin sheets between lobes (incomplete near the hilum, as they often are).
              const Plane* planes[2] = {nullptr, nullptr};
              if (lobe <= kRLL) {
                planes[0] = &an.right_oblique;
                if (lobe != kRLL) planes[1] = &an.right_horizontal;
              } else {
                planes[0] = &an.left_oblique;
              }
              for (const Plane* pl : planes) {
                if (!pl || std::abs(pl->side(p)) > 0.7 || (p - pl->point).norm() < 14.0) continue;
                h = kHuFissure;
                label = kFissure;
              }
            } else if (an.heart.inside(p)) {
              h = kHuBlood, label = kHeartVessels;
            } else if (p.z() < -60 || (p.z() < an.right.z_base + an.right.dome && p.x() < 20)) {
              h = p.x() < 30 ? kHuLiver : kHuSoft, label = kSoftTissue;
            } else if (std::abs(p.x()) < 28 && p.y() > -75 && p.y() < 55 && p.z() > -30 && p.z() < 120) {
              h = kHuMediastinalFat, label = kFat;
            } else {
              h = kHuSoft, label = kSoftTissue;
            }
            // Spine: vertebral body (cortex, cancellous bone, discs), canal and posterior arch.
            const double dx = p.x(), dy = p.y() - 70.0, rb = std::hypot(dx, dy);
            if (rb < 18.0) {
              const bool disc = std::fmod(p.z() + 1000.0, 28.0) < 5.0;
              h = disc ? kHuDisc : (rb > 16.3 ? kHuCortical : kHuCancellous);
              label = disc ? kSoftTissue : kBone;
            }
            const double rc = std::hypot(p.x(), p.y() - 96.0);
            if (rc < 7.0)
              h = kHuCsf, label = kSoftTissue;
            else if (rc < 11.5)
              h = kHuCortical, label = kBone;
            // Sternum.
            if (std::abs(p.x()) < 14 && p.y() > -100 && p.y() < -88 && p.z() > -60 && p.z() < 85) {
              const bool shell = std::abs(p.x()) > 12.5 || p.y() < -98.5 || p.y() > -89.5;
              h = shell ? kHuCortical : kHuCancellous, label = kBone;
            }
            hu[n] = h;
            out.labels.data[n] = label;
          }
        progress.advance();
      }
    });
  }

  Canvas canvas(g, hu, out.labels, out.lobes);
  {
    Progress progress("tubes");
    std::vector<Tube> tubes;
    for (const auto& rib : an.ribs)
      for (std::size_t s = 1; s < rib.size(); ++s)
        tubes.push_back({rib[s - 1], rib[s], an.rib_radius, kHuCortical, 0, kBone});
    for (const auto& rib : an.ribs)
      for (std::size_t s = 1; s < rib.size(); ++s)
        tubes.push_back({rib[s - 1], rib[s], an.rib_radius - 1.4, kHuCancellous, 0, kBone});
    // The great vessels keep their mediastinal label; their connections into the lungs are
    // pulmonary vessels wherever they run inside a lung.
    for (const auto& v : an.central_vessels)
      tubes.push_back({v.a, v.b, v.radius, kHuBlood, v.generation == -1 ? 0 : 1, kHeartVessels});
    for (const auto* tree : {&an.arteries, &an.veins})
      for (const auto& v : *tree) tubes.push_back({v.a, v.b, v.radius, kHuBlood, 1, kSmallVessel});
    for (const auto& a : an.airways) tubes.push_back({a.a, a.b, a.radius + a.wall, kHuWall, 2, kAirwayWall});
    for (const auto& a : an.airways) tubes.push_back({a.a, a.b, a.radius, kHuLumen, 3, kAirwayLumen});
    canvas.draw(tubes);
  }

  // Nodules: lobulated soft-tissue spheres.
  for (const auto& nod : an.nodules) {
    const double rmax = nod.radius * 1.25 + g.spacing.maxCoeff();
    const std::uint64_t h = nod.shape_seed;
    const double ph[3] = {double(h & 0xFFFF) / 65536.0 * 6.283, double((h >> 16) & 0xFFFF) / 65536.0 * 6.283,
                          double((h >> 32) & 0xFFFF) / 65536.0 * 6.283};
    const Vec3 lo = g.to_index(nod.centre - Vec3::Constant(rmax)), hi = g.to_index(nod.centre + Vec3::Constant(rmax));
    for (auto k = std::max<std::int64_t>(0, std::int64_t(lo.z()));
         k <= std::min<std::int64_t>(nz - 1, std::int64_t(hi.z()) + 1); ++k)
      for (auto j = std::max<std::int64_t>(0, std::int64_t(lo.y()));
           j <= std::min<std::int64_t>(ny - 1, std::int64_t(hi.y()) + 1); ++j)
        for (auto i = std::max<std::int64_t>(0, std::int64_t(lo.x()));
             i <= std::min<std::int64_t>(nx - 1, std::int64_t(hi.x()) + 1); ++i) {
          const Vec3 p = g.to_world(i, j, k);
          const Vec3 v = p - nod.centre;
          const double d = v.norm();
          const Vec3 u = d > 1e-9 ? Vec3(v / d) : Vec3::UnitX();
          const double r =
              nod.radius *
              (1.0 + 0.08 * (std::sin(3 * u.x() + ph[0]) + std::sin(4 * u.y() + ph[1]) + std::sin(5 * u.z() + ph[2])));
          const double cover = std::clamp((r - d) / g.spacing.minCoeff() + 0.5, 0.0, 1.0);
          if (cover <= 0) continue;
          const std::size_t n = g.linear(i, j, k);
          hu[n] += float(cover) * (kHuNodule - hu[n]);
          if (d <= r) out.labels.data[n] = kNodule;
        }
  }

  {
    Progress progress("scanner blur and noise");
    gaussian_blur(hu, g, an.settings.blur_mm);
    const double sigma = an.settings.noise_hu;
    out.ct = CtVolume(g, 0);
    parallel_for(
        0, std::int64_t(hu.size()),
        [&](std::int64_t b, std::int64_t e) {
          for (std::int64_t n = b; n < e; ++n) {
            const double v = double(hu[std::size_t(n)]) + sigma * hash_normal((seed << 40) ^ std::uint64_t(n));
            out.ct.data[std::size_t(n)] = std::int16_t(std::clamp(std::lround(v), -1024L, 3071L));
          }
        },
        1 << 16);
  }
  return out;
}

}  // namespace lungplan::phantom
