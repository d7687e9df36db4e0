#pragma once
// The lobar and segmental bronchi named in a directed airway tree, by its topology and the
// directions its subtrees take (LPS: +x left, +y posterior, +z superior):
// - the carina is the trachea's first real division; the side whose subtree lies to +x is left;
// - the right upper lobe's bronchus is the largest branch off the right main bronchus that runs
//   upward and is not the larger part, looked for down to the first that runs forward (the CT may
//   show only its stump); the bronchus intermedius carries on where it leaves;
// - down the bronchus intermedius, the right middle lobe's bronchus is the first child that runs
//   forward (its subtree in front of its start) and is not the larger part; whatever leaves before
//   it (the lower lobe's superior segment may) and all after it are the right lower lobe's;
// - the left main bronchus divides into the upper lobe's bronchus (the higher child) and the
//   lower lobe's.
// Side spurs and branches shorter than a tenth of what divides at a junction are passed over.
// The segmental bronchi of a lobe are found by opening its largest branches, at most three
// divisions below the lobar bronchus, until the lobe has the number of segments anatomy gives it
// (RUL 3, RML 2, RLL 5, LUL 4, LLL 4; 18 in all), each with at least min_segment_mm of airway
// in its subtree.
#include "core/json.hpp"
#include "core/tree.hpp"

namespace lungplan::skeleton {

// Sets `lobe` on every edge below a lobar bronchus (central airways keep ""), and returns
// {"lobar_bronchi_found": n, "segmental_bronchi_found": n, "bronchi": {"lobar": {name: {edge,
// start, radius_mm, subtree_mm, direction}}, "segmental": {name: {found, expected, edges}},
// "missing": [names], "reason": why a step failed (when one did)}}.
json name_bronchi(Tree& tree, double min_branch_mm = 4.0, double min_segment_mm = 10.0);

}  // namespace lungplan::skeleton
