#pragma once
// A voxel buffer on a Grid. One owner, no hidden copies: pass by reference, move to hand over.
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <utility>
#include <vector>

#include "core/grid.hpp"

namespace lungplan {

template <class T>
struct Volume {
  Grid grid;
  std::vector<T> data;

  Volume() = default;
  explicit Volume(const Grid& g, T fill = T{}) : grid(g), data(g.voxel_count(), fill) {}
  Volume(const Volume&) = delete;  // copies of 100-million-voxel buffers must be explicit
  Volume& operator=(const Volume&) = delete;
  Volume(Volume&&) noexcept = default;
  Volume& operator=(Volume&&) noexcept = default;

  Volume clone() const {
    Volume v;
    v.grid = grid;
    v.data = data;
    return v;
  }
  T& operator()(std::int64_t i, std::int64_t j, std::int64_t k) { return data[grid.linear(i, j, k)]; }
  const T& operator()(std::int64_t i, std::int64_t j, std::int64_t k) const { return data[grid.linear(i, j, k)]; }
  // Value at the voxel nearest to a world point, or `outside` beyond the grid.
  T at_world(const Vec3& world, T outside = T{}) const {
    const Index3 n = grid.nearest_index(world);
    return grid.contains(n[0], n[1], n[2]) ? (*this)(n[0], n[1], n[2]) : outside;
  }
  // Trilinear interpolation at a continuous index (voxel centres at integers), the grid's edge
  // values held beyond it; each voxel's value goes through `value` first.
  template <class Map>
  double interpolate(const Vec3& x, Map value) const {
    const auto& n = grid.size;
    double v = 0;
    const std::int64_t i0 = std::int64_t(std::floor(x[0])), j0 = std::int64_t(std::floor(x[1])),
                       k0 = std::int64_t(std::floor(x[2]));
    const double fx = x[0] - double(i0), fy = x[1] - double(j0), fz = x[2] - double(k0);
    for (int c = 0; c < 8; ++c) {
      const std::int64_t i = std::clamp<std::int64_t>(i0 + (c & 1), 0, n[0] - 1);
      const std::int64_t j = std::clamp<std::int64_t>(j0 + ((c >> 1) & 1), 0, n[1] - 1);
      const std::int64_t k = std::clamp<std::int64_t>(k0 + ((c >> 2) & 1), 0, n[2] - 1);
      const double w = ((c & 1) ? fx : 1 - fx) * (((c >> 1) & 1) ? fy : 1 - fy) * (((c >> 2) & 1) ? fz : 1 - fz);
      v += w * value((*this)(i, j, k));
    }
    return v;
  }
  double interpolate(const Vec3& x) const {
    return interpolate(x, [](T t) { return double(t); });
  }
  bool empty() const { return data.empty(); }
};

using Mask = Volume<std::uint8_t>;
using CtVolume = Volume<std::int16_t>;
using FloatVolume = Volume<float>;

}  // namespace lungplan
