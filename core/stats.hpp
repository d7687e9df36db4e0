#pragma once
// Small statistics of samples.
#include <algorithm>
#include <cstddef>
#include <vector>

namespace lungplan {

// The median of a non-empty sample, the higher of the two middle values for an even count;
// reorders `v` (std::nth_element).
template <class T>
T upper_median(std::vector<T>& v) {
  std::nth_element(v.begin(), v.begin() + std::ptrdiff_t(v.size() / 2), v.end());
  return v[v.size() / 2];
}

}  // namespace lungplan
