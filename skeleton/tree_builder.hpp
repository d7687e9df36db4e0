#pragma once
// From a skeleton to a directed airway tree T(n, e): voxel-by-voxel parsing into a graph
// (junction voxel clusters become one node), spurs pruned by a length tied to the local radius,
// cycles broken at their weakest edge, a root at the trachea end, edges directed away from it
// with generation numbers, centrelines in LPS mm and radius profiles from an exact distance
// transform of the mask.
#include <optional>

#include "core/json.hpp"
#include "core/tree.hpp"
#include "core/volume.hpp"
#include "skeleton/settings.hpp"

namespace lungplan::skeleton {

// The version of the skeleton stage's algorithm, recorded in its manifest and part of its fingerprint:
// bump it in the commit that changes what the stage writes for the same input and settings, so
// that workspaces made before it go stale (tests/golden/check.py fails when the stage's golden
// digests change while it and every stage before it kept their versions).
inline constexpr int kSkeletonAlgorithmVersion = 2;

// Throws an input error when the skeleton holds no branch at all. `report` receives the counts
// (components, spurs pruned, cycles broken with where they were, the root's choice).
Tree build_tree(const Mask& skeleton, const Mask& airways, const Settings& settings, json& report);

// Edge indices with every parent before its children (breadth first from the root edges),
// whatever the stored order; `kids` is tree.children().
std::vector<std::size_t> parents_first(const Tree& tree, const std::vector<std::vector<int>>& kids);

// Anatomical generations, a measure of the tree's depth that the edges' generation numbers are
// not: an edge whose subtree (the edge and all below it) is shorter than min_branch_mm or than
// twice its parent's radius is a side spur and has none (nor has anything below it); a branch with one such spur and
// one real child is one branch, so the child continues its generation; a child is one generation deeper only where its
// parent divides into two or more real branches. Returns
// {"anatomical_generations": deepest + 1, "branches_per_anatomical_generation": [...],
// "side_spurs": n, "min_branch_mm": ...}; per edge, `generations` gets its number (-1: a spur).
json anatomical_generations(const Tree& tree, std::vector<int>* generations = nullptr, double min_branch_mm = 4.0);

// The skeleton stage's body, in memory: the airway mask thinned (settings.thinning) and its tree
// built, with the stage's report (build_tree's counts and the thinning's mode, sweeps and voxels
// removed).
struct SkeletonResult {
  Mask skeleton;
  Tree tree;
  json report;
};
SkeletonResult skeletonize(const Mask& airways, const Settings& settings);

}  // namespace lungplan::skeleton
