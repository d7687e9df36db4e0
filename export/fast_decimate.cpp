// A fast decimation: Garland-Heckbert quadric edge collapse in passes. Each pass prices every
// edge, takes the cheapest eighth (or as many as are still to go), and collapses them in order
// unless an end was already an end of a collapse of the pass (faces are read through the pass's
// collapses, so no collapse sees a stale neighbourhood), in two halves of the
// mesh at once (split at a median plane that turns each pass), keeping the surface
// manifold: an edge collapses only when its ends share exactly the two neighbours of its two
// faces (the link condition) and no face turns over. CGAL's edge collapse does the same job
// about ten times slower on these meshes (docs/export.md); export.decimator chooses.
#include <algorithm>
#include <array>
#include <cmath>

#include <tbb/parallel_sort.h>

#include "core/parallel.hpp"
#include "core/stats.hpp"
#include "export/surface.hpp"

namespace lungplan::exporter {

namespace {

// A symmetric 4x4 quadric, its upper triangle row by row (10 numbers instead of 16).
struct Quadric {
  std::array<double, 10> q{};
  static Quadric plane(double a, double b, double c, double d, double w) {
    return {{{w * a * a, w * a * b, w * a * c, w * a * d, w * b * b, w * b * c, w * b * d, w * c * c, w * c * d,
              w * d * d}}};
  }
  Quadric& operator+=(const Quadric& o) {
    for (std::size_t i = 0; i < 10; ++i) q[i] += o.q[i];
    return *this;
  }
  friend Quadric operator+(Quadric a, const Quadric& b) { return a += b; }
  // The error v^T Q v at v = (x, y, z, 1).
  double operator()(const Vec3& v) const {
    const double x = v.x(), y = v.y(), z = v.z();
    return x * (q[0] * x + 2 * (q[1] * y + q[2] * z + q[3])) + y * (q[4] * y + 2 * (q[5] * z + q[6])) +
           z * (q[7] * z + 2 * q[8]) + q[9];
  }
};

struct EdgeCost {
  float cost;
  int a, b;
};

}  // namespace

// Long because it is the quadric edge collapse in one piece (Garland and Heckbert): the quadrics,
// the placement of a collapsed vertex and the passes share the vertex, face and quadric arrays.
void decimate_fast(Mesh& m, double keep_ratio) {
  const std::size_t target = std::size_t(double(m.triangles.size()) * keep_ratio);
  if (m.triangles.size() < 100 || keep_ratio >= 1.0) return;
  const std::size_t nv = m.vertices.size();
  std::vector<Quadric> q(nv);
  auto normal = [&](const std::array<int, 3>& t, const std::vector<Vec3>& v) {
    return Vec3((v[std::size_t(t[1])] - v[std::size_t(t[0])]).cross(v[std::size_t(t[2])] - v[std::size_t(t[0])]));
  };
  for (const auto& t : m.triangles) {
    Vec3 n = normal(t, m.vertices);
    const double len = n.norm();
    if (len < 1e-12) continue;
    n /= len;
    const Quadric k = Quadric::plane(n.x(), n.y(), n.z(), -n.dot(m.vertices[std::size_t(t[0])]), len);
    for (int v : t) q[std::size_t(v)] += k;
  }
  auto err = [](const Quadric& k, const Vec3& x) { return k(x); };
  auto place = [&](int a, int b, double& cost) {
    const Quadric k = q[std::size_t(a)] + q[std::size_t(b)];
    const Vec3 pa = m.vertices[std::size_t(a)], pb = m.vertices[std::size_t(b)], mid = 0.5 * (pa + pb);
    Vec3 best = mid;
    cost = err(k, mid);
    for (const Vec3& c : {pa, pb})
      if (const double e = err(k, c); e < cost) cost = e, best = c;
    return best;
  };
  // Faces around each vertex, as one flat array (vf_start[v] .. vf_start[v + 1]).
  std::vector<int> vf_start, vf_flat;
  std::vector<char> lock;
  for (int pass = 0; pass < 40 && m.triangles.size() > target; ++pass) {
    vf_start.assign(m.vertices.size() + 1, 0);
    for (const auto& t : m.triangles)
      for (int v : t) ++vf_start[std::size_t(v) + 1];
    for (std::size_t v = 0; v < m.vertices.size(); ++v) vf_start[v + 1] += vf_start[v];
    vf_flat.assign(std::size_t(vf_start.back()), 0);
    {
      std::vector<int> fill(vf_start.begin(), vf_start.end() - 1);
      for (int f = 0; f < int(m.triangles.size()); ++f)
        for (int v : m.triangles[std::size_t(f)]) vf_flat[std::size_t(fill[std::size_t(v)]++)] = f;
    }
    auto faces_of = [&](int v) {
      return std::pair<const int*, const int*>(vf_flat.data() + vf_start[std::size_t(v)],
                                               vf_flat.data() + vf_start[std::size_t(v) + 1]);
    };
    // Price every edge once.
    std::vector<EdgeCost> edges;
    edges.reserve(m.triangles.size() * 3 / 2);
    for (const auto& t : m.triangles)
      for (int e = 0; e < 3; ++e)
        if (t[e] < t[(e + 1) % 3]) edges.push_back({0.0f, t[e], t[(e + 1) % 3]});
    parallel_for(
        0, std::int64_t(edges.size()),
        [&](std::int64_t b, std::int64_t e) {
          for (std::int64_t i = b; i < e; ++i) {
            double c;
            place(edges[std::size_t(i)].a, edges[std::size_t(i)].b, c);
            edges[std::size_t(i)].cost = float(c);
          }
        },
        4096);
    const std::size_t want = std::min(edges.size(), std::max<std::size_t>(1, (m.triangles.size() - target) / 2 + 1));
    const std::size_t take = std::min(edges.size(), std::max(want, edges.size() / 8));
    std::nth_element(edges.begin(), edges.begin() + std::ptrdiff_t(take - 1), edges.end(),
                     [](const EdgeCost& x, const EdgeCost& y) { return x.cost < y.cost; });
    edges.resize(take);
    // A total order, so the parallel sort gives one result whatever the threads.
    const auto cheaper = [](const EdgeCost& x, const EdgeCost& y) {
      return x.cost < y.cost || (x.cost == y.cost && (x.a < y.a || (x.a == y.a && x.b < y.b)));
    };
#ifdef LUNGPLAN_TSAN
    std::sort(edges.begin(), edges.end(), cheaper);  // TBB's threads are invisible to TSan (scripts/tsan)
#else
    tbb::parallel_sort(edges.begin(), edges.end(), cheaper);
#endif
    lock.assign(m.vertices.size(), 0);
    std::vector<char> face_dead(m.triangles.size(), 0);
    std::vector<int> remap(m.vertices.size());
    for (std::size_t i = 0; i < remap.size(); ++i) remap[i] = int(i);
    // The collapses run on two halves of the mesh at once: split at the median along an axis
    // that turns with each pass, each half collapses only edges whose whole neighbourhood lies on
    // its side, so the halves never touch the same vertex or face. The split, not the thread
    // count, decides what collapses: any number of threads gives the same mesh.
    const int axis = pass % 3;
    std::vector<char> side(m.vertices.size(), 0);
    {
      std::vector<double> coord;
      coord.reserve(m.vertices.size());
      for (const auto& t : m.triangles)
        for (int v : t)
          if (!side[std::size_t(v)]) side[std::size_t(v)] = 1, coord.push_back(m.vertices[std::size_t(v)][axis]);
      const double split = upper_median(coord);
      for (std::size_t v = 0; v < side.size(); ++v) side[v] = m.vertices[v][axis] < split ? 0 : 1;
    }
    // Vertices whose faces lie wholly on their side: the only ones a half may collapse.
    std::vector<char> inner(m.vertices.size(), 0);
    parallel_for(
        0, std::int64_t(m.vertices.size()),
        [&](std::int64_t b, std::int64_t e) {
          for (std::int64_t v = b; v < e; ++v) {
            bool in = true;
            for (auto [f, fe] = faces_of(int(v)); f != fe && in; ++f)
              for (int w : m.triangles[std::size_t(*f)]) in = in && side[std::size_t(w)] == side[std::size_t(v)];
            inner[std::size_t(v)] = in;
          }
        },
        8192);
    const std::size_t excess = m.triangles.size() - target;
    std::array<std::size_t, 2> removed{}, collapses{};
    // A face as it stands now: its corners through this pass's collapses (b went to a, and a,
    // locked, goes nowhere else this pass), or nothing when it died.
    auto current = [&](int f, std::array<int, 3>& t) {
      if (face_dead[std::size_t(f)]) return false;
      t = m.triangles[std::size_t(f)];
      for (int& v : t) v = remap[std::size_t(v)];
      return true;
    };
    auto run_side = [&](int k) {
      std::vector<int> mark(m.vertices.size(), 0);
      int stamp_counter = 0;
      const std::size_t budget = (excess + 1) / 2;
      std::array<int, 3> t;
      for (const auto& ec : edges) {
        if (removed[std::size_t(k)] >= budget) break;
        if (side[std::size_t(ec.a)] != k || side[std::size_t(ec.b)] != k) continue;
        if (lock[std::size_t(ec.a)] || lock[std::size_t(ec.b)]) continue;
        if (!inner[std::size_t(ec.a)] || !inner[std::size_t(ec.b)]) continue;
        // Only the ends of this pass's collapses are locked: the survivor's face list lacks the
        // faces it took over, and the other end is gone. Every other vertex's faces, read
        // through `current`, are what they are now. The link condition: the rings of a and b
        // share exactly two vertices (counted with stamps, no sorting).
        const int stamp_a = ++stamp_counter, stamp_b = ++stamp_counter;
        for (auto [f, fe] = faces_of(ec.a); f != fe; ++f)
          if (current(*f, t))
            for (int w : t)
              if (w != ec.a) mark[std::size_t(w)] = stamp_a;
        std::size_t common = 0;
        for (auto [f, fe] = faces_of(ec.b); f != fe; ++f)
          if (current(*f, t))
            for (int w : t)
              if (w != ec.b && w != ec.a && mark[std::size_t(w)] == stamp_a) {
                mark[std::size_t(w)] = stamp_b;
                ++common;
              }
        int shared = 0;
        for (auto [f, fe] = faces_of(ec.a); f != fe; ++f)
          if (current(*f, t)) shared += (t[0] == ec.b || t[1] == ec.b || t[2] == ec.b);
        if (shared != 2 || common != 2) continue;
        double c;
        const Vec3 x = place(ec.a, ec.b, c);
        bool flips = false;
        for (int v : {ec.a, ec.b}) {
          for (auto [fp, fe] = faces_of(v); fp != fe && !flips; ++fp) {
            if (!current(*fp, t)) continue;
            const bool on_edge =
                (t[0] == ec.a || t[1] == ec.a || t[2] == ec.a) && (t[0] == ec.b || t[1] == ec.b || t[2] == ec.b);
            if (on_edge) continue;
            std::array<Vec3, 3> p;
            for (std::size_t c3 = 0; c3 < 3; ++c3) {
              const int w = t[c3];
              p[c3] = (w == ec.a || w == ec.b) ? x : m.vertices[std::size_t(w)];
            }
            const Vec3 before = normal(t, m.vertices), after = (p[1] - p[0]).cross(p[2] - p[0]);
            flips = before.dot(after) <= 0.2 * before.norm() * after.norm();
          }
          if (flips) break;
        }
        if (flips) continue;
        // Collapse b into a; lock both for the rest of this pass.
        m.vertices[std::size_t(ec.a)] = x;
        q[std::size_t(ec.a)] += q[std::size_t(ec.b)];
        for (auto [fp, fe] = faces_of(ec.b); fp != fe; ++fp) {
          if (!current(*fp, t)) continue;
          if (t[0] == ec.a || t[1] == ec.a || t[2] == ec.a) {
            face_dead[std::size_t(*fp)] = 1;
            ++removed[std::size_t(k)];
          }
        }
        remap[std::size_t(ec.b)] = ec.a;
        lock[std::size_t(ec.a)] = lock[std::size_t(ec.b)] = 1;
        ++collapses[std::size_t(k)];
      }
    };
    parallel_for(0, 2, [&](std::int64_t b, std::int64_t e) {
      for (std::int64_t k = b; k < e; ++k) run_side(int(k));
    });
    const std::size_t collapsed = collapses[0] + collapses[1];
    // Apply: drop dead faces and point the others at the vertex their collapsed corner went to
    // (b went to a, which no later collapse of the pass touched). Vertices are renumbered once,
    // at the end.
    std::size_t kept = 0;
    for (std::size_t f = 0; f < m.triangles.size(); ++f) {
      if (face_dead[f]) continue;
      auto t = m.triangles[f];
      for (int& v : t) v = remap[std::size_t(v)];
      m.triangles[kept++] = t;
    }
    m.triangles.resize(kept);
    if (collapsed == 0) break;
  }
  // Renumber the vertices the faces still use.
  std::vector<int> index(m.vertices.size(), -1);
  std::vector<Vec3> used;
  used.reserve(m.triangles.size() / 2 + 2);
  for (auto& t : m.triangles)
    for (int& v : t) {
      if (index[std::size_t(v)] < 0) {
        index[std::size_t(v)] = int(used.size());
        used.push_back(m.vertices[std::size_t(v)]);
      }
      v = index[std::size_t(v)];
    }
  m.vertices.swap(used);
}

}  // namespace lungplan::exporter
