#include "core/parallel.hpp"

#include <memory>
#include <thread>

#include <tbb/blocked_range.h>
#include <tbb/global_control.h>
#include <tbb/parallel_for.h>

namespace lungplan {

struct ThreadLimit::Control {
  tbb::global_control control;
};

ThreadLimit::ThreadLimit(int n) {
  const int hw = int(std::max(1u, std::thread::hardware_concurrency()));
  control_.reset(new Control{{tbb::global_control::max_allowed_parallelism, std::size_t(n <= 0 ? hw : n)}});
}

ThreadLimit::~ThreadLimit() = default;

int threads() {
  return int(std::max<std::size_t>(1, tbb::global_control::active_value(tbb::global_control::max_allowed_parallelism)));
}

void parallel_for(std::int64_t begin, std::int64_t end, const std::function<void(std::int64_t, std::int64_t)>& body,
                  std::int64_t grain) {
  if (end <= begin) return;
  if (threads() == 1 || end - begin <= grain) {
    body(begin, end);
    return;
  }
  tbb::parallel_for(tbb::blocked_range<std::int64_t>(begin, end, std::size_t(std::max<std::int64_t>(1, grain))),
                    [&](const tbb::blocked_range<std::int64_t>& r) { body(r.begin(), r.end()); });
}

}  // namespace lungplan
