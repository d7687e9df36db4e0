#include "core/edt.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <vector>

#include "core/parallel.hpp"

namespace lungplan {

namespace {

constexpr float kInf = std::numeric_limits<float>::infinity();

// One line of the squared distance transform of a sampled function f (inf = no feature),
// samples spaced `s` apart: d[q] = min_p (s (q - p))^2 + f[p]. Scratch buffers are reused.
struct LinePass {
  std::vector<double> f, z;
  std::vector<int> v;
  std::vector<float> d;

  void run(std::int64_t n, double s) {
    v.resize(std::size_t(n));
    z.resize(std::size_t(n) + 1);
    d.resize(std::size_t(n));
    int k = -1;
    for (std::int64_t q = 0; q < n; ++q) {
      if (!std::isfinite(f[std::size_t(q)])) continue;
      const double xq = s * double(q);
      const double fq = f[std::size_t(q)] + xq * xq;
      double cut = -std::numeric_limits<double>::infinity();
      while (k >= 0) {
        const double xv = s * double(v[std::size_t(k)]);
        cut = (fq - (f[std::size_t(v[std::size_t(k)])] + xv * xv)) / (2.0 * (xq - xv));
        if (cut > z[std::size_t(k)]) break;
        --k;
      }
      ++k;
      v[std::size_t(k)] = int(q);
      z[std::size_t(k)] = k == 0 ? -std::numeric_limits<double>::infinity() : cut;
      z[std::size_t(k) + 1] = std::numeric_limits<double>::infinity();
    }
    if (k < 0) {
      std::fill(d.begin(), d.end(), kInf);
      return;
    }
    int j = 0;
    for (std::int64_t q = 0; q < n; ++q) {
      const double xq = s * double(q);
      while (z[std::size_t(j) + 1] < xq) ++j;
      const double dx = xq - s * double(v[std::size_t(j)]);
      d[std::size_t(q)] = float(dx * dx + f[std::size_t(v[std::size_t(j)])]);
    }
  }
};

}  // namespace

// Long because the three axis passes are written out, one parallel loop each, so that each can
// be read against the separable exact transform it implements.
FloatVolume squared_distance_transform(const Mask& mask, Feature feature) {
  const Grid& g = mask.grid;
  const std::int64_t nx = g.size[0], ny = g.size[1], nz = g.size[2];
  FloatVolume out(g, kInf);
  const bool want_nonzero = feature == Feature::nonzero;
  // Axis x: distance to the nearest feature along the row, by two scans.
  const double sx = g.spacing[0];
  parallel_for(
      0, ny * nz,
      [&](std::int64_t b, std::int64_t e) {
        for (std::int64_t row = b; row < e; ++row) {
          const std::size_t base = std::size_t(row * nx);
          const std::uint8_t* m = mask.data.data() + base;
          float* o = out.data.data() + base;
          std::int64_t last = -1;
          for (std::int64_t i = 0; i < nx; ++i) {
            if ((m[i] != 0) == want_nonzero) last = i;
            if (last >= 0) o[i] = float(double(i - last) * double(i - last) * sx * sx);
          }
          last = -1;
          for (std::int64_t i = nx - 1; i >= 0; --i) {
            if ((m[i] != 0) == want_nonzero) last = i;
            if (last >= 0) {
              const float dd = float(double(last - i) * double(last - i) * sx * sx);
              if (dd < o[i]) o[i] = dd;
            }
          }
        }
      },
      16);
  // Axes y and z: the parabola envelope along each line. The lines of one slab (y) or one row
  // (z) lie side by side in memory, so they are copied out kTile at a time: one cache line per
  // sample instead of one per sample and line, which the 1 MB stride of z would otherwise cost.
  constexpr std::int64_t kTile = 16;
  auto axis_pass = [&](std::int64_t n, std::int64_t stride, double spacing, std::int64_t lines_outer,
                       std::int64_t outer_stride, std::int64_t lines_inner) {
    parallel_for(0, lines_outer, [&](std::int64_t b, std::int64_t e) {
      LinePass pass;
      pass.f.resize(std::size_t(n));
      std::vector<float> tile(std::size_t(n * kTile));
      for (std::int64_t o = b; o < e; ++o) {
        for (std::int64_t in0 = 0; in0 < lines_inner; in0 += kTile) {
          const std::int64_t w = std::min(kTile, lines_inner - in0);
          float* first = out.data.data() + o * outer_stride + in0;
          for (std::int64_t q = 0; q < n; ++q) std::copy_n(first + q * stride, w, tile.data() + q * kTile);
          bool changed = false;
          for (std::int64_t l = 0; l < w; ++l) {
            bool any = false;
            for (std::int64_t q = 0; q < n; ++q) {
              const float val = tile[std::size_t(q * kTile + l)];
              pass.f[std::size_t(q)] = double(val);
              any = any || std::isfinite(val);
            }
            if (!any) continue;
            pass.run(n, spacing);
            for (std::int64_t q = 0; q < n; ++q) tile[std::size_t(q * kTile + l)] = pass.d[std::size_t(q)];
            changed = true;
          }
          if (!changed) continue;
          for (std::int64_t q = 0; q < n; ++q) std::copy_n(tile.data() + q * kTile, w, first + q * stride);
        }
      }
    });
  };
  if (ny > 1) axis_pass(ny, nx, g.spacing[1], nz, nx * ny, nx);  // lines along y, one slab per k
  if (nz > 1) axis_pass(nz, nx * ny, g.spacing[2], ny, nx, nx);  // lines along z, one row per j
  return out;
}

void take_sqrt(FloatVolume& v) {
  parallel_for(
      0, std::int64_t(v.data.size()),
      [&](std::int64_t b, std::int64_t e) {
        for (std::int64_t i = b; i < e; ++i) v.data[std::size_t(i)] = std::sqrt(v.data[std::size_t(i)]);
      },
      1 << 16);
}

FloatVolume distance_transform(const Mask& mask, Feature feature) {
  FloatVolume d = squared_distance_transform(mask, feature);
  take_sqrt(d);
  return d;
}

}  // namespace lungplan
