#include "core/morphology.hpp"

#include <algorithm>
#include <atomic>
#include <deque>
#include <limits>
#include <numeric>

#include "core/edt.hpp"
#include "core/filters.hpp"
#include "core/parallel.hpp"

namespace lungplan {

namespace {

struct UnionFind {
  std::vector<std::uint32_t> parent;
  std::uint32_t add() {
    parent.push_back(std::uint32_t(parent.size()));
    return parent.back();
  }
  std::uint32_t find(std::uint32_t x) {
    while (parent[x] != x) {
      parent[x] = parent[parent[x]];
      x = parent[x];
    }
    return x;
  }
  void unite(std::uint32_t a, std::uint32_t b) {
    a = find(a), b = find(b);
    if (a == b) return;
    if (a < b)
      parent[b] = a;
    else
      parent[a] = b;
  }
};

}  // namespace

// Long because the run-based labelling (runs per row in parallel, the union of overlapping runs,
// the relabelling) shares one table of runs.
Components connected_components(const Mask& mask, Connectivity conn) {
  const Grid& g = mask.grid;
  const std::int64_t nx = g.size[0], ny = g.size[1], nz = g.size[2];
  const std::int64_t rows = ny * nz;
  // Runs of each row, found in parallel; row_start[r] indexes the first run of row r.
  std::vector<std::vector<Components::Run>> per_row(static_cast<std::size_t>(rows));
  parallel_for(
      0, rows,
      [&](std::int64_t b, std::int64_t e) {
        for (std::int64_t r = b; r < e; ++r) {
          const std::uint8_t* m = mask.data.data() + r * nx;
          for (std::int64_t i = 0; i < nx;) {
            if (!m[i]) {
              ++i;
              continue;
            }
            const std::int64_t i0 = i;
            while (i < nx && m[i]) ++i;
            per_row[std::size_t(r)].push_back({r, std::int32_t(i0), std::int32_t(i), 0});
          }
        }
      },
      64);
  std::vector<std::size_t> row_start(std::size_t(rows) + 1, 0);
  for (std::int64_t r = 0; r < rows; ++r)
    row_start[std::size_t(r) + 1] = row_start[std::size_t(r)] + per_row[std::size_t(r)].size();
  Components cc;
  cc.runs.reserve(row_start.back());
  for (auto& v : per_row) {
    cc.runs.insert(cc.runs.end(), v.begin(), v.end());
    std::vector<Components::Run>().swap(v);
  }
  UnionFind uf;
  uf.parent.reserve(cc.runs.size());
  for (std::size_t n = 0; n < cc.runs.size(); ++n) uf.add();
  const bool full = conn == Connectivity::full26;
  const std::int32_t reach = full ? 1 : 0;  // runs touch diagonally in i when 26-connected
  auto link_rows = [&](std::int64_t r, std::int64_t other) {
    std::size_t a = row_start[std::size_t(r)], a_end = row_start[std::size_t(r) + 1];
    std::size_t b = row_start[std::size_t(other)], b_end = row_start[std::size_t(other) + 1];
    while (a < a_end && b < b_end) {
      const auto& ra = cc.runs[a];
      const auto& rb = cc.runs[b];
      if (ra.i0 < rb.i1 + reach && rb.i0 < ra.i1 + reach) uf.unite(std::uint32_t(a), std::uint32_t(b));
      if (ra.i1 < rb.i1)
        ++a;
      else
        ++b;
    }
  };
  for (std::int64_t k = 0; k < nz; ++k)
    for (std::int64_t j = 0; j < ny; ++j) {
      const std::int64_t r = j + ny * k;
      if (row_start[std::size_t(r)] == row_start[std::size_t(r) + 1]) continue;
      if (j > 0) link_rows(r, r - 1);
      if (k > 0) link_rows(r, r - ny);
      if (full) {
        if (j + 1 < ny && k > 0) link_rows(r, r + 1 - ny);
        if (j > 0 && k > 0) link_rows(r, r - 1 - ny);
      }
    }
  // Roots in raster order of their first run -> provisional labels; then sort by size.
  std::vector<std::uint32_t> root_label(cc.runs.size(), UINT32_MAX);
  std::vector<std::uint64_t> sizes;
  std::vector<std::size_t> first;
  for (std::size_t n = 0; n < cc.runs.size(); ++n) {
    const std::uint32_t root = uf.find(std::uint32_t(n));
    if (root_label[root] == UINT32_MAX) {
      root_label[root] = std::uint32_t(sizes.size());
      sizes.push_back(0);
      const auto& run = cc.runs[n];
      first.push_back(std::size_t(run.row * nx + run.i0));
    }
    const std::uint32_t lab = root_label[root];
    cc.runs[n].label = lab;
    sizes[lab] += std::uint64_t(cc.runs[n].i1 - cc.runs[n].i0);
  }
  std::vector<std::uint32_t> order(sizes.size());
  std::iota(order.begin(), order.end(), 0u);
  std::stable_sort(order.begin(), order.end(), [&](std::uint32_t a, std::uint32_t b) { return sizes[a] > sizes[b]; });
  std::vector<std::uint32_t> rank(sizes.size());
  for (std::size_t n = 0; n < order.size(); ++n) rank[order[n]] = std::uint32_t(n);
  for (auto& run : cc.runs) run.label = rank[run.label];
  cc.sizes.resize(sizes.size());
  cc.first_voxel.resize(sizes.size());
  for (std::size_t n = 0; n < order.size(); ++n) {
    cc.sizes[n] = sizes[order[n]];
    cc.first_voxel[n] = first[order[n]];
  }
  return cc;
}

Mask paint_components(const Grid& grid, const Components& cc, const std::function<bool(std::uint32_t)>& keep) {
  Mask out(grid, 0);
  std::vector<char> wanted(cc.count());
  for (std::size_t n = 0; n < cc.count(); ++n) wanted[n] = keep(std::uint32_t(n)) ? 1 : 0;
  const std::int64_t nx = grid.size[0];
  for (const auto& run : cc.runs)
    if (wanted[run.label]) std::fill_n(out.data.begin() + run.row * nx + run.i0, run.i1 - run.i0, std::uint8_t(1));
  return out;
}

std::uint64_t keep_largest_component(Mask& mask, Connectivity conn) {
  const Components cc = connected_components(mask, conn);
  if (cc.count() == 0) return 0;
  mask = paint_components(mask.grid, cc, [](std::uint32_t l) { return l == 0; });
  return cc.sizes[0];
}

Mask flood_fill(const Grid& g, const std::vector<std::size_t>& seeds, const std::function<bool(std::size_t)>& inside,
                Connectivity conn) {
  Mask region(g, 0);
  std::vector<std::size_t> stack;
  for (auto s : seeds)
    if (s < region.data.size() && !region.data[s] && inside(s)) region.data[s] = 1, stack.push_back(s);
  const std::int64_t nx = g.size[0], ny = g.size[1], nz = g.size[2];
  const int range = 1;
  while (!stack.empty()) {
    const std::size_t idx = stack.back();
    stack.pop_back();
    const Index3 p = g.unlinear(idx);
    for (int dz = -range; dz <= range; ++dz)
      for (int dy = -range; dy <= range; ++dy)
        for (int dx = -range; dx <= range; ++dx) {
          const int manhattan = std::abs(dx) + std::abs(dy) + std::abs(dz);
          if (manhattan == 0 || (conn == Connectivity::face6 && manhattan != 1)) continue;
          const std::int64_t x = p[0] + dx, y = p[1] + dy, z = p[2] + dz;
          if (x < 0 || y < 0 || z < 0 || x >= nx || y >= ny || z >= nz) continue;
          const std::size_t n = std::size_t(x + nx * (y + ny * z));
          if (region.data[n] || !inside(n)) continue;
          region.data[n] = 1;
          stack.push_back(n);
        }
  }
  return region;
}

void fill_holes(Mask& mask) {
  const Grid& g = mask.grid;
  // Background components (6-connected) that touch the border are outside; the rest are holes.
  Mask background(g, 0);
  for (std::size_t n = 0; n < mask.data.size(); ++n) background.data[n] = mask.data[n] ? 0 : 1;
  const Components cc = connected_components(background, Connectivity::face6);
  background = Mask();
  std::vector<char> touches(cc.count(), 0);
  const std::int64_t nx = g.size[0], ny = g.size[1], nz = g.size[2];
  for (const auto& run : cc.runs) {
    const std::int64_t j = run.row % ny, k = run.row / ny;
    if (run.i0 == 0 || run.i1 == nx || j == 0 || j == ny - 1 || k == 0 || k == nz - 1) touches[run.label] = 1;
  }
  for (const auto& run : cc.runs)
    if (!touches[run.label]) std::fill_n(mask.data.begin() + run.row * nx + run.i0, run.i1 - run.i0, std::uint8_t(1));
}

namespace {

// Fills the background components of the slices of `box` normal to axis `normal` that do not reach
// the box's edge (the mask's holes in that slice) and have at most max_pixels pixels; returns the
// voxels filled. Outside the mask's bounding box all is background, joined to the slice's border,
// so the box stands for the whole slice.
std::uint64_t fill_slice_holes(Mask& mask, int normal, const Box& box, std::uint64_t max_pixels) {
  const Grid& g = mask.grid;
  const std::int64_t nx = g.size[0], ny = g.size[1];
  const int ua = (normal + 1) % 3, va = (normal + 2) % 3;
  const std::int64_t nu = box.hi[ua] - box.lo[ua] + 1, nv = box.hi[va] - box.lo[va] + 1;
  std::atomic<std::uint64_t> filled{0};
  parallel_for(box.lo[normal], box.hi[normal] + 1, [&](std::int64_t b, std::int64_t e) {
    std::vector<std::uint8_t> seen(std::size_t(nu * nv));
    std::vector<std::int64_t> stack, component;
    for (std::int64_t w = b; w < e; ++w) {
      std::fill(seen.begin(), seen.end(), 0);
      auto voxel = [&](std::int64_t u, std::int64_t v) {
        std::int64_t c[3];
        c[normal] = w, c[ua] = box.lo[ua] + u, c[va] = box.lo[va] + v;
        return std::size_t(c[0] + nx * (c[1] + ny * c[2]));
      };
      for (std::int64_t start = 0; start < nu * nv; ++start) {
        if (seen[std::size_t(start)] || mask.data[voxel(start % nu, start / nu)]) continue;
        // One background component of the slice: flood it, note whether it reaches the border.
        bool border = false;
        component.clear();
        stack.assign(1, start);
        seen[std::size_t(start)] = 1;
        while (!stack.empty()) {
          const std::int64_t n = stack.back();
          stack.pop_back();
          component.push_back(n);
          const std::int64_t u = n % nu, v = n / nu;
          border = border || u == 0 || v == 0 || u == nu - 1 || v == nv - 1;
          const std::int64_t next[4][2] = {{u - 1, v}, {u + 1, v}, {u, v - 1}, {u, v + 1}};
          for (const auto& q : next) {
            if (q[0] < 0 || q[1] < 0 || q[0] >= nu || q[1] >= nv) continue;
            const std::int64_t m = q[0] + nu * q[1];
            if (seen[std::size_t(m)] || mask.data[voxel(q[0], q[1])]) continue;
            seen[std::size_t(m)] = 1;
            stack.push_back(m);
          }
        }
        if (border || component.size() > max_pixels) continue;
        for (std::int64_t n : component) mask.data[voxel(n % nu, n / nu)] = 1;
        filled += component.size();
      }
    }
  });
  return filled.load();
}

}  // namespace

void fill_holes_2d(Mask& mask) {
  const Box box = bounding_box(mask);
  if (!box.empty()) fill_slice_holes(mask, 2, box, std::numeric_limits<std::uint64_t>::max());
}

std::uint64_t fill_small_holes(Mask& mask, double max_area_mm2) {
  const Box box = bounding_box(mask);
  if (box.empty() || max_area_mm2 <= 0) return 0;
  const Grid& g = mask.grid;
  std::uint64_t filled = 0;
  for (int normal = 0; normal < 3; ++normal) {
    const int ua = (normal + 1) % 3, va = (normal + 2) % 3;
    filled += fill_slice_holes(mask, normal, box, std::uint64_t(max_area_mm2 / (g.spacing[ua] * g.spacing[va])));
  }
  return filled;
}

Mask dilate(const Mask& mask, double radius_mm) {
  const FloatVolume d2 = squared_distance_transform(mask, Feature::nonzero);
  Mask out(mask.grid, 0);
  const float r2 = float(radius_mm * radius_mm);
  for (std::size_t n = 0; n < out.data.size(); ++n) out.data[n] = d2.data[n] <= r2 ? 1 : 0;
  return out;
}

Mask erode(const Mask& mask, double radius_mm) {
  const FloatVolume d2 = squared_distance_transform(mask, Feature::zero);
  Mask out(mask.grid, 0);
  const float r2 = float(radius_mm * radius_mm);
  for (std::size_t n = 0; n < out.data.size(); ++n) out.data[n] = (mask.data[n] && d2.data[n] > r2) ? 1 : 0;
  return out;
}

std::uint64_t count_nonzero(const Mask& mask) {
  std::uint64_t n = 0;
  for (auto v : mask.data) n += v != 0;
  return n;
}

}  // namespace lungplan
