// Lobar and segmental bronchi by topology and direction; see bronchi.hpp.
#include "skeleton/bronchi.hpp"

#include <algorithm>
#include <array>
#include <map>
#include <string>
#include <vector>

#include "skeleton/tree_builder.hpp"

namespace lungplan::skeleton {
namespace {

// A junction's children that carry less than this share of what divides there are passed over.
constexpr double kMinShare = 0.1;
// The middle lobe's bronchus runs forward: its subtree's direction from its start has a y (LPS,
// posterior) component below this.
constexpr double kForward = -0.25;
// The right upper lobe's bronchus runs upward: its subtree's direction has a z above this.
constexpr double kUpward = 0.3;
// Divisions below the lobar bronchus searched for its segments.
constexpr int kSegmentDepth = 3;
// Junctions passed in a row where a branch's side branches carry less than their share.
constexpr int kMaxPassed = 12;

struct Lobe {
  const char* name;
  int segments;
};
constexpr std::array<Lobe, 5> kLobes{{{"RUL", 3}, {"RML", 2}, {"RLL", 5}, {"LUL", 4}, {"LLL", 4}}};

using Group = std::vector<int>;

class Namer {
 public:
  Namer(Tree& t, double min_branch_mm) : t_(t), kids_(t.children()) {
    anatomical_generations(t_, &gen_, min_branch_mm);
    const std::size_t n = t_.edges.size();
    below_.assign(n, 0);
    sum_.assign(n, Vec3::Zero());
    points_.assign(n, 0);
    const std::vector<std::size_t> order = parents_first(t_, kids_);
    for (std::size_t k = order.size(); k-- > 0;) {
      const std::size_t i = order[k];
      const auto& e = t_.edges[i];
      below_[i] += e.length_mm();
      for (const Vec3& p : e.centreline) sum_[i] += p;
      points_[i] += double(e.centreline.size());
      if (e.parent >= 0) {
        below_[std::size_t(e.parent)] += below_[i];
        sum_[std::size_t(e.parent)] += sum_[i];
        points_[std::size_t(e.parent)] += points_[i];
      }
    }
  }

  void run();
  json result(double min_segment_mm) const;

 private:
  bool real(int e) const { return gen_[std::size_t(e)] >= 0; }
  double below(int e) const { return below_[std::size_t(e)]; }
  double below(const Group& g) const {
    double s = 0;
    for (int e : g) s += below(e);
    return s;
  }
  Vec3 start(int e) const { return t_.edges[std::size_t(e)].centreline.front(); }
  Vec3 centroid(int e) const { return sum_[std::size_t(e)] / std::max(1.0, points_[std::size_t(e)]); }
  Vec3 centroid(const Group& g) const {
    Vec3 s = Vec3::Zero();
    double n = 0;
    for (int e : g) s += sum_[std::size_t(e)], n += points_[std::size_t(e)];
    return s / std::max(1.0, n);
  }
  Vec3 direction(int e) const {
    const Vec3 d = centroid(e) - start(e);
    return d.norm() > 0 ? Vec3(d.normalized()) : Vec3::Zero();
  }
  // The branch from e on through junctions that leave it one real child: its last edge.
  int branch_end(int e) const {
    for (;;) {
      int next = -1, count = 0;
      for (int c : kids_[std::size_t(e)])
        if (real(c)) next = c, ++count;
      if (count != 1) return e;
      e = next;
    }
  }
  // Where the branch from e divides: its real children that carry their share.
  Group division(int e, double min_share = kMinShare) const {
    const int end = branch_end(e);
    Group all;
    for (int c : kids_[std::size_t(end)])
      if (real(c)) all.push_back(c);
    const double total = below(all);
    Group out;
    for (int c : all)
      if (below(c) >= min_share * total) out.push_back(c);
    return out;
  }
  // A group of one branch opens into its division, passing junctions where all but one child
  // carry less than their share; a group of several is a division already.
  Group open(Group g) const {
    for (int k = 0; k < kMaxPassed && g.size() == 1; ++k) g = division(g.front());
    return g;
  }

  // The children of e's branch carrying at least min_mm of airway. A branch with one such child
  // is passed through (its stumps are side spurs, not a division), so the result is empty or
  // holds two or more branches.
  Group segment_division(int e, double min_mm) const {
    for (;;) {
      Group kids;
      for (int c : division(e, 0.0))
        if (below(c) >= min_mm) kids.push_back(c);
      if (kids.size() != 1) return kids;
      e = kids.front();
    }
  }

  void name(const char* lobe, const Group& g);
  void split_right(const Group& right);
  void split_left(const Group& left);
  void find_middle(const Group& intermedius);
  json segments(const char* lobe, int expected, double min_segment_mm) const;
  void label(int e, const std::string& lobe);

  Tree& t_;
  std::vector<std::vector<int>> kids_;
  std::vector<int> gen_;
  std::vector<double> below_, points_;
  std::vector<Vec3> sum_;
  std::map<std::string, Group> lobes_;
  std::string reason_;
};

void Namer::label(int e, const std::string& lobe) {
  std::vector<int> stack{e};
  while (!stack.empty()) {
    const int i = stack.back();
    stack.pop_back();
    t_.edges[std::size_t(i)].lobe = lobe;
    for (int c : kids_[std::size_t(i)]) stack.push_back(c);
  }
}

void Namer::name(const char* lobe, const Group& g) {
  if (g.empty()) return;
  lobes_[lobe] = g;
  for (int e : g) label(e, lobe);
}

// The upper lobe's bronchus is the largest branch off the right main bronchus that runs upward,
// looked for down to where a branch runs forward (the middle lobe's); the CT may show only its
// stump. The bronchus intermedius is what carries on where it leaves.
void Namer::split_right(const Group& right) {
  Group d = right, at_upper;
  int upper = -1;
  for (int k = 0; k < kMaxPassed; ++k) {
    if (d.size() == 1) d = division(d.front(), 0.0);  // every real child, stumps too
    if (d.size() < 2) break;
    const int largest = *std::max_element(d.begin(), d.end(), [&](int a, int b) { return below(a) < below(b); });
    bool forward = false;
    for (int e : d) {
      if (e == largest) continue;
      if (direction(e).z() > kUpward) {
        if (upper < 0 || below(e) > below(upper)) upper = e, at_upper = d;
      } else if (direction(e).y() < kForward && below(e) >= kMinShare * below(d)) {
        forward = true;
      }
    }
    if (forward) break;
    d = {largest};
  }
  if (upper < 0) {
    reason_ = "no branch of the right main bronchus runs upward to an upper lobe";
    return;
  }
  name("RUL", {upper});
  Group intermedius;
  const double total = below(at_upper) - below(upper);
  for (int e : at_upper)
    if (e != upper && below(e) >= kMinShare * total) intermedius.push_back(e);
  find_middle(intermedius);
}

void Namer::find_middle(const Group& intermedius) {
  Group lower, s = intermedius;
  int middle = -1;
  for (int depth = 0; depth <= kSegmentDepth && middle < 0; ++depth) {
    const Group d = open(s);
    if (d.size() < 2) break;
    const int front =
        *std::min_element(d.begin(), d.end(), [&](int a, int b) { return direction(a).y() < direction(b).y(); });
    double largest = 0;
    for (int e : d) largest = std::max(largest, below(e));
    if (direction(front).y() < kForward && below(front) < largest) middle = front;
    for (int e : d)
      if (e != front) lower.push_back(e);
    s = {front};
  }
  if (middle < 0) {
    reason_ = "no branch of the bronchus intermedius runs forward to a middle lobe";
    lower.insert(lower.end(), s.begin(), s.end());
  } else {
    name("RML", {middle});
  }
  name("RLL", lower);
}

void Namer::split_left(const Group& left) {
  const Group l = open(left);
  if (l.size() < 2) {
    reason_ = "the left main bronchus does not divide";
    return;
  }
  const int upper =
      *std::max_element(l.begin(), l.end(), [&](int a, int b) { return centroid(a).z() < centroid(b).z(); });
  Group lower;
  for (int e : l)
    if (e != upper) lower.push_back(e);
  name("LUL", {upper});
  name("LLL", lower);
}

// Opens the lobe's largest branch until it has `expected` segments or none opens further; a
// branch opens into the first division below it with two children of min_segment_mm or more.
json Namer::segments(const char* lobe, int expected, double min_segment_mm) const {
  const auto it = lobes_.find(lobe);
  if (it == lobes_.end()) return {{"found", 0}, {"expected", expected}, {"edges", json::array()}};
  std::vector<std::pair<int, int>> set;  // (edge, divisions below the lobar bronchus)
  for (int e : it->second) set.emplace_back(e, it->second.size() > 1 ? 1 : 0);
  while (int(set.size()) < expected) {
    int best = -1;
    Group best_kids;
    for (int k = 0; k < int(set.size()); ++k) {
      if (set[std::size_t(k)].second >= kSegmentDepth) continue;
      const Group kids = segment_division(set[std::size_t(k)].first, min_segment_mm);
      if (kids.size() >= 2 && (best < 0 || below(set[std::size_t(k)].first) > below(set[std::size_t(best)].first)))
        best = k, best_kids = kids;
    }
    if (best < 0) break;
    const int depth = set[std::size_t(best)].second + 1;
    set.erase(set.begin() + best);
    for (int c : best_kids) set.emplace_back(c, depth);
  }
  json edges = json::array();
  for (const auto& [e, d] : set) edges.push_back(t_.edges[std::size_t(e)].id);
  // A lobe that is one branch with no division has no segments found.
  const int found = set.size() >= 2 ? std::min(int(set.size()), expected) : 0;
  return {{"found", found}, {"expected", expected}, {"edges", edges}};
}

void Namer::run() {
  for (auto& e : t_.edges) e.lobe.clear();
  Group roots;
  for (std::size_t i = 0; i < t_.edges.size(); ++i)
    if (t_.edges[i].parent < 0) roots.push_back(int(i));
  if (roots.empty()) {
    reason_ = "the tree has no edge";
    return;
  }
  const int trachea = *std::max_element(roots.begin(), roots.end(), [&](int a, int b) { return below(a) < below(b); });
  const Group main = open({trachea});
  if (main.empty()) {
    reason_ = "the trachea does not divide";
    return;
  }
  const Vec3 carina = start(main.front());
  Group left, right;
  for (int e : main) (centroid(e).x() > carina.x() ? left : right).push_back(e);
  if (left.empty() || right.empty())
    reason_ = "the trachea does not divide into a left and a right main bronchus";
  else
    split_right(right), split_left(left);
}

json Namer::result(double min_segment_mm) const {
  json lobar = json::object(), segmental = json::object(), missing = json::array();
  int found = 0, segments_found = 0;
  for (const auto& lobe : kLobes) {
    const auto it = lobes_.find(lobe.name);
    if (it == lobes_.end()) {
      missing.push_back(lobe.name);
    } else {
      ++found;
      const int e = it->second.front();
      lobar[lobe.name] = {{"edge", t_.edges[std::size_t(e)].id},
                          {"branches", it->second.size()},
                          {"start", lungplan::to_json(start(e))},
                          {"radius_mm", t_.edges[std::size_t(e)].radius_mm},
                          {"subtree_mm", below(it->second)},
                          {"direction", lungplan::to_json(Vec3((centroid(it->second) - start(e)).normalized()))}};
    }
    segmental[lobe.name] = segments(lobe.name, lobe.segments, min_segment_mm);
    segments_found += segmental[lobe.name]["found"].get<int>();
  }
  json bronchi = {{"lobar", lobar}, {"segmental", segmental}, {"missing", missing}, {"min_segment_mm", min_segment_mm}};
  if (!reason_.empty()) bronchi["reason"] = reason_;
  return {{"lobar_bronchi_found", found}, {"segmental_bronchi_found", segments_found}, {"bronchi", bronchi}};
}

}  // namespace

json name_bronchi(Tree& tree, double min_branch_mm, double min_segment_mm) {
  Namer n(tree, min_branch_mm);
  n.run();
  return n.result(min_segment_mm);
}

}  // namespace lungplan::skeleton
