#include "core/progress.hpp"

#include <unistd.h>

#include <cstdio>
#include <mutex>

#include "core/fs.hpp"

namespace lungplan {

namespace {
// The innermost ProgressScope alive (null: none), read by the drawing threads under the mutex.
std::mutex g_draw_mutex;
const ProgressScope* g_scope = nullptr;
const char* const kNoStage = "lungplan";
bool stderr_is_tty() {
  static const bool tty = ::isatty(STDERR_FILENO) != 0;
  return tty;
}
constexpr std::int64_t kShowAfterMs = 1000;
constexpr std::int64_t kRedrawMs = 200;
}  // namespace

ProgressScope::ProgressScope(std::string stage) : ProgressScope(std::move(stage), std::nullopt) {}

ProgressScope::ProgressScope(std::string stage, bool quiet) : ProgressScope(std::move(stage), std::optional(quiet)) {}

ProgressScope::ProgressScope(std::string stage, std::optional<bool> quiet) : stage_(std::move(stage)) {
  const std::lock_guard<std::mutex> lock(g_draw_mutex);
  previous_ = g_scope;
  quiet_ = quiet ? *quiet : previous_ != nullptr && previous_->quiet_;
  g_scope = this;
  fs::set_activity("stage '" + stage_ + "'");
}

ProgressScope::~ProgressScope() {
  const std::lock_guard<std::mutex> lock(g_draw_mutex);
  g_scope = previous_;
  fs::set_activity(previous_ != nullptr ? "stage '" + previous_->stage_ + "'" : std::string(kNoStage));
}

Progress::Progress(std::string step, std::uint64_t total)
    : step_(std::move(step)), total_(total), start_(std::chrono::steady_clock::now()) {}

Progress::~Progress() { maybe_draw(true); }

double Progress::elapsed_s() const {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count();
}

void Progress::advance(std::uint64_t units) {
  done_.fetch_add(units, std::memory_order_relaxed);
  maybe_draw(false);
}

void Progress::set(std::uint64_t done) {
  done_.store(done, std::memory_order_relaxed);
  maybe_draw(false);
}

void Progress::maybe_draw(bool final) {
  const auto ms =
      std::chrono::duration_cast<std::chrono::milliseconds>(std::chrono::steady_clock::now() - start_).count();
  if (ms < kShowAfterMs) return;
  const bool tty = stderr_is_tty();
  if (!final) {
    if (!tty) return;  // logs get one line, at the end
    std::int64_t last = last_draw_ms_.load(std::memory_order_relaxed);
    if (last >= 0 && ms - last < kRedrawMs) return;
    if (!last_draw_ms_.compare_exchange_strong(last, ms)) return;  // another thread draws
  }
  std::lock_guard<std::mutex> lock(g_draw_mutex);
  if (g_scope != nullptr && g_scope->quiet()) return;
  std::ostringstream line;
  line << "[" << (g_scope != nullptr ? g_scope->stage() : std::string(kNoStage)) << "] " << step_;
  if (total_ > 0) {
    const double pct = final ? 100.0 : 100.0 * double(done_.load()) / double(total_);
    line << " " << int(pct < 100 ? pct : 100) << "%";
  } else if (final) {
    line << " done";
  }
  char t[32];
  std::snprintf(t, sizeof t, " %.1f s", double(ms) / 1000.0);
  line << t;
  if (tty) {
    std::fprintf(stderr, "\r\033[K%s%s", line.str().c_str(), final ? "\n" : "");
  } else {
    std::fprintf(stderr, "%s\n", line.str().c_str());
  }
  std::fflush(stderr);
}

}  // namespace lungplan
