#include "core/provenance.hpp"

#include "core/version.hpp"

namespace lungplan {

json Provenance::to_json() const {
  json j{{"tool", "lungplan"},
         {"version", kVersion},
         {"stage", stage},
         {"fingerprint", fingerprint},
         {"settings", settings}};
  if (!hand_edits.empty()) j["built_on_hand_edits"] = hand_edits;
  return j;
}

json stamped(json j, const Provenance& p) {
  if (!p.empty()) j["provenance"] = p.to_json();
  return j;
}

}  // namespace lungplan
