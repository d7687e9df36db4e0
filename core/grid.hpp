#pragma once
// Voxel grid geometry: size, spacing, origin and direction, as ITK and NIfTI define them.
// World coordinates are LPS millimetres. Index (i, j, k) has i fastest in memory.
#include <array>
#include <cstddef>
#include <cstdint>
#include <string>

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <Eigen/LU>

namespace lungplan {

using Vec3 = Eigen::Vector3d;
using Mat3 = Eigen::Matrix3d;
using Index3 = std::array<std::int64_t, 3>;

// A point as messages give it: "(x, y, z)", each number as message_number gives it.
std::string point_text(const Vec3& p);

struct Grid {
  Index3 size{0, 0, 0};
  Vec3 spacing{1, 1, 1};
  Vec3 origin{0, 0, 0};
  Mat3 direction = Mat3::Identity();  // columns: world direction of i, j, k

  std::size_t voxel_count() const {
    return static_cast<std::size_t>(size[0]) * static_cast<std::size_t>(size[1]) * static_cast<std::size_t>(size[2]);
  }
  std::size_t linear(std::int64_t i, std::int64_t j, std::int64_t k) const {
    return static_cast<std::size_t>(i + size[0] * (j + size[1] * k));
  }
  Index3 unlinear(std::size_t idx) const {
    const auto nx = static_cast<std::size_t>(size[0]);
    const auto ny = static_cast<std::size_t>(size[1]);
    return {static_cast<std::int64_t>(idx % nx), static_cast<std::int64_t>((idx / nx) % ny),
            static_cast<std::int64_t>(idx / (nx * ny))};
  }
  bool contains(std::int64_t i, std::int64_t j, std::int64_t k) const {
    return i >= 0 && j >= 0 && k >= 0 && i < size[0] && j < size[1] && k < size[2];
  }
  // Calls f(m) for each face neighbour m of voxel n (6-connected) inside the grid, in the order
  // -i, +i, -j, +j, -k, +k (region growing depends on it for its result).
  template <class F>
  void for_each_face_neighbour(std::size_t n, F&& f) const {
    const Index3 p = unlinear(n);
    const std::size_t nx = static_cast<std::size_t>(size[0]), nxy = nx * static_cast<std::size_t>(size[1]);
    if (p[0] > 0) f(n - 1);
    if (p[0] + 1 < size[0]) f(n + 1);
    if (p[1] > 0) f(n - nx);
    if (p[1] + 1 < size[1]) f(n + nx);
    if (p[2] > 0) f(n - nxy);
    if (p[2] + 1 < size[2]) f(n + nxy);
  }
  // Index-to-world matrix M, world = origin + M * index.
  Mat3 index_to_world_matrix() const { return direction * spacing.asDiagonal(); }
  Vec3 to_world(const Vec3& continuous_index) const { return origin + index_to_world_matrix() * continuous_index; }
  Vec3 to_world(std::int64_t i, std::int64_t j, std::int64_t k) const {
    return to_world(Vec3(double(i), double(j), double(k)));
  }
  Vec3 to_index(const Vec3& world) const { return index_to_world_matrix().inverse() * (world - origin); }
  // Nearest voxel to a world point (may lie outside the grid).
  Index3 nearest_index(const Vec3& world) const;
  bool contains_world(const Vec3& world) const {
    const Index3 n = nearest_index(world);
    return contains(n[0], n[1], n[2]);
  }
  double voxel_volume_mm3() const { return spacing.prod(); }
  // Half the voxel diagonal, the first term of the paper's r_voxel (Eq. 1).
  double half_diagonal() const { return 0.5 * spacing.norm(); }

  // Same size, spacing, origin and direction within tolerances.
  bool same_as(const Grid& other, double tol_mm = 1e-3, double tol_dir = 1e-4) const;
  std::string describe() const;
};

}  // namespace lungplan
