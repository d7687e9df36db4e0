#include "core/parallel.hpp"

#include <tbb/blocked_range.h>
#include <tbb/global_control.h>
#include <tbb/parallel_for.h>

#include <memory>
#include <thread>

namespace lungplan {

namespace {
std::unique_ptr<tbb::global_control> g_control;
int g_threads = 0;
}  // namespace

void set_threads(int n) {
  const int hw = int(std::max(1u, std::thread::hardware_concurrency()));
  g_threads = n <= 0 ? hw : n;
  g_control = std::make_unique<tbb::global_control>(tbb::global_control::max_allowed_parallelism, std::size_t(g_threads));
}

int threads() {
  if (g_threads == 0) return int(std::max(1u, std::thread::hardware_concurrency()));
  return g_threads;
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
