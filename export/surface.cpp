#include "export/surface.hpp"

#include <algorithm>
#include <cstdint>
#include <cstring>
#include <map>
#include <unordered_map>

#include "core/filters.hpp"
#include "core/parallel.hpp"
#include "core/progress.hpp"

namespace lungplan::exporter {

void Mesh::append(const Mesh& o) {
  const int base = int(vertices.size());
  vertices.insert(vertices.end(), o.vertices.begin(), o.vertices.end());
  for (auto t : o.triangles) triangles.push_back({t[0] + base, t[1] + base, t[2] + base});
  if (!o.colours.empty() || !colours.empty()) {
    colours.resize(std::size_t(base), colour);
    if (o.colours.empty())
      colours.insert(colours.end(), o.vertices.size(), o.colour);
    else
      colours.insert(colours.end(), o.colours.begin(), o.colours.end());
  }
}

bool Mesh::closed_manifold() const {
  std::map<std::pair<int, int>, int> directed;
  for (const auto& t : triangles)
    for (int e = 0; e < 3; ++e) {
      if (t[e] == t[(e + 1) % 3]) return false;
      if (++directed[{t[e], t[(e + 1) % 3]}] > 1) return false;
    }
  for (const auto& [e, n] : directed)
    if (!directed.count({e.second, e.first})) return false;
  return true;
}

namespace {

// Cube corners (x, y, z in {0,1}) numbered c = x + 2y + 4z; the 12 edges by their two corners.
constexpr int kEdge[12][2] = {{0, 1}, {2, 3}, {4, 5}, {6, 7}, {0, 2}, {1, 3},
                              {4, 6}, {5, 7}, {0, 4}, {1, 5}, {2, 6}, {3, 7}};

int edge_of(int a, int b) {
  for (int e = 0; e < 12; ++e)
    if ((kEdge[e][0] == a && kEdge[e][1] == b) || (kEdge[e][0] == b && kEdge[e][1] == a)) return e;
  return -1;
}

// Faces as corner cycles, counter-clockwise seen from outside the cube.
constexpr int kFace[6][4] = {{0, 4, 6, 2}, {1, 3, 7, 5}, {0, 1, 5, 4}, {2, 6, 7, 3}, {0, 2, 3, 1}, {4, 5, 7, 6}};

struct Table {
  std::array<std::vector<std::vector<int>>, 256> loops;  // per configuration, loops of edge ids
  Table() {
    for (int cfg = 0; cfg < 256; ++cfg) {
      auto in = [&](int c) { return (cfg >> c) & 1; };
      // Directed segments on the faces: from the crossing where the boundary (ccw) enters the
      // inside to where it leaves, so that the inside lies to the left seen from outside.
      std::map<int, int> next;  // edge -> edge
      for (const auto& f : kFace) {
        int crossings[4], n = 0;
        for (int k = 0; k < 4; ++k) {
          const int a = f[k], b = f[(k + 1) % 4];
          if (in(a) != in(b)) crossings[n++] = k;
        }
        if (n == 0) continue;
        // Crossing k lies on face side (f[k], f[k+1]): "leaving" when f[k] is inside. Each
        // segment joins a leaving crossing to the next entering one, cutting off the outside
        // corners between them (an ambiguous face thus joins its inside corners, the same way
        // from both cubes that share it).
        std::vector<int> enter, leave;
        for (int q = 0; q < n; ++q) {
          const int k = crossings[q];
          (in(f[k]) ? leave : enter).push_back(k);
        }
        for (int k : leave) {
          // The next entering crossing after k (ccw), unless the face is ambiguous.
          int best = -1;
          for (int step = 1; step <= 4; ++step) {
            const int kk = (k + step) % 4;
            if (std::find(enter.begin(), enter.end(), kk) != enter.end()) {
              best = kk;
              break;
            }
          }
          next[edge_of(f[k], f[(k + 1) % 4])] = edge_of(f[best], f[(best + 1) % 4]);
        }
      }
      // Loops -> triangle fans.
      std::map<int, int> remaining = next;
      while (!remaining.empty()) {
        std::vector<int> loop;
        int e = remaining.begin()->first;
        while (remaining.count(e)) {
          loop.push_back(e);
          const int n2 = remaining[e];
          remaining.erase(e);
          e = n2;
        }
        // The loop runs clockwise seen from outside the object: store it the other way round.
        std::reverse(loop.begin(), loop.end());
        loops[std::size_t(cfg)].push_back(loop);
      }
    }
  }
};

const Table& table() {
  static const Table t;
  return t;
}

}  // namespace

// Long because marching cubes' walk over the cells, its vertex per crossed edge and the
// orientation fix share one set of arrays.
Mesh extract_surface(const Mask& mask, int label) {
  const Grid& g = mask.grid;
  Mesh m;
  const Box box = [&] {
    if (label == 0) return bounding_box(mask);
    Mask sel(g, 0);
    for (std::size_t n = 0; n < sel.data.size(); ++n) sel.data[n] = mask.data[n] == label;
    return bounding_box(sel);
  }();
  if (box.empty()) return m;
  auto inside = [&](std::int64_t i, std::int64_t j, std::int64_t k) -> int {
    if (!g.contains(i, j, k)) return 0;
    const std::uint8_t v = mask(i, j, k);
    return label == 0 ? v != 0 : v == label;
  };
  // Cubes between voxel centres, one layer beyond the box so the surface closes at the border.
  const std::int64_t i0 = box.lo[0] - 1, j0 = box.lo[1] - 1, k0 = box.lo[2] - 1;
  const std::int64_t ni = box.hi[0] - box.lo[0] + 2, nj = box.hi[1] - box.lo[1] + 2, nk = box.hi[2] - box.lo[2] + 2;
  // Vertices on grid edges between voxel centres, keyed by (lower voxel, axis). Per k-slab in
  // parallel, welded afterwards by key.
  const auto& tab = table();
  // A loop of three is a triangle, of four two triangles; a longer one (not planar in general,
  // and partly lying on a face the neighbouring cube shares) is fanned around its centroid, a
  // vertex of its own.
  struct Slab {
    std::vector<std::array<std::uint64_t, 3>> tris;  // as keys; kCentre + n for the slab's centre n
    std::vector<Vec3> centres;
  };
  constexpr std::uint64_t kCentre = std::uint64_t(1) << 62;
  std::vector<Slab> slabs(static_cast<std::size_t>(nk));
  const std::uint64_t sx = std::uint64_t(ni + 2), sy = std::uint64_t(nj + 2);
  auto key = [&](std::int64_t i, std::int64_t j, std::int64_t k, int axis) {
    return ((std::uint64_t(k - k0 + 1) * sy + std::uint64_t(j - j0 + 1)) * sx + std::uint64_t(i - i0 + 1)) * 3 +
           std::uint64_t(axis);
  };
  parallel_for(
      0, nk,
      [&](std::int64_t b, std::int64_t e) {
        for (std::int64_t kk = b; kk < e; ++kk) {
          Slab& s = slabs[std::size_t(kk)];
          const std::int64_t k = k0 + kk;
          for (std::int64_t j = j0; j < j0 + nj; ++j) {
            // Rows of the four voxel lines the cubes of this row span, when all lie in the volume:
            // eight cubes at once are skipped where those lines are uniform (all outside or all
            // inside), which is most of the box.
            const bool rows_in = j >= 0 && k >= 0 && j + 1 < g.size[1] && k + 1 < g.size[2];
            const std::uint8_t* rows[4] = {nullptr, nullptr, nullptr, nullptr};
            if (rows_in)
              for (int r = 0; r < 4; ++r) rows[r] = &mask(0, j + (r & 1), k + (r >> 1));
            for (std::int64_t i = i0; i < i0 + ni; ++i) {
              if (rows_in && i >= 0 && i + 8 < g.size[0] && i + 8 < i0 + ni) {
                int uniform = 0;  // 1 all outside, 2 all inside
                std::uint64_t w[4];
                std::uint8_t last[4];
                for (int r = 0; r < 4; ++r) std::memcpy(&w[r], rows[r] + i, 8), last[r] = rows[r][i + 8];
                constexpr std::uint64_t ones = 0x0101010101010101ull, highs = 0x8080808080808080ull;
                if ((w[0] | w[1] | w[2] | w[3]) == 0 && (last[0] | last[1] | last[2] | last[3]) == 0) {
                  uniform = 1;
                } else if (label == 0) {
                  bool all = true;
                  for (int r = 0; r < 4; ++r) all = all && ((w[r] - ones) & ~w[r] & highs) == 0 && last[r] != 0;
                  uniform = all ? 2 : 0;
                } else {
                  const std::uint64_t lw = ones * std::uint64_t(std::uint8_t(label));
                  bool all = true;
                  for (int r = 0; r < 4; ++r) all = all && w[r] == lw && last[r] == std::uint8_t(label);
                  uniform = all ? 2 : 0;
                }
                if (uniform) {
                  i += 7;
                  continue;
                }
              }
              int cfg = 0;
              for (int c = 0; c < 8; ++c) cfg |= inside(i + (c & 1), j + ((c >> 1) & 1), k + ((c >> 2) & 1)) << c;
              if (cfg == 0 || cfg == 255) continue;
              for (const auto& loop : tab.loops[std::size_t(cfg)]) {
                std::vector<std::uint64_t> keys;
                std::vector<Vec3> at;  // the loop's points in index space
                Vec3 c = Vec3::Zero();
                for (const int edge : loop) {
                  const int a = kEdge[edge][0], bb = kEdge[edge][1];
                  const int lo = std::min(a, bb);
                  const int axis = (a ^ bb) == 1 ? 0 : (a ^ bb) == 2 ? 1 : 2;
                  keys.push_back(key(i + (lo & 1), j + ((lo >> 1) & 1), k + ((lo >> 2) & 1), axis));
                  Vec3 q{double(i + (lo & 1)), double(j + ((lo >> 1) & 1)), double(k + ((lo >> 2) & 1))};
                  q[axis] += 0.5;
                  c += q;
                  at.push_back(q);
                }
                if (keys.size() == 3) {
                  s.tris.push_back({keys[0], keys[1], keys[2]});
                  continue;
                }
                if (keys.size() == 4) {
                  // Two triangles across the shorter diagonal (inside the cube, so shared with no
                  // other cube): half the triangles of a fan, on the flat stretches that make up most
                  // of a surface.
                  const Vec3 sp = g.spacing;
                  const bool d02 =
                      (at[0] - at[2]).cwiseProduct(sp).squaredNorm() <= (at[1] - at[3]).cwiseProduct(sp).squaredNorm();
                  if (d02) {
                    s.tris.push_back({keys[0], keys[1], keys[2]});
                    s.tris.push_back({keys[0], keys[2], keys[3]});
                  } else {
                    s.tris.push_back({keys[0], keys[1], keys[3]});
                    s.tris.push_back({keys[1], keys[2], keys[3]});
                  }
                  continue;
                }
                const std::uint64_t centre = kCentre + s.centres.size();
                s.centres.push_back(c / double(keys.size()));
                for (std::size_t q = 0; q < keys.size(); ++q)
                  s.tris.push_back({centre, keys[q], keys[(q + 1) % keys.size()]});
              }
            }
          }
        }
      },
      4);
  std::unordered_map<std::uint64_t, int> index;
  std::size_t total = 0;
  for (const auto& s : slabs) total += s.tris.size();
  index.reserve(total);
  m.triangles.reserve(total);
  for (const auto& s : slabs) {
    const int centre_base = int(m.vertices.size());
    for (const auto& c : s.centres) m.vertices.push_back(g.to_world(c));
    for (const auto& tk : s.tris) {
      std::array<int, 3> t;
      for (int q = 0; q < 3; ++q) {
        if (tk[q] >= kCentre) {
          t[q] = centre_base + int(tk[q] - kCentre);
          continue;
        }
        auto [it, added] = index.try_emplace(tk[q], int(m.vertices.size()));
        if (added) {
          const std::uint64_t kq = tk[q] / 3;
          const int axis = int(tk[q] % 3);
          const std::int64_t i = std::int64_t(kq % sx) - 1 + i0, j = std::int64_t((kq / sx) % sy) - 1 + j0,
                             k = std::int64_t(kq / (sx * sy)) - 1 + k0;
          Vec3 c{double(i), double(j), double(k)};
          c[axis] += 0.5;  // the edge's midpoint
          m.vertices.push_back(g.to_world(c));
        }
        t[q] = it->second;
      }
      m.triangles.push_back(t);
    }
  }
  // Index space may be left-handed (a flipped axis): keep the triangles facing outward in LPS.
  if (g.index_to_world_matrix().determinant() < 0)
    for (auto& t : m.triangles) std::swap(t[1], t[2]);
  return m;
}

// Long because the flat neighbour table built at its start serves every pass after it.
void smooth(Mesh& m, int iterations) {
  if (iterations <= 0 || m.vertices.empty()) return;
  // Neighbours of each vertex as one flat array (start[v] .. start[v + 1]), deduplicated.
  const std::size_t nv = m.vertices.size();
  std::vector<std::int64_t> start(nv + 1, 0);
  for (const auto& t : m.triangles)
    for (int v : t) start[std::size_t(v) + 1] += 2;
  for (std::size_t v = 0; v < nv; ++v) start[v + 1] += start[v];
  std::vector<int> flat(std::size_t(start.back()));
  {
    std::vector<std::int64_t> fill(start.begin(), start.end() - 1);
    for (const auto& t : m.triangles)
      for (int e = 0; e < 3; ++e) {
        flat[std::size_t(fill[std::size_t(t[e])]++)] = t[(e + 1) % 3];
        flat[std::size_t(fill[std::size_t(t[e])]++)] = t[(e + 2) % 3];
      }
  }
  std::vector<int> count(nv, 0);
  parallel_for(
      0, std::int64_t(nv),
      [&](std::int64_t b, std::int64_t e) {
        for (std::int64_t v = b; v < e; ++v) {
          int* lo = flat.data() + start[std::size_t(v)];
          int* hi = flat.data() + start[std::size_t(v) + 1];
          std::sort(lo, hi);
          count[std::size_t(v)] = int(std::unique(lo, hi) - lo);
        }
      },
      4096);
  struct Neighbours {
    const int* begin_;
    int size_;
    bool empty() const { return size_ == 0; }
    std::size_t size() const { return std::size_t(size_); }
    const int* begin() const { return begin_; }
    const int* end() const { return begin_ + size_; }
  };
  auto neighbours = [&](std::size_t v) { return Neighbours{flat.data() + start[v], count[v]}; };
  std::vector<Vec3> tmp(m.vertices.size());
  auto pass = [&](double factor) {
    parallel_for(
        0, std::int64_t(m.vertices.size()),
        [&](std::int64_t b, std::int64_t e) {
          for (std::int64_t i = b; i < e; ++i) {
            const Neighbours n = neighbours(std::size_t(i));
            if (n.empty()) {
              tmp[std::size_t(i)] = m.vertices[std::size_t(i)];
              continue;
            }
            Vec3 c = Vec3::Zero();
            for (int q : n) c += m.vertices[std::size_t(q)];
            c /= double(n.size());
            tmp[std::size_t(i)] = m.vertices[std::size_t(i)] + factor * (c - m.vertices[std::size_t(i)]);
          }
        },
        4096);
    m.vertices.swap(tmp);
  };
  for (int it = 0; it < iterations; ++it) {
    pass(0.5);    // lambda
    pass(-0.53);  // mu: undoes the shrinking
  }
}

std::vector<Mesh> split_components(const Mesh& m) {
  // Union-find over vertices joined by triangles.
  std::vector<int> parent(m.vertices.size());
  for (std::size_t v = 0; v < parent.size(); ++v) parent[v] = int(v);
  const auto find = [&](int v) {
    while (parent[std::size_t(v)] != v) v = parent[std::size_t(v)] = parent[std::size_t(parent[std::size_t(v)])];
    return v;
  };
  for (const auto& t : m.triangles)
    for (int k = 1; k < 3; ++k) parent[std::size_t(find(t[std::size_t(k)]))] = find(t[0]);
  std::unordered_map<int, std::size_t> which;
  std::vector<Mesh> parts;
  std::vector<int> local(m.vertices.size(), -1);
  for (const auto& t : m.triangles) {
    const int root = find(t[0]);
    auto [it, fresh] = which.emplace(root, parts.size());
    if (fresh) {
      parts.emplace_back();
      parts.back().name = m.name, parts.back().colour = m.colour, parts.back().opacity = m.opacity;
    }
    Mesh& part = parts[it->second];
    std::array<int, 3> lt{};
    for (int k = 0; k < 3; ++k) {
      const auto v = std::size_t(t[std::size_t(k)]);
      if (local[v] < 0) {
        local[v] = int(part.vertices.size());
        part.vertices.push_back(m.vertices[v]);
        if (m.has_vertex_colours()) part.colours.push_back(m.colours[v]);
      }
      lt[std::size_t(k)] = local[v];
    }
    part.triangles.push_back(lt);
  }
  return parts;
}

double enclosed_volume(const Mesh& m) {
  double six_v = 0;
  for (const auto& t : m.triangles)
    six_v += m.vertices[std::size_t(t[0])].dot(m.vertices[std::size_t(t[1])].cross(m.vertices[std::size_t(t[2])]));
  return six_v / 6.0;
}

Mesh surface(const Mask& mask, int label, const SurfaceOptions& o) {
  Mesh m = extract_surface(mask, label);
  smooth(m, o.smoothing_iterations);
  if (o.keep_ratio >= 1.0) return m;
  // Small pieces are kept as they are: decimation would flatten them (a 40-voxel component
  // became a two-triangle sliver of no volume). The rest is decimated together.
  Mesh big, small, out;
  big.name = small.name = out.name = m.name;
  for (const Mesh& part : split_components(m)) (part.size() < kKeepUndecimated ? small : big).append(part);
  if (!big.triangles.empty()) {
    if (o.cgal)
      decimate(big, o.keep_ratio);
    else
      decimate_fast(big, o.keep_ratio);
  }
  // And no piece without a volume is kept (a hundredth of a voxel's: a smoothed single voxel
  // keeps about 1.5 hundredths).
  const double min_volume = 0.01 * mask.grid.voxel_volume_mm3();
  for (const Mesh* whole : {&small, &big})
    for (const Mesh& part : split_components(*whole))
      if (part.size() >= 4 && std::abs(enclosed_volume(part)) >= min_volume) out.append(part);
  out.colour = m.colour, out.opacity = m.opacity;
  return out;
}

}  // namespace lungplan::exporter
