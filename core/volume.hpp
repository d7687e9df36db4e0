#pragma once
// A voxel buffer on a Grid. One owner, no hidden copies: pass by reference, move to hand over.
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
  bool empty() const { return data.empty(); }
};

using Mask = Volume<std::uint8_t>;
using CtVolume = Volume<std::int16_t>;
using FloatVolume = Volume<float>;

}  // namespace lungplan
