#pragma once
// The stage table (stages.cpp): each stage's row and its body, a thin call into its library. The
// driver (driver.cpp) runs them; nothing outside pipeline/ includes this.
#include <vector>

#include "pipeline/driver.hpp"

namespace lungplan::pipeline {

// The stages in run order, one row each.
std::vector<StageDef> make_stages();
// Usage errors for the config's own targets (a bad id, a file that is not a target list).
void check_config_targets(const LoadedConfig& cfg);

}  // namespace lungplan::pipeline
