// A fast decimation: Garland-Heckbert quadric edge collapse in passes. Each pass prices every
// edge, takes the cheapest quarter, and collapses those whose ends lie in no ring of an earlier
// collapse of the pass (so that no collapse sees a stale neighbourhood), keeping the surface
// manifold: an edge collapses only when its ends share exactly the two neighbours of its two
// faces (the link condition) and no face turns over. CGAL's edge collapse does the same job
// about ten times slower on these meshes (docs/export.md); export.decimator chooses.
#include <Eigen/Dense>
#include <algorithm>
#include <cmath>

#include "core/parallel.hpp"
#include "export/surface.hpp"

namespace lungplan::exporter {

namespace {

using Quadric = Eigen::Matrix4d;

struct EdgeCost {
  float cost;
  int a, b;
};

}  // namespace

void decimate_fast(Mesh& m, double keep_ratio) {
  const std::size_t target = std::size_t(double(m.triangles.size()) * keep_ratio);
  if (m.triangles.size() < 100 || keep_ratio >= 1.0) return;
  const std::size_t nv = m.vertices.size();
  std::vector<Quadric> q(nv, Quadric::Zero());
  auto normal = [&](const std::array<int, 3>& t, const std::vector<Vec3>& v) {
    return Vec3((v[std::size_t(t[1])] - v[std::size_t(t[0])]).cross(v[std::size_t(t[2])] - v[std::size_t(t[0])]));
  };
  for (const auto& t : m.triangles) {
    Vec3 n = normal(t, m.vertices);
    const double len = n.norm();
    if (len < 1e-12) continue;
    n /= len;
    const Eigen::Vector4d p(n.x(), n.y(), n.z(), -n.dot(m.vertices[std::size_t(t[0])]));
    const Quadric k = p * p.transpose() * len;
    for (int v : t) q[std::size_t(v)] += k;
  }
  auto err = [&](const Quadric& k, const Vec3& x) {
    const Eigen::Vector4d h(x.x(), x.y(), x.z(), 1.0);
    return h.dot(k * h);
  };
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
  std::vector<int> na, nb, common;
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
      return std::pair<const int*, const int*>(vf_flat.data() + vf_start[std::size_t(v)], vf_flat.data() + vf_start[std::size_t(v) + 1]);
    };
    // Price every edge once.
    std::vector<EdgeCost> edges;
    edges.reserve(m.triangles.size() * 3 / 2);
    for (const auto& t : m.triangles)
      for (int e = 0; e < 3; ++e)
        if (t[e] < t[(e + 1) % 3]) edges.push_back({0.0f, t[e], t[(e + 1) % 3]});
    parallel_for(0, std::int64_t(edges.size()), [&](std::int64_t b, std::int64_t e) {
      for (std::int64_t i = b; i < e; ++i) {
        double c;
        place(edges[std::size_t(i)].a, edges[std::size_t(i)].b, c);
        edges[std::size_t(i)].cost = float(c);
      }
    }, 4096);
    const std::size_t want = std::min(edges.size(), std::max<std::size_t>(1, (m.triangles.size() - target) / 2 + 1));
    const std::size_t take = std::min(edges.size(), std::max(want, edges.size() / 4));
    std::nth_element(edges.begin(), edges.begin() + std::ptrdiff_t(take - 1), edges.end(),
                     [](const EdgeCost& x, const EdgeCost& y) { return x.cost < y.cost; });
    edges.resize(take);
    std::sort(edges.begin(), edges.end(), [](const EdgeCost& x, const EdgeCost& y) {
      return x.cost < y.cost || (x.cost == y.cost && (x.a < y.a || (x.a == y.a && x.b < y.b)));
    });
    lock.assign(m.vertices.size(), 0);
    std::vector<char> face_dead(m.triangles.size(), 0);
    std::vector<int> remap(m.vertices.size());
    for (std::size_t i = 0; i < remap.size(); ++i) remap[i] = int(i);
    std::size_t faces = m.triangles.size();
    std::size_t collapsed = 0;
    auto ring = [&](int v, std::vector<int>& out) {
      out.clear();
      const auto [fb, fe] = faces_of(v);
      for (const int* f = fb; f != fe; ++f)
        for (int w : m.triangles[std::size_t(*f)])
          if (w != v) out.push_back(w);
      std::sort(out.begin(), out.end());
      out.erase(std::unique(out.begin(), out.end()), out.end());
    };
    for (const auto& ec : edges) {
      if (faces <= target) break;
      if (lock[std::size_t(ec.a)] || lock[std::size_t(ec.b)]) continue;
      // Unlocked ends are not in the ring of any collapse of this pass, so their faces hold no
      // vertex that moved or went: what they see is current.
      ring(ec.a, na);
      ring(ec.b, nb);
      common.clear();
      std::set_intersection(na.begin(), na.end(), nb.begin(), nb.end(), std::back_inserter(common));
      int shared = 0;
      for (auto [f, fe] = faces_of(ec.a); f != fe; ++f) {
        const auto& t = m.triangles[std::size_t(*f)];
        shared += (t[0] == ec.b || t[1] == ec.b || t[2] == ec.b);
      }
      if (shared != 2 || common.size() != 2) continue;
      double c;
      const Vec3 x = place(ec.a, ec.b, c);
      bool flips = false;
      for (int v : {ec.a, ec.b}) {
        for (auto [fp, fe] = faces_of(v); fp != fe; ++fp) {
          const auto& t = m.triangles[std::size_t(*fp)];
          const bool on_edge = (t[0] == ec.a || t[1] == ec.a || t[2] == ec.a) && (t[0] == ec.b || t[1] == ec.b || t[2] == ec.b);
          if (on_edge) continue;
          std::array<Vec3, 3> p;
          for (int k = 0; k < 3; ++k) {
            const int w = t[std::size_t(k)];
            p[std::size_t(k)] = (w == ec.a || w == ec.b) ? x : m.vertices[std::size_t(w)];
          }
          const Vec3 before = normal(t, m.vertices), after = (p[1] - p[0]).cross(p[2] - p[0]);
          if (before.dot(after) <= 0.2 * before.norm() * after.norm()) {
            flips = true;
            break;
          }
        }
        if (flips) break;
      }
      if (flips) continue;
      // Collapse b into a; lock the neighbourhood for the rest of this pass.
      m.vertices[std::size_t(ec.a)] = x;
      q[std::size_t(ec.a)] += q[std::size_t(ec.b)];
      remap[std::size_t(ec.b)] = ec.a;
      for (auto [fp, fe] = faces_of(ec.b); fp != fe; ++fp) {
        const auto& t = m.triangles[std::size_t(*fp)];
        if (t[0] == ec.a || t[1] == ec.a || t[2] == ec.a) {
          face_dead[std::size_t(*fp)] = 1;
          --faces;
        }
      }
      lock[std::size_t(ec.a)] = lock[std::size_t(ec.b)] = 1;
      for (int w : na) lock[std::size_t(w)] = 1;
      for (int w : nb) lock[std::size_t(w)] = 1;
      ++collapsed;
    }
    // Apply: drop dead faces, remap vertices, compact.
    std::vector<int> index(m.vertices.size(), -1);
    Mesh next;
    next.vertices.reserve(m.vertices.size());
    next.triangles.reserve(faces);
    for (std::size_t f = 0; f < m.triangles.size(); ++f) {
      if (face_dead[f]) continue;
      std::array<int, 3> t{};
      for (int k = 0; k < 3; ++k) {
        const int v = remap[std::size_t(m.triangles[f][std::size_t(k)])];
        if (index[std::size_t(v)] < 0) {
          index[std::size_t(v)] = int(next.vertices.size());
          next.vertices.push_back(m.vertices[std::size_t(v)]);
        }
        t[std::size_t(k)] = index[std::size_t(v)];
      }
      next.triangles.push_back(t);
    }
    std::vector<Quadric> q2(next.vertices.size());
    for (std::size_t v = 0; v < index.size(); ++v)
      if (index[v] >= 0) q2[std::size_t(index[v])] = q[v];
    q.swap(q2);
    m.vertices.swap(next.vertices);
    m.triangles.swap(next.triangles);
    if (collapsed == 0) break;
  }
}

}  // namespace lungplan::exporter
