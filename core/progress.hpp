#pragma once
// Progress on stderr for every step that takes over a second: stage, step, percentage and
// elapsed time. On a terminal the line updates in place; otherwise one line per step, printed
// when the step ends, so logs stay readable.
#include <atomic>
#include <chrono>
#include <cstdint>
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

  // The stage name shown in front of each step; set by the stage runner.
  static void set_stage(std::string stage);
  static const std::string& stage();
  // Silences all progress output (tests, --quiet).
  static void set_quiet(bool quiet);

 private:
  void maybe_draw(bool final);
  std::string step_;
  std::uint64_t total_;
  std::atomic<std::uint64_t> done_{0};
  std::chrono::steady_clock::time_point start_;
  std::atomic<std::int64_t> last_draw_ms_{-1};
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

// Peak resident memory of this process in bytes since the last reset_peak_memory().
std::uint64_t peak_memory_bytes();
// Resets the kernel's peak-RSS counter where Linux allows it (so each stage of an in-process
// run reports its own peak); otherwise peak_memory_bytes() keeps the process-wide peak.
void reset_peak_memory();

}  // namespace lungplan
