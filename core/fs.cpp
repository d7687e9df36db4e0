#include "core/fs.hpp"

#include <fcntl.h>
#include <sys/file.h>
#include <unistd.h>

#include <algorithm>
#include <array>
#include <atomic>
#include <cerrno>
#include <cstdio>
#include <cstring>
#include <ctime>
#include <fstream>
#include <memory>
#include <mutex>
#include <vector>

#include <xxhash.h>

#include "core/error.hpp"

namespace lungplan::fs {

stdfs::path temp_sibling(const stdfs::path& final_path) {
  static std::atomic<unsigned> counter{0};
  const std::string name =
      ".tmp-" + std::to_string(::getpid()) + "-" + std::to_string(counter++) + "-" + final_path.filename().string();
  return final_path.parent_path() / name;
}

namespace {

// The table of live temporary paths (slots of fixed size, so that a signal handler reads them
// without allocating). A slot whose first byte is 0 is free.
constexpr std::size_t kSlots = 256, kPathMax = 4096;
char g_temps[kSlots][kPathMax];
std::mutex g_temps_mutex;
// What the process is doing, for the signal handler's message (set by ProgressScope).
char g_activity[256] = "lungplan";

int register_temp(const stdfs::path& p) {
  const std::string s = p.string();
  if (s.size() + 1 > kPathMax) return -1;
  std::lock_guard<std::mutex> lock(g_temps_mutex);
  for (std::size_t i = 0; i < kSlots; ++i)
    if (g_temps[i][0] == 0) {
      std::memcpy(g_temps[i], s.c_str(), s.size() + 1);
      return int(i);
    }
  return -1;  // more writes at once than slots: this one is not removed on a signal
}

void unregister_temp(int slot) {
  if (slot < 0) return;
  std::lock_guard<std::mutex> lock(g_temps_mutex);
  g_temps[slot][0] = 0;
}

}  // namespace

void remove_live_temps_signal_safe() {
  for (auto& slot : g_temps)
    if (slot[0] != 0) ::unlink(slot);
}

void set_activity(std::string_view what) {
  const std::size_t n = std::min(what.size(), sizeof g_activity - 1);
  std::memcpy(g_activity, what.data(), n);
  g_activity[n] = 0;
}

const char* activity_signal_safe() { return g_activity; }

AtomicFile::AtomicFile(stdfs::path final_path) : final_(std::move(final_path)), tmp_(temp_sibling(final_)) {
  if (!final_.parent_path().empty()) ensure_dir(final_.parent_path());
  slot_ = register_temp(tmp_);
}

AtomicFile::~AtomicFile() {
  if (!committed_) {
    std::error_code ec;
    stdfs::remove_all(tmp_, ec);  // a file, or a folder of files (an OBJ with its MTL)
  }
  unregister_temp(slot_);
}

namespace {
std::atomic<CommitObserver> g_commit_observer{nullptr};
}  // namespace

void set_commit_observer(CommitObserver observer) { g_commit_observer = observer; }

void AtomicFile::commit() {
  if (const CommitObserver observe = g_commit_observer.load()) observe(final_);
  std::error_code ec;
  stdfs::rename(tmp_, final_, ec);
  if (ec) throw_input("cannot move '" + tmp_.string() + "' to '" + final_.string() + "': " + ec.message());
  committed_ = true;
  unregister_temp(slot_);
  slot_ = -1;
}

void lock_workspace(const stdfs::path& workspace, std::string_view tool) {
  static int held = -1;  // one workspace a process; the lock lasts until it exits
  if (held >= 0) return;
  ensure_dir(workspace);
  const stdfs::path file = workspace / ".lock";
  const int fd = ::open(file.c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0644);
  if (fd < 0) throw_input("cannot open the workspace lock '" + file.string() + "': " + std::strerror(errno));
  if (::flock(fd, LOCK_EX | LOCK_NB) != 0) {
    char who[512] = {};
    const ssize_t n = ::pread(fd, who, sizeof who - 1, 0);
    std::string holder = n > 0 ? std::string(who, std::size_t(n)) : std::string("another process");
    while (!holder.empty() && (holder.back() == '\n' || holder.back() == ' ')) holder.pop_back();
    ::close(fd);
    throw_usage("workspace '" + workspace.string() + "' is in use by " + holder +
                "; wait for that run to end, or give another workspace");
  }
  char when[64] = {};
  const std::time_t now = std::time(nullptr);
  std::tm tm{};
  gmtime_r(&now, &tm);
  std::strftime(when, sizeof when, "%Y-%m-%dT%H:%M:%SZ", &tm);
  const std::string text = std::string(tool) + " (pid " + std::to_string(::getpid()) + ", since " + when + ")\n";
  if (::ftruncate(fd, 0) == 0 && ::pwrite(fd, text.data(), text.size(), 0) < 0) {
    // The lock holds without its note.
  }
  held = fd;
}

void require_writable(const stdfs::path& dir) {
  const stdfs::path probe = temp_sibling(dir / "write-probe");
  const int fd = ::open(probe.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, 0644);
  if (fd < 0) throw_write_failed(dir.string(), errno);
  ::close(fd);
  ::unlink(probe.c_str());
}

void write_text_atomic(const stdfs::path& path, std::string_view text) {
  AtomicFile file(path);
  {
    errno = 0;
    std::ofstream out(file.path(), std::ios::binary);
    out.write(text.data(), static_cast<std::streamsize>(text.size()));
    out.flush();
    if (!out) throw_write_failed(path.string(), errno);
    out.close();
    if (out.fail()) throw_write_failed(path.string(), errno);
  }
  file.commit();
}

std::string read_text(const stdfs::path& path) {
  std::error_code ec;
  if (stdfs::is_directory(path, ec)) throw_input("cannot read '" + path.string() + "': it is a folder, not a file");
  std::ifstream in(path, std::ios::binary);
  if (!in) {
    throw_input("cannot read '" + path.string() +
                "': " + (stdfs::exists(path) ? "permission denied or not a file" : "no such file"));
  }
  std::string text((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  return text;
}

void ensure_dir(const stdfs::path& dir) {
  std::error_code ec;
  stdfs::create_directories(dir, ec);
  if (ec) throw_input("cannot create folder '" + dir.string() + "': " + ec.message());
}

void remove_stale_temps(const stdfs::path& dir) {
  std::error_code ec;
  if (!stdfs::is_directory(dir, ec)) return;
  for (const auto& entry : stdfs::directory_iterator(dir, ec)) {
    if (entry.path().filename().string().rfind(".tmp-", 0) == 0) stdfs::remove_all(entry.path(), ec);
  }
}

namespace {
struct StateDeleter {
  void operator()(XXH3_state_t* s) const { XXH3_freeState(s); }
};

void hash_file_into(XXH3_state_t* state, const stdfs::path& path) {
  std::unique_ptr<std::FILE, int (*)(std::FILE*)> f(std::fopen(path.c_str(), "rb"), &std::fclose);
  if (!f) throw_input("cannot read '" + path.string() + "'");
  std::vector<char> buffer(1 << 20);
  std::size_t n;
  while ((n = std::fread(buffer.data(), 1, buffer.size(), f.get())) > 0) XXH3_64bits_update(state, buffer.data(), n);
}
}  // namespace

std::uint64_t hash_path(const stdfs::path& path) {
  std::unique_ptr<XXH3_state_t, StateDeleter> state(XXH3_createState());
  XXH3_64bits_reset(state.get());
  std::error_code ec;
  if (stdfs::is_directory(path, ec)) {
    std::vector<stdfs::path> files;
    for (const auto& e : stdfs::recursive_directory_iterator(path, ec))
      if (e.is_regular_file()) files.push_back(e.path());
    std::sort(files.begin(), files.end());
    for (const auto& f : files) {
      const std::string rel = stdfs::relative(f, path).string();
      XXH3_64bits_update(state.get(), rel.data(), rel.size() + 1);
      hash_file_into(state.get(), f);
    }
  } else {
    hash_file_into(state.get(), path);
  }
  return XXH3_64bits_digest(state.get());
}

std::uint64_t hash_bytes(std::string_view bytes) { return XXH3_64bits(bytes.data(), bytes.size()); }

std::string hex64(std::uint64_t value) {
  std::array<char, 17> buf{};
  std::snprintf(buf.data(), buf.size(), "%016llx", static_cast<unsigned long long>(value));
  return buf.data();
}

}  // namespace lungplan::fs
