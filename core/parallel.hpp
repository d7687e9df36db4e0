#pragma once
// Thread control and parallel loops (TBB). Loops write disjoint outputs or reduce in a fixed
// chunk order, so results do not depend on the number of threads or on scheduling.
#include <cstdint>
#include <functional>
#include <memory>

namespace lungplan {

// While it lives, every parallel loop runs on at most n threads (0 = all cores). It is TBB's own
// global_control: TBB makes the limit process-wide, and it lifts when the ThreadLimit ends. The
// driver holds one for a run.
class ThreadLimit {
 public:
  explicit ThreadLimit(int n);
  ~ThreadLimit();
  ThreadLimit(const ThreadLimit&) = delete;
  ThreadLimit& operator=(const ThreadLimit&) = delete;

 private:
  struct Control;  // TBB's, kept out of this header
  std::unique_ptr<Control> control_;
};

// The threads parallel loops may use now: the innermost ThreadLimit's, or every core.
int threads();

// Calls body(begin, end) on disjoint sub-ranges of [begin, end) in parallel.
void parallel_for(std::int64_t begin, std::int64_t end, const std::function<void(std::int64_t, std::int64_t)>& body,
                  std::int64_t grain = 1);

}  // namespace lungplan
