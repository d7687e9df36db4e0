#include "skeleton/thinning.hpp"

#include <algorithm>
#include <array>
#include <cstring>
#include <vector>

#include "core/filters.hpp"
#include "core/progress.hpp"

namespace lungplan::skeleton {

namespace {

// In scikit-image's get_neighborhood, neighbour n (0..26) is img[p + dp, r + dr, c + dc] with
// dp = n / 9 - 1, dc = (n / 3) % 3 - 1, dr = n % 3 - 1 (the middle digit runs over c).
struct Offsets {
  std::array<int, 27> dp, dr, dc;
  Offsets() {
    for (int n = 0; n < 27; ++n) {
      dp[std::size_t(n)] = n / 9 - 1;
      dc[std::size_t(n)] = (n / 3) % 3 - 1;
      dr[std::size_t(n)] = n % 3 - 1;
    }
  }
};
const Offsets kOff;

// Euler characteristic changes, column delta-G26 of Lee et al.'s Table 2, for the odd indices.
constexpr int kEulerOdd[128] = {
    1,  -1, -1, 1, -3, -1, -1, 1, -1, 1, 1, -1, 3, 1, 1, -1, -3, -1, 3, 1, 1, -1, 3, 1, -1, 1, 1, -1, 3, 1, 1, -1,
    -3, 3,  -1, 1, 1,  3,  -1, 1, -1, 1, 1, -1, 3, 1, 1, -1, 1,  3,  3, 1, 5, 3,  3, 1, -1, 1, 1, -1, 3, 1, 1, -1,
    -7, -1, -1, 1, -3, -1, -1, 1, -1, 1, 1, -1, 3, 1, 1, -1, -3, -1, 3, 1, 1, -1, 3, 1, -1, 1, 1, -1, 3, 1, 1, -1,
    -3, 3,  -1, 1, 1,  3,  -1, 1, -1, 1, 1, -1, 3, 1, 1, -1, 1,  3,  3, 1, 5, 3,  3, 1, -1, 1, 1, -1, 3, 1, 1, -1};

// The seven neighbours of each octant, in the order that builds the table index (bit 7 first).
constexpr int kOctant[8][7] = {{2, 1, 11, 10, 5, 4, 14},     {0, 9, 3, 12, 1, 10, 4},      {8, 7, 17, 16, 5, 4, 14},
                               {6, 15, 7, 16, 3, 12, 4},     {20, 23, 19, 22, 11, 14, 10}, {18, 21, 9, 12, 19, 22, 10},
                               {26, 23, 17, 14, 25, 22, 16}, {24, 25, 15, 16, 21, 22, 12}};

bool euler_invariant(std::uint32_t nb) {
  int sum = 0;
  for (const auto& oct : kOctant) {
    int n = 1;
    for (int b = 0; b < 7; ++b)
      if (nb >> oct[b] & 1u) n |= 1 << (7 - b);
    sum += kEulerOdd[(n - 1) / 2];
  }
  return sum == 0;
}

// 26-adjacency among the 26 neighbours (centre excluded), as bit masks over positions 0..26.
struct Adjacency {
  std::array<std::uint32_t, 27> adj{};
  Adjacency() {
    for (int a = 0; a < 27; ++a)
      for (int b = 0; b < 27; ++b) {
        if (a == b || a == 13 || b == 13) continue;
        const int ax = a % 3, ay = (a / 3) % 3, az = a / 9, bx = b % 3, by = (b / 3) % 3, bz = b / 9;
        if (std::abs(ax - bx) <= 1 && std::abs(ay - by) <= 1 && std::abs(az - bz) <= 1) adj[std::size_t(a)] |= 1u << b;
      }
  }
};
const Adjacency kAdj;

// Simple point (Lee et al.'s octree labelling): the object neighbours form at most one
// 26-connected component once the centre is gone. (No neighbour at all also counts as simple,
// as in the reference implementations.)
bool simple(std::uint32_t nb) {
  std::uint32_t left = nb & ~(1u << 13);
  if (!left) return true;
  std::uint32_t comp = left & (~left + 1);  // lowest set bit
  std::uint32_t frontier = comp;
  while (frontier) {
    const int i = __builtin_ctz(frontier);
    frontier &= frontier - 1;
    const std::uint32_t add = kAdj.adj[std::size_t(i)] & left & ~comp;
    comp |= add;
    frontier |= add;
  }
  return (left & ~comp) == 0;
}

// The preserve mode's end point: at most three object neighbours, all touching one another (a
// line's end, also where the line is a staircase and its last voxel has two neighbours).
bool end_like(std::uint32_t nb) {
  const std::uint32_t others = nb & ~(1u << 13);
  const int count = __builtin_popcount(others);
  if (count <= 1) return true;
  if (count > 3) return false;
  for (std::uint32_t a = others; a; a &= a - 1) {
    const int i = __builtin_ctz(a);
    if ((others & ~(1u << i) & ~kAdj.adj[std::size_t(i)]) != 0) return false;
  }
  return true;
}

}  // namespace

// Long because it is Lee et al.'s sweep loop as the reference implementations write it (border
// directions, candidates, sequential re-check), kept in one piece so that it can be read against
// them.
Mask thin(const Mask& mask, ThinningMode mode, ThinningStats* stats) {
  const Grid& g = mask.grid;
  Mask out(g, 0);
  const Box box = bounding_box(mask);
  if (box.empty()) return out;
  Progress progress("thinning");
  // Work on the object's box padded by one background voxel on every side, as the references
  // pad the image (the border acts as background).
  const std::int64_t nx = box.hi[0] - box.lo[0] + 3, ny = box.hi[1] - box.lo[1] + 3, nz = box.hi[2] - box.lo[2] + 3;
  const std::int64_t sy = nx, sz = nx * ny;
  std::vector<std::uint8_t> img(std::size_t(nx * ny * nz), 0);
  for (std::int64_t k = 0; k < nz - 2; ++k)
    for (std::int64_t j = 0; j < ny - 2; ++j)
      for (std::int64_t i = 0; i < nx - 2; ++i)
        img[std::size_t((i + 1) + sy * (j + 1) + sz * (k + 1))] =
            mask(box.lo[0] + i, box.lo[1] + j, box.lo[2] + k) ? 1 : 0;
  std::array<std::int64_t, 27> off{};
  for (int n = 0; n < 27; ++n)
    off[std::size_t(n)] = kOff.dp[std::size_t(n)] * sz + kOff.dr[std::size_t(n)] * sy + kOff.dc[std::size_t(n)];
  auto neighbourhood = [&](std::int64_t idx) {
    std::uint32_t nb = 0;
    for (int n = 0; n < 27; ++n) nb |= std::uint32_t(img[std::size_t(idx + off[std::size_t(n)])]) << n;
    return nb;
  };
  // Surface voxels: object voxels with a background face neighbour. Only they can be border points.
  std::vector<std::int64_t> surface;
  std::vector<std::uint8_t> listed(img.size(), 0);
  const std::int64_t face[6] = {-1, 1, -sy, sy, -sz, sz};
  for (std::int64_t idx = 0; idx < std::int64_t(img.size()); ++idx) {
    if (!img[std::size_t(idx)]) continue;
    for (auto f : face)
      if (!img[std::size_t(idx + f)]) {
        surface.push_back(idx);
        listed[std::size_t(idx)] = 1;
        break;
      }
  }
  // Border directions in the references' order: W (r-1), E (r+1), S (c+1), N (c-1), U (p+1), B (p-1);
  // a volume of one slice uses only the first four.
  const std::int64_t border_offset[6] = {-sy, sy, 1, -1, sz, -sz};
  const int num_borders = g.size[2] == 1 ? 4 : 6;
  ThinningStats st;
  std::vector<std::int64_t> candidates;
  int unchanged = 0;
  while (unchanged < num_borders) {
    unchanged = 0;
    ++st.sweeps;
    for (int b = 0; b < num_borders; ++b) {
      candidates.clear();
      // Compact the surface list (drop deleted voxels) while looking for candidates.
      std::size_t keep = 0;
      for (const std::int64_t idx : surface) {
        if (!img[std::size_t(idx)]) {
          listed[std::size_t(idx)] = 0;
          continue;
        }
        surface[keep++] = idx;
        if (img[std::size_t(idx + border_offset[b])]) continue;
        ++st.tests;
        const std::uint32_t nb = neighbourhood(idx);
        if (__builtin_popcount(nb) == 2) continue;  // an end point
        if (!euler_invariant(nb) || !simple(nb)) continue;
        candidates.push_back(idx);
      }
      surface.resize(keep);
      // Sequential re-check in raster order.
      std::sort(candidates.begin(), candidates.end());
      bool changed = false;
      for (const std::int64_t idx : candidates) {
        const std::uint32_t nb = neighbourhood(idx);
        if (!simple(nb)) continue;
        // The fix: never delete the last voxel of a component or the end of a line.
        if (mode == ThinningMode::preserve && end_like(nb)) continue;
        img[std::size_t(idx)] = 0;
        changed = true;
        ++st.removed;
        for (auto f : face) {
          const std::int64_t m = idx + f;
          if (img[std::size_t(m)] && !listed[std::size_t(m)]) listed[std::size_t(m)] = 1, surface.push_back(m);
        }
      }
      if (!changed) ++unchanged;
    }
  }
  for (std::int64_t k = 0; k < nz - 2; ++k)
    for (std::int64_t j = 0; j < ny - 2; ++j)
      for (std::int64_t i = 0; i < nx - 2; ++i)
        out(box.lo[0] + i, box.lo[1] + j, box.lo[2] + k) = img[std::size_t((i + 1) + sy * (j + 1) + sz * (k + 1))];
  if (stats) *stats = st;
  return out;
}

}  // namespace lungplan::skeleton
