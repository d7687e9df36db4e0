#include "core/filters.hpp"

#include <algorithm>
#include <cmath>
#include <deque>

#include "core/parallel.hpp"

namespace lungplan {

namespace {

std::vector<float> gaussian_kernel(double sigma_vox) {
  const int radius = int(std::ceil(3 * sigma_vox));
  std::vector<float> w(static_cast<std::size_t>(2 * radius + 1));
  double sum = 0;
  for (int t = -radius; t <= radius; ++t)
    sum += w[std::size_t(t + radius)] = float(std::exp(-0.5 * t * t / (sigma_vox * sigma_vox)));
  for (auto& x : w) x = float(x / sum);
  return w;
}

// out[q] = sum_t w[t] in[clamp(q + t - R)], over `count` rows of `width` contiguous floats.
void convolve_rows(const float* in, float* out, std::int64_t count, std::int64_t width, const std::vector<float>& w) {
  const std::int64_t radius = std::int64_t(w.size() / 2);
  for (std::int64_t q = 0; q < count; ++q) {
    float* o = out + q * width;
    std::fill(o, o + width, 0.0f);
    for (std::int64_t t = -radius; t <= radius; ++t) {
      const float* src = in + std::clamp<std::int64_t>(q + t, 0, count - 1) * width;
      const float wt = w[std::size_t(t + radius)];
      for (std::int64_t i = 0; i < width; ++i) o[i] += wt * src[i];
    }
  }
}

// Running max (or min) over a window of +-r along a strided line, with a monotonic deque.
template <class Better>
void running_extreme(const float* in, float* out, std::int64_t n, std::int64_t r, Better better,
                     std::vector<std::int64_t>& dq) {
  dq.assign(std::size_t(n), 0);
  std::int64_t head = 0, tail = 0;
  std::int64_t next = 0;
  for (std::int64_t q = 0; q < n; ++q) {
    const std::int64_t hi = std::min(n - 1, q + r);
    for (; next <= hi; ++next) {
      while (tail > head && !better(in[dq[std::size_t(tail - 1)]], in[next])) --tail;
      dq[std::size_t(tail++)] = next;
    }
    while (dq[std::size_t(head)] < q - r) ++head;
    out[q] = in[dq[std::size_t(head)]];
  }
}

template <class Better>
void box_extreme(std::vector<float>& v, const Grid& g, const Index3& radius, Better better) {
  const std::int64_t nx = g.size[0], ny = g.size[1], nz = g.size[2];
  if (radius[0] > 0) {
    parallel_for(
        0, ny * nz,
        [&](std::int64_t b, std::int64_t e) {
          std::vector<float> line(static_cast<std::size_t>(nx));
          std::vector<std::int64_t> dq;
          for (std::int64_t r = b; r < e; ++r) {
            float* row = v.data() + r * nx;
            std::copy(row, row + nx, line.begin());
            running_extreme(line.data(), row, nx, radius[0], better, dq);
          }
        },
        64);
  }
  // y and z: gather lines into contiguous buffers.
  auto strided = [&](std::int64_t n, std::int64_t stride, std::int64_t r, std::int64_t outer, std::int64_t outer_stride,
                     std::int64_t inner) {
    if (r <= 0) return;
    parallel_for(0, outer, [&](std::int64_t b, std::int64_t e) {
      std::vector<float> line(static_cast<std::size_t>(n)), res(static_cast<std::size_t>(n));
      std::vector<std::int64_t> dq;
      for (std::int64_t o = b; o < e; ++o)
        for (std::int64_t in = 0; in < inner; ++in) {
          float* base = v.data() + o * outer_stride + in;
          for (std::int64_t q = 0; q < n; ++q) line[std::size_t(q)] = base[q * stride];
          running_extreme(line.data(), res.data(), n, r, better, dq);
          for (std::int64_t q = 0; q < n; ++q) base[q * stride] = res[std::size_t(q)];
        }
    });
  };
  strided(ny, nx, radius[1], nz, nx * ny, nx);
  strided(nz, nx * ny, radius[2], ny, nx, nx);
}

}  // namespace

void gaussian_blur(std::vector<float>& v, const Grid& g, const Vec3& sigma_mm) {
  const std::int64_t nx = g.size[0], ny = g.size[1], nz = g.size[2];
  if (const double s = sigma_mm[0] / g.spacing[0]; s >= 0.2 && nx > 2) {
    const auto w = gaussian_kernel(s);
    parallel_for(
        0, ny * nz,
        [&, w](std::int64_t b, std::int64_t e) {
          std::vector<float> line(static_cast<std::size_t>(nx));
          for (std::int64_t r = b; r < e; ++r) {
            float* row = v.data() + r * nx;
            std::copy(row, row + nx, line.begin());
            convolve_rows(line.data(), row, nx, 1, w);
          }
        },
        32);
  }
  // The y and z passes work on whole planes so that the inner loops run over contiguous x.
  if (const double s = sigma_mm[1] / g.spacing[1]; s >= 0.2 && ny > 2) {
    const auto w = gaussian_kernel(s);
    parallel_for(0, nz, [&, w](std::int64_t b, std::int64_t e) {
      std::vector<float> plane(static_cast<std::size_t>(nx * ny));
      for (std::int64_t k = b; k < e; ++k) {
        float* slice = v.data() + k * nx * ny;
        std::copy(slice, slice + nx * ny, plane.begin());
        convolve_rows(plane.data(), slice, ny, nx, w);
      }
    });
  }
  if (const double s = sigma_mm[2] / g.spacing[2]; s >= 0.2 && nz > 2) {
    const auto w = gaussian_kernel(s);
    parallel_for(0, ny, [&, w](std::int64_t b, std::int64_t e) {
      std::vector<float> plane(static_cast<std::size_t>(nx * nz)), result(static_cast<std::size_t>(nx * nz));
      for (std::int64_t j = b; j < e; ++j) {
        for (std::int64_t k = 0; k < nz; ++k) std::copy_n(v.data() + (k * ny + j) * nx, nx, plane.data() + k * nx);
        convolve_rows(plane.data(), result.data(), nz, nx, w);
        for (std::int64_t k = 0; k < nz; ++k) std::copy_n(result.data() + k * nx, nx, v.data() + (k * ny + j) * nx);
      }
    });
  }
}

void box_max(std::vector<float>& v, const Grid& g, const Index3& radius) {
  box_extreme(v, g, radius, [](float a, float b) { return a > b; });
}
void box_min(std::vector<float>& v, const Grid& g, const Index3& radius) {
  box_extreme(v, g, radius, [](float a, float b) { return a < b; });
}

Box Box::grown(std::int64_t by, const Grid& g) const {
  Box b = *this;
  for (int d = 0; d < 3; ++d) {
    b.lo[std::size_t(d)] = std::max<std::int64_t>(0, lo[std::size_t(d)] - by);
    b.hi[std::size_t(d)] = std::min<std::int64_t>(g.size[std::size_t(d)] - 1, hi[std::size_t(d)] + by);
  }
  return b;
}

namespace {

template <class T, class Keep>
Box box_where(const Volume<T>& m, Keep keep) {
  Box b;
  b.lo = {m.grid.size[0], m.grid.size[1], m.grid.size[2]};
  b.hi = {-1, -1, -1};
  for (std::int64_t k = 0; k < m.grid.size[2]; ++k)
    for (std::int64_t j = 0; j < m.grid.size[1]; ++j) {
      const T* row = &m(0, j, k);
      for (std::int64_t i = 0; i < m.grid.size[0]; ++i)
        if (keep(row[i])) {
          b.lo = {std::min(b.lo[0], i), std::min(b.lo[1], j), std::min(b.lo[2], k)};
          b.hi = {std::max(b.hi[0], i), std::max(b.hi[1], j), std::max(b.hi[2], k)};
        }
    }
  return b;
}

}  // namespace

Box bounding_box(const Mask& m) {
  return box_where(m, [](std::uint8_t v) { return v != 0; });
}

Box bounding_box(const Mask& labels, std::uint8_t label) {
  return box_where(labels, [label](std::uint8_t v) { return v == label; });
}

Box bounding_box(const FloatVolume& v) {
  return box_where(v, [](float x) { return x != 0.0f; });
}

Grid crop_grid(const Grid& g, const Box& b) {
  Grid c = g;
  c.size = {b.hi[0] - b.lo[0] + 1, b.hi[1] - b.lo[1] + 1, b.hi[2] - b.lo[2] + 1};
  c.origin = g.to_world(b.lo[0], b.lo[1], b.lo[2]);
  return c;
}

}  // namespace lungplan
