#include "core/fs.hpp"

#include <unistd.h>
#include <xxhash.h>

#include <algorithm>
#include <array>
#include <atomic>
#include <cstdio>
#include <fstream>
#include <memory>
#include <vector>

#include "core/error.hpp"

namespace lungplan::fs {

stdfs::path temp_sibling(const stdfs::path& final_path) {
  static std::atomic<unsigned> counter{0};
  const std::string name = ".tmp-" + std::to_string(::getpid()) + "-" + std::to_string(counter++) +
                           "-" + final_path.filename().string();
  return final_path.parent_path() / name;
}

AtomicFile::AtomicFile(stdfs::path final_path) : final_(std::move(final_path)), tmp_(temp_sibling(final_)) {
  if (!final_.parent_path().empty()) ensure_dir(final_.parent_path());
}

AtomicFile::~AtomicFile() {
  if (!committed_) {
    std::error_code ec;
    stdfs::remove(tmp_, ec);
  }
}

void AtomicFile::commit() {
  std::error_code ec;
  stdfs::rename(tmp_, final_, ec);
  if (ec) throw_internal("cannot move '" + tmp_.string() + "' to '" + final_.string() + "': " + ec.message());
  committed_ = true;
}

void write_text_atomic(const stdfs::path& path, std::string_view text) {
  AtomicFile file(path);
  {
    std::ofstream out(file.path(), std::ios::binary);
    out.write(text.data(), static_cast<std::streamsize>(text.size()));
    out.flush();
    if (!out) throw_internal("cannot write '" + path.string() + "'");
  }
  file.commit();
}

std::string read_text(const stdfs::path& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) {
    throw_input("cannot read '" + path.string() + "': " +
                (stdfs::exists(path) ? "permission denied or not a file" : "no such file"));
  }
  std::string text((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  return text;
}

void ensure_dir(const stdfs::path& dir) {
  std::error_code ec;
  stdfs::create_directories(dir, ec);
  if (ec) throw_internal("cannot create folder '" + dir.string() + "': " + ec.message());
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
