#pragma once
// Progress on stderr for every step that takes over a second: stage, step, percentage and
// elapsed time. On a terminal the line updates in place; otherwise one line per step, printed
// when the step ends, so logs stay readable.
#include <atomic>
#include <chrono>
#include <cstdint>
#include <optional>
#include <string>

namespace lungplan {

class Progress {
 public:
  // Starts a step of `total` units of work (0 = unknown) in the current stage.
  Progress(std::string step, std::uint64_t total = 0);
  ~Progress();
  Progress(const Progress&) = delete;
  Progress& operator=(const Progress&) = delete;
  // Thread-safe.
  void advance(std::uint64_t units = 1);
  void set(std::uint64_t done);
  double elapsed_s() const;

 private:
  void maybe_draw(bool final);
  std::string step_;
  std::uint64_t total_;
  std::atomic<std::uint64_t> done_{0};
  std::chrono::steady_clock::time_point start_;
  std::atomic<std::int64_t> last_draw_ms_{-1};
};

// How steps are shown while it lives: the stage name in front of each step, or nothing at all
// (quiet). The innermost scope alive wins and the one before it comes back when it ends, as with
// tbb::global_control: a tool holds one for the process (--quiet), the stage runner one per stage.
// Without any, steps show as "[lungplan]". Create and end scopes on one thread, around the work;
// the steps themselves may run on any thread.
class ProgressScope {
 public:
  // A stage's scope, quiet when the scope around it is.
  explicit ProgressScope(std::string stage);
  ProgressScope(std::string stage, bool quiet);
  ~ProgressScope();
  ProgressScope(const ProgressScope&) = delete;
  ProgressScope& operator=(const ProgressScope&) = delete;

  const std::string& stage() const { return stage_; }
  bool quiet() const { return quiet_; }

 private:
  ProgressScope(std::string stage, std::optional<bool> quiet);  // unset: the enclosing scope's
  std::string stage_;
  bool quiet_ = false;
  const ProgressScope* previous_;
};

// Wall-clock stopwatch.
class Stopwatch {
 public:
  Stopwatch() : start_(std::chrono::steady_clock::now()) {}
  double seconds() const { return std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count(); }
  void reset() { start_ = std::chrono::steady_clock::now(); }

 private:
  std::chrono::steady_clock::time_point start_;
};

}  // namespace lungplan
