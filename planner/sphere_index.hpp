#pragma once
// The spheres of B for radius queries, shared by every search thread of a planner call: built
// once in setup(), then only read. A query takes its point as an argument and keeps nothing, so
// any number of threads may query one index at once (nanoflann's kd-tree, read-only in queries;
// OMPL's GNAT, which this replaced, writes to itself on every query).
#include <memory>
#include <vector>

#include "core/grid.hpp"
#include "skeleton/reach.hpp"

namespace lungplan::planner {

class SphereIndex {
 public:
  explicit SphereIndex(const skeleton::Reach& reach);
  ~SphereIndex();
  SphereIndex(const SphereIndex&) = delete;
  SphereIndex& operator=(const SphereIndex&) = delete;

  // The spheres whose centre lies within r of p (indices into reach.spheres), in no set order.
  // Thread-safe: `out` is the caller's.
  void near(const Vec3& p, double r, std::vector<int>& out) const;
  double max_radius() const { return max_radius_; }

 private:
  struct Tree;
  std::unique_ptr<Tree> tree_;
  double max_radius_ = 0;
};

}  // namespace lungplan::planner
