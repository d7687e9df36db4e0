#include "core/provenance.hpp"

#include "core/version.hpp"

namespace lungplan {

json Provenance::to_json() const {
  return {{"tool", "lungplan"},
          {"version", kVersion},
          {"stage", stage},
          {"fingerprint", fingerprint},
          {"settings", settings}};
}

json stamped(json j, const Provenance& p) {
  if (!p.empty()) j["provenance"] = p.to_json();
  return j;
}

}  // namespace lungplan
