#include "skeleton/tree_builder.hpp"

#include <algorithm>
#include <cmath>
#include <deque>
#include <map>
#include <numeric>
#include <set>

#include "core/edt.hpp"
#include "core/error.hpp"
#include "core/filters.hpp"
#include "core/json.hpp"
#include "core/morphology.hpp"
#include "core/progress.hpp"
#include "core/stats.hpp"
#include "skeleton/bronchi.hpp"
#include "skeleton/thinning.hpp"

namespace lungplan::skeleton {

namespace {

// A root edge at most this share of the widest edge it meets, at its widest, is a stub, not the
// trachea; so many are dropped at most.
constexpr double kRootStubShare = 0.5;
constexpr int kMaxRootStubs = 4;

struct GNode {
  Vec3 pos;
  std::vector<int> edges;  // incident edge ids
  bool alive = true;
};

struct GEdge {
  int a = -1, b = -1;
  std::vector<std::size_t> voxels;  // from a to b, without the nodes' own voxels
  bool alive = true;
  double length = 0;
  double radius = 0;  // mean of the profile
};

struct Graph {
  std::vector<GNode> nodes;
  std::vector<GEdge> edges;
  int degree(int n) const {
    int d = 0;
    for (int e : nodes[std::size_t(n)].edges)
      if (edges[std::size_t(e)].alive) d += edges[std::size_t(e)].a == edges[std::size_t(e)].b ? 2 : 1;
    return d;
  }
  int other(int e, int n) const {
    return edges[std::size_t(e)].a == n ? edges[std::size_t(e)].b : edges[std::size_t(e)].a;
  }
  std::vector<int> live_edges(int n) const {
    std::vector<int> out;
    for (int e : nodes[std::size_t(n)].edges)
      if (edges[std::size_t(e)].alive && std::find(out.begin(), out.end(), e) == out.end()) out.push_back(e);
    return out;
  }
};

class Builder {
 public:
  Builder(const Mask& skel, const Mask& airways, const Settings& s) : skel_(skel), s_(s), g_(skel.grid) {
    // Radius: exact distance from each skeleton voxel to the nearest background voxel.
    const Box box = bounding_box(airways).grown(2, g_);
    box_ = box;
    depth_ = box.empty() ? FloatVolume() : distance_transform(crop(airways, box), Feature::zero);
    // The distance from a centreline voxel to the nearest outside voxel centre: the outside voxel
    // lies beyond the wall by up to a voxel and the centreline voxel off the axis by up to half
    // one, which on the phantom's truth cancel to within 0.1 mm.
  }

  double radius_at(std::size_t idx) const {
    const Index3 p = g_.unlinear(idx);
    const std::int64_t i = p[0] - box_.lo[0], j = p[1] - box_.lo[1], k = p[2] - box_.lo[2];
    if (depth_.empty() || !depth_.grid.contains(i, j, k)) return 0;
    return double(depth_(i, j, k));
  }

  // Long because nodes and edges are found in one pass over the skeleton's voxels sharing the
  // voxel-to-node map; the three passes are marked below.
  Graph parse(json& report) {
    Progress progress("skeleton graph");
    const std::int64_t nx = g_.size[0], ny = g_.size[1], nz = g_.size[2];
    std::vector<std::size_t> voxels;
    for (std::size_t n = 0; n < skel_.data.size(); ++n)
      if (skel_.data[n]) voxels.push_back(n);
    if (voxels.empty()) throw_input("the skeleton is empty: the airway mask holds no object voxels");
    std::map<std::size_t, int> degree;
    auto neighbours = [&](std::size_t n) {
      std::vector<std::size_t> out;
      const Index3 p = g_.unlinear(n);
      for (int dz = -1; dz <= 1; ++dz)
        for (int dy = -1; dy <= 1; ++dy)
          for (int dx = -1; dx <= 1; ++dx) {
            if (!dx && !dy && !dz) continue;
            const std::int64_t x = p[0] + dx, y = p[1] + dy, z = p[2] + dz;
            if (x < 0 || y < 0 || z < 0 || x >= nx || y >= ny || z >= nz) continue;
            const std::size_t m = g_.linear(x, y, z);
            if (skel_.data[m]) out.push_back(m);
          }
      return out;
    };
    std::map<std::size_t, std::vector<std::size_t>> nbrs;
    for (auto v : voxels) nbrs[v] = neighbours(v);
    // Nodes: end points and isolated voxels each, junction voxels (three or more neighbours) by cluster.
    std::map<std::size_t, int> node_of;
    std::vector<std::vector<std::size_t>> members_of;
    Graph gr;
    auto new_node = [&](const std::vector<std::size_t>& members) {
      Vec3 c = Vec3::Zero();
      for (auto m : members) c += world(m);
      gr.nodes.push_back({c / double(members.size()), {}, true});
      const int id = int(gr.nodes.size()) - 1;
      for (auto m : members) node_of[m] = id;
      members_of.push_back(members);
      return id;
    };
    for (auto v : voxels) {
      if (node_of.count(v)) continue;
      const std::size_t d = nbrs[v].size();
      if (d == 2) continue;
      if (d <= 1) {
        new_node({v});
        continue;
      }
      // A junction cluster: flood over junction voxels.
      std::vector<std::size_t> cluster{v}, stack{v};
      std::set<std::size_t> seen{v};
      while (!stack.empty()) {
        const auto c = stack.back();
        stack.pop_back();
        for (auto m : nbrs[c])
          if (nbrs[m].size() >= 3 && !seen.count(m)) seen.insert(m), cluster.push_back(m), stack.push_back(m);
      }
      new_node(cluster);
    }
    // Edges: walk from each node along regular voxels to the next node.
    std::set<std::size_t> walked;
    std::set<std::pair<int, int>> direct;
    auto trace = [&](int from, std::size_t prev, std::size_t cur) {
      GEdge e;
      e.a = from;
      while (!node_of.count(cur)) {
        walked.insert(cur);
        e.voxels.push_back(cur);
        std::size_t next = cur;
        for (auto m : nbrs[cur])
          if (m != prev && !(walked.count(m) && !node_of.count(m))) {
            next = m;
            break;
          }
        if (next == cur) {  // closed on itself: a loop of regular voxels
          const int n = new_node({cur});
          e.voxels.pop_back();
          e.b = n;
          gr.edges.push_back(e);
          return;
        }
        prev = cur;
        cur = next;
      }
      e.b = node_of[cur];
      gr.edges.push_back(e);
    };
    const std::size_t node_count = gr.nodes.size();
    for (int n = 0; n < int(node_count); ++n) {
      const std::vector<std::size_t> members = members_of[std::size_t(n)];
      for (auto m : members)
        for (auto nb : nbrs[m]) {
          if (node_of.count(nb)) {
            const int o = node_of[nb];
            if (o != n && !direct.count({std::min(n, o), std::max(n, o)})) {
              direct.insert({std::min(n, o), std::max(n, o)});
              gr.edges.push_back({n, o, {}, true, 0, 0});
            }
            continue;
          }
          if (walked.count(nb)) continue;
          trace(n, m, nb);
        }
    }
    // Loops with no node on them.
    for (auto v : voxels) {
      if (node_of.count(v) || walked.count(v)) continue;
      const int n = new_node({v});
      trace(n, v, nbrs[v].front());
    }
    for (std::size_t e = 0; e < gr.edges.size(); ++e) {
      gr.nodes[std::size_t(gr.edges[e].a)].edges.push_back(int(e));
      gr.nodes[std::size_t(gr.edges[e].b)].edges.push_back(int(e));
      measure(gr, int(e));
    }
    report["skeleton_voxels"] = voxels.size();
    report["graph_nodes"] = gr.nodes.size();
    report["graph_edges"] = gr.edges.size();
    return gr;
  }

  void measure(Graph& gr, int e) {
    GEdge& ed = gr.edges[std::size_t(e)];
    const auto line = centreline(gr, ed);
    ed.length = 0;
    for (std::size_t i = 1; i < line.size(); ++i) ed.length += (line[i] - line[i - 1]).norm();
    double r = 0;
    for (auto v : ed.voxels) r += radius_at(v);
    ed.radius =
        ed.voxels.empty() ? 0.5 * (node_radius(gr, ed.a) + node_radius(gr, ed.b)) : r / double(ed.voxels.size());
  }

  // The widest the lumen gets along an edge (a trachea cut by the volume's edge is narrow only
  // near the cut).
  double widest(const Graph& gr, const GEdge& e) const {
    double w = std::max(node_radius(gr, e.a), node_radius(gr, e.b));
    for (auto v : e.voxels) w = std::max(w, radius_at(v));
    return w;
  }

  double node_radius(const Graph& gr, int n) const {
    const Vec3& p = gr.nodes[std::size_t(n)].pos;
    const Index3 q = g_.nearest_index(p);
    return g_.contains(q[0], q[1], q[2]) ? radius_at(g_.linear(q[0], q[1], q[2])) : 0;
  }

  // Node, voxel path, node; smoothed by a moving average over five points (ends fixed), which
  // takes out most of the voxel staircase.
  std::vector<Vec3> centreline(const Graph& gr, const GEdge& e) const {
    std::vector<Vec3> line{gr.nodes[std::size_t(e.a)].pos};
    for (auto v : e.voxels) line.push_back(world(v));
    line.push_back(gr.nodes[std::size_t(e.b)].pos);
    if (line.size() < 5) return line;
    std::vector<Vec3> smooth = line;
    for (std::size_t i = 1; i + 1 < line.size(); ++i) {
      const std::size_t w = std::min<std::size_t>({2, i, line.size() - 1 - i});
      Vec3 sum = Vec3::Zero();
      for (std::size_t q = i - w; q <= i + w; ++q) sum += line[q];
      smooth[i] = sum / double(2 * w + 1);
    }
    return smooth;
  }

  // Joins the two edges of a node of degree two into one.
  void merge_through(Graph& gr, int n) {
    const auto es = gr.live_edges(n);
    if (es.size() != 2 || es[0] == es[1]) return;
    GEdge& e1 = gr.edges[std::size_t(es[0])];
    GEdge& e2 = gr.edges[std::size_t(es[1])];
    if (e1.a == e1.b || e2.a == e2.b) return;
    // Orient e1 to end at n and e2 to start at n.
    if (e1.a == n) std::swap(e1.a, e1.b), std::reverse(e1.voxels.begin(), e1.voxels.end());
    if (e2.b == n) std::swap(e2.a, e2.b), std::reverse(e2.voxels.begin(), e2.voxels.end());
    // The node's own voxel joins the path.
    const Index3 q = g_.nearest_index(gr.nodes[std::size_t(n)].pos);
    if (g_.contains(q[0], q[1], q[2])) e1.voxels.push_back(g_.linear(q[0], q[1], q[2]));
    e1.voxels.insert(e1.voxels.end(), e2.voxels.begin(), e2.voxels.end());
    e1.b = e2.b;
    e2.alive = false;
    gr.nodes[std::size_t(e1.b)].edges.push_back(es[0]);
    gr.nodes[std::size_t(n)].alive = false;
    measure(gr, es[0]);
  }

  void merge_all(Graph& gr) {
    for (int n = 0; n < int(gr.nodes.size()); ++n)
      if (gr.nodes[std::size_t(n)].alive && gr.degree(n) == 2 && gr.live_edges(n).size() == 2) merge_through(gr, n);
  }

  // Removes leaf edges shorter than the spur length at their junction. All short leaves of a
  // junction go at once, so that where a tube ends in a fan of spurs (at a cut face) the
  // junction becomes the end and no spur is merged into the tube.
  int prune_spurs(Graph& gr) {
    int pruned = 0;
    bool changed = true;
    while (changed) {
      changed = false;
      for (int j = 0; j < int(gr.nodes.size()); ++j) {
        if (!gr.nodes[std::size_t(j)].alive || gr.degree(j) < 3) continue;
        const double limit = std::max(s_.min_spur_length_mm, s_.spur_length_factor * node_radius(gr, j));
        std::vector<int> short_leaves;
        for (int e : gr.live_edges(j)) {
          const GEdge& ed = gr.edges[std::size_t(e)];
          if (ed.a == ed.b) continue;
          const int leaf = gr.other(e, j);
          if (gr.degree(leaf) == 1 && ed.length < limit) short_leaves.push_back(e);
        }
        if (short_leaves.empty()) continue;
        // Keep one leaf when only leaves meet here (an isolated star): the longest.
        if (int(short_leaves.size()) == gr.degree(j)) {
          std::sort(short_leaves.begin(), short_leaves.end(),
                    [&](int x, int y) { return gr.edges[std::size_t(x)].length < gr.edges[std::size_t(y)].length; });
          short_leaves.pop_back();
        }
        for (int e : short_leaves) {
          gr.edges[std::size_t(e)].alive = false;
          gr.nodes[std::size_t(gr.other(e, j))].alive = false;
          ++pruned;
        }
        changed = true;
        if (gr.degree(j) == 2) merge_through(gr, j);
      }
    }
    return pruned;
  }

  // Thinning joins two bifurcations that lie closer than about a radius apart into one junction,
  // which then has three children, and the deeper pair would count a generation too few. Such a
  // pair leaves the junction together, down the short branch between the two: a little way out
  // (1.5 junction radii) its two centrelines are still much closer to each other than to the
  // third child's. That pair moves to a new node where they part, joined to the junction by a
  // short edge. A true trifurcation's three children part at once and stay. Returns the splits.
  // Long because each junction's test and its rewiring of the graph share the children's sample
  // points; the two halves are marked below.
  int split_merged_junctions(Graph& gr, int root) {
    std::vector<int> via(gr.nodes.size(), -2);
    via[std::size_t(root)] = -1;
    std::deque<int> queue{root};
    std::vector<int> order;
    while (!queue.empty()) {
      const int n = queue.front();
      queue.pop_front();
      order.push_back(n);
      for (int e : gr.live_edges(n)) {
        const int o = gr.other(e, n);
        if (o != n && via[std::size_t(o)] == -2) via[std::size_t(o)] = e, queue.push_back(o);
      }
    }
    int splits = 0;
    for (int n : order) {
      for (int guard = 0; guard < 8; ++guard) {
        std::vector<int> kids;
        for (int e : gr.live_edges(n))
          if (e != via[std::size_t(n)] && gr.edges[std::size_t(e)].a != gr.edges[std::size_t(e)].b) kids.push_back(e);
        if (kids.size() < 3) break;
        const double out = std::max(1.5 * node_radius(gr, n), 2.0 * g_.spacing.maxCoeff());
        // Each child's point `out` along it from the junction (its voxel index), when it is that long.
        struct Probe {
          int edge;
          std::size_t voxel;
          Vec3 p;
        };
        std::vector<Probe> probes;
        for (int e : kids) {
          GEdge& ed = gr.edges[std::size_t(e)];
          if (ed.a != n) std::swap(ed.a, ed.b), std::reverse(ed.voxels.begin(), ed.voxels.end());
          Vec3 prev = gr.nodes[std::size_t(n)].pos;
          double along = 0;
          for (std::size_t i = 0; i < ed.voxels.size(); ++i) {
            const Vec3 w = world(ed.voxels[i]);
            along += (w - prev).norm();
            prev = w;
            if (along >= out) {
              if (i + 1 < ed.voxels.size()) probes.push_back({e, i, w});
              break;
            }
          }
        }
        if (probes.size() < 3) break;
        std::size_t pa = 0, pb = 1;
        double best = 1e30;
        for (std::size_t i = 0; i < probes.size(); ++i)
          for (std::size_t j = i + 1; j < probes.size(); ++j)
            if (const double d = (probes[i].p - probes[j].p).norm(); d < best) best = d, pa = i, pb = j;
        double others = 1e30;
        for (std::size_t c = 0; c < probes.size(); ++c)
          if (c != pa && c != pb)
            others = std::min({others, (probes[c].p - probes[pa].p).norm(), (probes[c].p - probes[pb].p).norm()});
        if (best >= 0.5 * others) break;
        // The pair's new node, where they part; the short edge to it runs along the first child.
        const Probe a = probes[pa], b = probes[pb];
        gr.nodes.push_back({0.5 * (a.p + b.p), {}, true});
        const int m = int(gr.nodes.size()) - 1;
        GEdge link;
        link.a = n, link.b = m;
        link.voxels.assign(gr.edges[std::size_t(a.edge)].voxels.begin(),
                           gr.edges[std::size_t(a.edge)].voxels.begin() + std::ptrdiff_t(a.voxel));
        gr.edges.push_back(link);
        const int le = int(gr.edges.size()) - 1;
        auto& ne = gr.nodes[std::size_t(n)].edges;
        for (const Probe& q : {a, b}) {
          GEdge& ed = gr.edges[std::size_t(q.edge)];
          ed.voxels.erase(ed.voxels.begin(), ed.voxels.begin() + std::ptrdiff_t(q.voxel + 1));
          ed.a = m;
          ne.erase(std::remove(ne.begin(), ne.end(), q.edge), ne.end());
          gr.nodes[std::size_t(m)].edges.push_back(q.edge);
          measure(gr, q.edge);
        }
        ne.push_back(le);
        gr.nodes[std::size_t(m)].edges.push_back(le);
        measure(gr, le);
        ++splits;
      }
    }
    return splits;
  }

  Vec3 world(std::size_t idx) const {
    const Index3 p = g_.unlinear(idx);
    return g_.to_world(p[0], p[1], p[2]);
  }

  const Mask& skel_;
  const Settings& s_;
  const Grid& g_;
  Box box_;
  FloatVolume depth_;
};

// The largest connected component of the skeleton's graph (by centreline length, then nodes);
// the others are dropped and reported.
void keep_largest_component(Graph& gr, json& report) {
  std::vector<int> comp(gr.nodes.size(), -1);
  int ncomp = 0;
  for (int n = 0; n < int(gr.nodes.size()); ++n) {
    if (!gr.nodes[std::size_t(n)].alive || comp[std::size_t(n)] >= 0) continue;
    std::vector<int> stack{n};
    comp[std::size_t(n)] = ncomp;
    while (!stack.empty()) {
      const int c = stack.back();
      stack.pop_back();
      for (int e : gr.live_edges(c)) {
        const int o = gr.other(e, c);
        if (comp[std::size_t(o)] < 0) comp[std::size_t(o)] = ncomp, stack.push_back(o);
      }
    }
    ++ncomp;
  }
  std::vector<double> comp_len(std::size_t(ncomp), 0);
  std::vector<int> comp_nodes(std::size_t(ncomp), 0);
  for (const auto& e : gr.edges)
    if (e.alive) comp_len[std::size_t(comp[std::size_t(e.a)])] += e.length;
  for (int n = 0; n < int(gr.nodes.size()); ++n)
    if (gr.nodes[std::size_t(n)].alive) comp_nodes[std::size_t(comp[std::size_t(n)])]++;
  int best = 0;
  for (int c = 1; c < ncomp; ++c)
    if (comp_len[std::size_t(c)] > comp_len[std::size_t(best)] ||
        (comp_len[std::size_t(c)] == comp_len[std::size_t(best)] &&
         comp_nodes[std::size_t(c)] > comp_nodes[std::size_t(best)]))
      best = c;
  double dropped = 0;
  for (int c = 0; c < ncomp; ++c)
    if (c != best) dropped += comp_len[std::size_t(c)];
  for (int n = 0; n < int(gr.nodes.size()); ++n)
    if (comp[std::size_t(n)] != best) gr.nodes[std::size_t(n)].alive = false;
  for (auto& e : gr.edges)
    if (e.alive && comp[std::size_t(e.a)] != best) e.alive = false;
  report["components"] = ncomp;
  report["other_components_length_mm"] = dropped;
  if (ncomp > 1)
    report["warning"] = std::to_string(ncomp - 1) + " component(s) apart from the largest were left out (" +
                        std::to_string(int(dropped)) + " mm of centreline)";
}

// Cycles: keep the widest edges (a maximum spanning tree by mean radius); each edge left out
// closed a cycle and was its weakest. Returns the spurs pruned after the cut.
int break_cycles(Builder& b, Graph& gr, json& report) {
  json cycles = json::array();
  int pruned = 0;
  std::vector<int> order;
  for (int e = 0; e < int(gr.edges.size()); ++e)
    if (gr.edges[std::size_t(e)].alive) order.push_back(e);
  std::stable_sort(order.begin(), order.end(),
                   [&](int x, int y) { return gr.edges[std::size_t(x)].radius > gr.edges[std::size_t(y)].radius; });
  std::vector<int> parent(gr.nodes.size());
  std::iota(parent.begin(), parent.end(), 0);
  auto find = [&](int x) {
    while (parent[std::size_t(x)] != x) x = parent[std::size_t(x)] = parent[std::size_t(parent[std::size_t(x)])];
    return x;
  };
  for (int e : order) {
    const int ra = find(gr.edges[std::size_t(e)].a), rb = find(gr.edges[std::size_t(e)].b);
    if (ra != rb) {
      parent[std::size_t(ra)] = rb;
      continue;
    }
    GEdge& ed = gr.edges[std::size_t(e)];
    const auto line = b.centreline(gr, ed);
    cycles.push_back(
        {{"at", lungplan::to_json(line[line.size() / 2])}, {"length_mm", ed.length}, {"radius_mm", ed.radius}});
    ed.alive = false;
  }
  if (!cycles.empty()) {
    b.merge_all(gr);
    pruned += b.prune_spurs(gr);
  }
  report["cycles_broken"] = cycles;
  return pruned;
}

// The root: the end point nearest skeleton.root when given (in its frame), else the top-most end
// point. `given` is set to the given point in LPS.
int find_root(const Graph& gr, const Settings& s, std::optional<Vec3>& given) {
  int root = -1;
  if (s.root) {
    given = Vec3((*s.root)[0], (*s.root)[1], (*s.root)[2]);
    *given = to_lps(*given, s.root_frame);
  }
  for (int n = 0; n < int(gr.nodes.size()); ++n) {
    if (!gr.nodes[std::size_t(n)].alive || gr.degree(n) != 1) continue;
    if (root < 0) {
      root = n;
      continue;
    }
    const Vec3& p = gr.nodes[std::size_t(n)].pos;
    const Vec3& q = gr.nodes[std::size_t(root)].pos;
    if (given ? (p - *given).norm() < (q - *given).norm() : p.z() > q.z()) root = n;
  }
  if (root < 0) throw_input("the airway skeleton has no end point to root the tree at (no tube-like part)");
  return root;
}

// Where the trachea is cut by the volume's edge, its flat end thins to a fan of spokes and the
// top-most end is a spoke's tip: move the root to the fan's centre while the root's edge and its
// sibling leaves there are short next to the trachea's radius. Returns the edges pruned.
int recentre_root_on_cut_trachea(const Builder& b, Graph& gr, int& root) {
  int pruned = 0;
  for (int guard = 0; guard < 8; ++guard) {
    const auto es = gr.live_edges(root);
    if (es.size() != 1) break;
    const int j = gr.other(es[0], root);
    const double limit = 2.5 * b.node_radius(gr, j);
    if (gr.edges[std::size_t(es[0])].length >= limit) break;
    std::vector<int> leaves;
    int trunks = 0;
    for (int e : gr.live_edges(j)) {
      if (e == es[0]) continue;
      const int o = gr.other(e, j);
      if (gr.degree(o) == 1 && gr.edges[std::size_t(e)].length < limit)
        leaves.push_back(e);
      else
        ++trunks;
    }
    if (trunks != 1) break;
    gr.edges[std::size_t(es[0])].alive = false;
    gr.nodes[std::size_t(root)].alive = false;
    for (int e : leaves) {
      gr.edges[std::size_t(e)].alive = false;
      gr.nodes[std::size_t(gr.other(e, j))].alive = false;
    }
    pruned += int(leaves.size()) + 1;
    root = j;
  }
  return pruned;
}

// A root whose edge is much narrower than the edges it meets is no trachea: a stub (an air pocket
// or a spur above the trachea's top; seen on a held-out lung, 4 mm long and 0.84 mm wide above a
// trachea of 5 mm) that made the scope fit nowhere. Drop it and root again at the top-most end,
// at most a few times; `report` says what was dropped. Returns the edges dropped.
int drop_narrow_root_stubs(Builder& b, Graph& gr, const Settings& s, int& root, json& report) {
  int dropped = 0;
  json stubs = json::array();
  for (int guard = 0; guard < kMaxRootStubs; ++guard) {
    const auto es = gr.live_edges(root);
    if (es.size() != 1) break;
    const GEdge& e = gr.edges[std::size_t(es[0])];
    const int j = gr.other(es[0], root);
    double widest = 0;
    for (int f : gr.live_edges(j))
      if (f != es[0]) widest = std::max(widest, gr.edges[std::size_t(f)].radius);
    const double stub = b.widest(gr, e);
    if (!(stub < kRootStubShare * widest)) break;
    stubs.push_back({{"position", lungplan::to_json(gr.nodes[std::size_t(root)].pos)},
                     {"radius_mm", stub},
                     {"length_mm", e.length},
                     {"below_it_mm", widest}});
    gr.edges[std::size_t(es[0])].alive = false;
    gr.nodes[std::size_t(root)].alive = false;
    ++dropped;
    b.merge_all(gr);
    std::optional<Vec3> given;
    root = find_root(gr, s, given);
    dropped += recentre_root_on_cut_trachea(b, gr, root);
  }
  if (!stubs.empty()) report["root_stubs_dropped"] = stubs;
  return dropped;
}

// The tree: edges directed away from the root, breadth first, with generations and each branch's
// radius away from its junctions.
Tree direct_edges(const Builder& b, const Graph& gr, int root) {
  Tree t;
  std::map<int, int> node_id;
  auto tree_node = [&](int n) {
    if (!node_id.count(n)) {
      node_id[n] = int(t.nodes.size());
      t.nodes.push_back({int(t.nodes.size()), gr.nodes[std::size_t(n)].pos});
    }
    return node_id[n];
  };
  t.root = tree_node(root);
  std::deque<std::pair<int, int>> queue{{root, -1}};  // node, edge that reached it
  std::set<int> used;
  while (!queue.empty()) {
    const auto [n, via] = queue.front();
    queue.pop_front();
    for (int e : gr.live_edges(n)) {
      if (used.count(e)) continue;
      used.insert(e);
      GEdge ed = gr.edges[std::size_t(e)];
      if (ed.a != n) std::swap(ed.a, ed.b), std::reverse(ed.voxels.begin(), ed.voxels.end());
      TreeEdge te;
      te.id = int(t.edges.size());
      te.parent = via;
      te.start = tree_node(ed.a);
      te.end = tree_node(ed.b);
      te.generation = via < 0 ? 0 : t.edges[std::size_t(via)].generation + 1;
      te.kind = "airway";
      te.centreline = b.centreline(gr, ed);
      te.radius_profile.push_back(b.node_radius(gr, ed.a));
      for (auto v : ed.voxels) te.radius_profile.push_back(b.radius_at(v));
      te.radius_profile.push_back(b.node_radius(gr, ed.b));
      // The branch's radius away from its junctions, where the distance map swells.
      std::vector<double> mid(te.radius_profile.begin() + std::ptrdiff_t(te.radius_profile.size() / 5),
                              te.radius_profile.end() - std::ptrdiff_t(te.radius_profile.size() / 5));
      if (mid.empty()) mid = te.radius_profile;
      te.radius_mm = upper_median(mid);
      t.edges.push_back(te);
      queue.push_back({ed.b, te.id});
    }
  }
  return t;
}

// A spoke of the trachea's cut end may have been merged into the root edge: start the root edge
// where its radius first reaches most of its median.
void trim_root_edge(Tree& t, json& report) {
  for (auto& e : t.edges) {
    if (e.parent >= 0 || e.radius_profile.size() < 4) continue;
    std::size_t cut = 0;
    while (cut + 2 < e.radius_profile.size() && e.radius_profile[cut] < 0.7 * e.radius_mm) ++cut;
    if (cut == 0) continue;
    e.centreline.erase(e.centreline.begin(), e.centreline.begin() + std::ptrdiff_t(cut));
    e.radius_profile.erase(e.radius_profile.begin(), e.radius_profile.begin() + std::ptrdiff_t(cut));
    t.nodes[std::size_t(e.start)].position = e.centreline.front();
    report["root"]["trimmed_to"] = lungplan::to_json(e.centreline.front());
  }
}

// A tube is longer than it is wide; a blob's skeleton is a stub inside it.
void require_tube_like(const Tree& t) {
  double length = 0, widest = 0;
  for (const auto& e : t.edges) {
    length += e.length_mm();
    for (double r : e.radius_profile) widest = std::max(widest, r);
  }
  if (length < 2.0 * widest)
    throw_input("the airway mask has no tube-like part: its skeleton is " + std::to_string(length) +
                " mm long inside a part " + std::to_string(2 * widest) + " mm wide");
}

}  // namespace

// The self-check of the tree's root: its edge, the trachea, is not much narrower than the edges
// below it (a refusal naming both, exit 3, when it is: the scope would fit nowhere).
void check_root(const Tree& t, json& report) {
  const TreeEdge& top = t.edges.front();
  double widest_child = 0, root_widest = top.radius_mm;
  for (double r : top.radius_profile) root_widest = std::max(root_widest, r);
  for (const auto& e : t.edges)
    if (e.parent == top.id) widest_child = std::max(widest_child, e.radius_mm);
  const bool ok = !(root_widest < kRootStubShare * widest_child);
  report["self_checks"] = {{"root_radius_mm", root_widest}, {"widest_child_radius_mm", widest_child}, {"ok", ok}};
  if (!ok)
    throw_input("the airway tree's root is not the trachea: its edge from " +
                lungplan::to_json(top.centreline.front()).dump() + " is at most " + message_number(root_widest) +
                " mm in radius, under " + message_number(kRootStubShare) + " of the " + message_number(widest_child) +
                " mm of the branch below it; give skeleton.root (a point in the trachea) or mend the airway mask");
}

// Section III-B's tree from the skeleton: parse the voxels into a graph, keep the largest
// component, break cycles, prune spurs, root it in the trachea and direct it.
Tree build_tree(const Mask& skeleton, const Mask& airways, const Settings& s, json& report) {
  Builder b(skeleton, airways, s);
  Graph gr = b.parse(report);
  // Self loops carry no branch.
  for (auto& e : gr.edges)
    if (e.alive && e.a == e.b) e.alive = false;
  b.merge_all(gr);
  keep_largest_component(gr, report);
  int pruned = b.prune_spurs(gr);
  pruned += break_cycles(b, gr, report);
  std::optional<Vec3> given;
  int root = find_root(gr, s, given);
  if (!given) pruned += recentre_root_on_cut_trachea(b, gr, root);
  if (!given) pruned += drop_narrow_root_stubs(b, gr, s, root, report);
  report["spurs_pruned"] = pruned;
  report["junctions_split"] = s.split_junctions ? b.split_merged_junctions(gr, root) : 0;
  report["root"] = {{"position", lungplan::to_json(gr.nodes[std::size_t(root)].pos)},
                    {"chosen_as", given ? "the end point nearest skeleton.root" : "the top-most end point"}};
  Tree t = direct_edges(b, gr, root);
  if (t.edges.empty()) throw_input("the airway skeleton has no branch (the mask has no tube-like part)");
  trim_root_edge(t, report);
  check_root(t, report);
  require_tube_like(t);
  int max_gen = 0;
  for (const auto& e : t.edges) max_gen = std::max(max_gen, e.generation);
  report["branches"] = t.edges.size();
  report["generations"] = max_gen + 1;
  report.update(anatomical_generations(t));
  report.update(name_bronchi(t));
  t.extra["stats"] = report;
  return t;
}

std::vector<std::size_t> parents_first(const Tree& t, const std::vector<std::vector<int>>& kids) {
  std::vector<std::size_t> order;
  for (std::size_t i = 0; i < t.edges.size(); ++i)
    if (t.edges[i].parent < 0) order.push_back(i);
  for (std::size_t k = 0; k < order.size(); ++k)
    for (int c : kids[order[k]]) order.push_back(std::size_t(c));
  return order;
}

json anatomical_generations(const Tree& t, std::vector<int>* generations, double min_branch_mm) {
  const auto kids = t.children();
  const std::size_t n = t.edges.size();
  const std::vector<std::size_t> order = parents_first(t, kids);
  std::vector<double> below(n, 0);  // subtree lengths
  for (std::size_t k = order.size(); k-- > 0;) {
    const std::size_t i = order[k];
    below[i] += t.edges[i].length_mm();
    if (const int p = t.edges[i].parent; p >= 0) below[std::size_t(p)] += below[i];
  }
  const auto real = [&](int e) {
    const int p = t.edges[std::size_t(e)].parent;
    return p < 0 || below[std::size_t(e)] >= std::max(min_branch_mm, 2 * t.edges[std::size_t(p)].radius_mm);
  };
  std::vector<int> gen(n, -1);
  std::vector<int> count;
  int spurs = 0;
  for (const std::size_t i : order) {
    const int p = t.edges[i].parent;
    if (p >= 0 && gen[std::size_t(p)] < 0) continue;  // below a spur: part of it
    if (!real(int(i))) {
      ++spurs;
      continue;
    }
    int divides = 0;
    if (p >= 0)
      for (int c : kids[std::size_t(p)]) divides += int(real(c));
    gen[i] = p < 0 ? 0 : gen[std::size_t(p)] + (divides >= 2 ? 1 : 0);
    // A branch is counted once, where it begins: a continuation after a spur is the same branch.
    if (p < 0 || divides >= 2) {
      if (count.size() <= std::size_t(gen[i])) count.resize(std::size_t(gen[i]) + 1, 0);
      ++count[std::size_t(gen[i])];
    }
  }
  if (generations) *generations = gen;
  return {{"anatomical_generations", count.size()},
          {"branches_per_anatomical_generation", count},
          {"side_spurs", spurs},
          {"min_branch_mm", min_branch_mm}};
}

SkeletonResult skeletonize(const Mask& airways, const Settings& settings) {
  SkeletonResult out;
  ThinningStats st;
  out.skeleton = thin(airways, settings.thinning, &st);
  // Lee et al.'s thinning, as ITK, Fiji and scikit-image run it, erases parts an even number of
  // voxels wide whole: a mask of only such parts thins to nothing, which is not an empty mask.
  if (std::none_of(out.skeleton.data.begin(), out.skeleton.data.end(), [](std::uint8_t v) { return v != 0; })) {
    const std::size_t voxels = count_nonzero(airways);
    if (voxels > 0) {
      const std::size_t parts = connected_components(airways, Connectivity::full26).count();
      throw_input("the thinning (skeleton.thinning: " + json(settings.thinning).get<std::string>() +
                  ") left nothing of the airway mask's " + std::to_string(voxels) + " voxels in " +
                  std::to_string(parts) + " part(s)" +
                  (settings.thinning == ThinningMode::lee
                       ? ": Lee et al.'s thinning erases whole every part an even number of voxels wide, as "
                         "scikit-image's does; skeleton.thinning: default keeps them"
                       : ""));
    }
  }
  out.tree = build_tree(out.skeleton, airways, settings, out.report);
  out.report["thinning"] = {{"mode", settings.thinning}, {"sweeps", st.sweeps}, {"removed", st.removed}};
  return out;
}

}  // namespace lungplan::skeleton
