#include "planner/sphere_index.hpp"

#include <cmath>
#include <cstdint>

#include <nanoflann.hpp>

namespace lungplan::planner {

namespace sphere_index_detail {  // named, not anonymous: SphereIndex::Tree holds these

// nanoflann's view of the sphere centres.
struct Centres {
  const std::vector<skeleton::Sphere>& spheres;
  std::size_t kdtree_get_point_count() const { return spheres.size(); }
  double kdtree_get_pt(std::size_t i, std::size_t d) const { return spheres[i].centre[int(d)]; }
  template <class Box>
  bool kdtree_get_bbox(Box&) const {
    return false;
  }
};

using KdTree =
    nanoflann::KDTreeSingleIndexAdaptor<nanoflann::L2_Simple_Adaptor<double, Centres>, Centres, 3, std::uint32_t>;

// nanoflann's result set, writing the indices found straight into the caller's vector. The
// radius is squared (the L2 adaptor's distances are); nanoflann offers only points strictly
// nearer than worstDist(), which is a hair above it, so that a centre at exactly r is found.
struct Into {
  double radius2;
  std::vector<int>& out;
  std::size_t size() const { return out.size(); }
  bool full() const { return true; }
  bool addPoint(double d2, std::uint32_t i) {
    if (d2 <= radius2) out.push_back(int(i));
    return true;
  }
  double worstDist() const { return std::nextafter(radius2, INFINITY); }
};

}  // namespace sphere_index_detail

using sphere_index_detail::Centres;
using sphere_index_detail::Into;
using sphere_index_detail::KdTree;

struct SphereIndex::Tree {
  explicit Tree(const std::vector<skeleton::Sphere>& s) : centres{s}, index(3, centres, {10}) {}
  Centres centres;
  KdTree index;
};

SphereIndex::SphereIndex(const skeleton::Reach& reach) : tree_(std::make_unique<Tree>(reach.spheres)) {
  for (const auto& s : reach.spheres) max_radius_ = std::max(max_radius_, s.radius);
}

SphereIndex::~SphereIndex() = default;

void SphereIndex::near(const Vec3& p, double r, std::vector<int>& out) const {
  out.clear();
  if (tree_->centres.spheres.empty() || !(r >= 0)) return;
  const double query[3] = {p.x(), p.y(), p.z()};
  Into found{r * r, out};
  tree_->index.findNeighbors(found, query, nanoflann::SearchParams());
}

}  // namespace lungplan::planner
