#pragma once
// Thread control and parallel loops (TBB). Loops write disjoint outputs or reduce in a fixed
// chunk order, so results do not depend on the number of threads or on scheduling.
#include <cstdint>
#include <functional>

namespace lungplan {

// Number of worker threads for all parallel loops (0 = all cores). Process-wide.
void set_threads(int n);
int threads();

// Calls body(begin, end) on disjoint sub-ranges of [begin, end) in parallel.
void parallel_for(std::int64_t begin, std::int64_t end, const std::function<void(std::int64_t, std::int64_t)>& body,
                  std::int64_t grain = 1);

}  // namespace lungplan
