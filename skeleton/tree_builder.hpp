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

// Throws an input error when the skeleton holds no branch at all. `report` receives the counts
// (components, spurs pruned, cycles broken with where they were, the root's choice).
Tree build_tree(const Mask& skeleton, const Mask& airways, const Settings& settings, json& report);

}  // namespace lungplan::skeleton
