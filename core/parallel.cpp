#include "core/parallel.hpp"

#include <algorithm>
#include <condition_variable>
#include <memory>
#include <mutex>
#include <thread>
#include <vector>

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

#ifdef LUNGPLAN_TSAN
namespace {

// The ThreadSanitizer build (scripts/tsan): parallel loops on a pool of std::threads whose mutex
// and condition variables TSan sees (it cannot see TBB's hand-offs: Debian builds TBB without
// it). Sub-ranges handed out in turn to the pool's threads and the caller. One
// loop at a time runs on the pool; a loop started inside a loop's body, or beside another (two
// threads of the export), runs on its caller's thread alone.
class TsanPool {
 public:
  explicit TsanPool(int workers) {
    for (int i = 0; i < workers; ++i) threads_.emplace_back([this] { work(); });
  }
  ~TsanPool() {
    {
      const std::lock_guard<std::mutex> lock(mutex_);
      quit_ = true;
    }
    wake_.notify_all();
    for (auto& t : threads_) t.join();
  }
  // False when the pool is busy (the caller then runs the loop itself).
  bool run(std::int64_t begin, std::int64_t end, std::int64_t step, int helpers,
           const std::function<void(std::int64_t, std::int64_t)>& body) {
    if (in_loop_) return false;  // a loop inside a loop's body (try_lock on a held mutex is not allowed)
    std::unique_lock<std::mutex> busy(run_mutex_, std::try_to_lock);
    if (!busy.owns_lock()) return false;
    {
      const std::lock_guard<std::mutex> lock(mutex_);
      body_ = &body, next_ = begin, end_ = end, step_ = step, helpers_ = helpers, active_ = 0, ++generation_;
    }
    wake_.notify_all();
    in_loop_ = true;
    chunks();
    in_loop_ = false;
    std::unique_lock<std::mutex> lock(mutex_);
    done_.wait(lock, [&] { return active_ == 0 && (helpers_ == 0 || next_ >= end_); });
    helpers_ = 0;
    body_ = nullptr;
    return true;
  }

 private:
  void chunks() {
    for (;;) {
      std::int64_t b;
      {
        const std::lock_guard<std::mutex> lock(mutex_);
        if (next_ >= end_) return;
        b = next_;
        next_ += step_;
      }
      (*body_)(b, std::min(end_, b + step_));
    }
  }
  void work() {
    in_loop_ = true;
    std::uint64_t seen = 0;
    std::unique_lock<std::mutex> lock(mutex_);
    for (;;) {
      wake_.wait(lock, [&] { return quit_ || (generation_ != seen && helpers_ > 0); });
      if (quit_) return;
      seen = generation_;
      --helpers_;
      ++active_;
      lock.unlock();
      chunks();
      lock.lock();
      --active_;
      done_.notify_all();
    }
  }
  std::vector<std::thread> threads_;
  std::mutex run_mutex_, mutex_;
  std::condition_variable wake_, done_;
  const std::function<void(std::int64_t, std::int64_t)>* body_ = nullptr;
  std::int64_t next_ = 0, end_ = 0, step_ = 1;
  int helpers_ = 0, active_ = 0;
  std::uint64_t generation_ = 0;
  bool quit_ = false;
  static thread_local bool in_loop_;  // this thread is running a loop's chunks
};

thread_local bool TsanPool::in_loop_ = false;

void tsan_parallel_for(std::int64_t begin, std::int64_t end,
                       const std::function<void(std::int64_t, std::int64_t)>& body, std::int64_t step) {
  static TsanPool pool(int(std::max(1u, std::thread::hardware_concurrency())) - 1);
  const int helpers = std::min(threads() - 1, int(std::max(1u, std::thread::hardware_concurrency())) - 1);
  if (helpers <= 0 || !pool.run(begin, end, step, helpers, body))
    for (std::int64_t b = begin; b < end; b += step) body(b, std::min(end, b + step));
}

}  // namespace
#endif

void parallel_for(std::int64_t begin, std::int64_t end, const std::function<void(std::int64_t, std::int64_t)>& body,
                  std::int64_t grain) {
  if (end <= begin) return;
  if (threads() == 1 || end - begin <= grain) {
    body(begin, end);
    return;
  }
#ifdef LUNGPLAN_TSAN
  // Chunks of at least `grain`, four per thread at most (as TBB's partitioner splits a range into
  // few pieces, not one per index: a lock per index would cost TSan minutes).
  const std::int64_t per_thread = (end - begin + 4 * threads() - 1) / (4 * threads());
  tsan_parallel_for(begin, end, body, std::max<std::int64_t>({1, grain, per_thread}));
#else
  tbb::parallel_for(tbb::blocked_range<std::int64_t>(begin, end, std::size_t(std::max<std::int64_t>(1, grain))),
                    [&](const tbb::blocked_range<std::int64_t>& r) { body(r.begin(), r.end()); });
#endif
}

}  // namespace lungplan
