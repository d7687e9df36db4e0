#pragma once
// Shared test helpers: temporary folders, running the executables, finding the real data.
#include <filesystem>
#include <optional>
#include <random>
#include <string>

#include <gtest/gtest.h>

namespace lungplan::test {

namespace stdfs = std::filesystem;

// A fresh folder under the build tree, removed at the end of the test unless it fails.
class TempDir {
 public:
  explicit TempDir(const std::string& name);
  ~TempDir();
  const stdfs::path& path() const { return path_; }
  stdfs::path operator/(const std::string& rel) const { return path_ / rel; }

 private:
  stdfs::path path_;
};

struct CommandResult {
  int exit_code = -1;
  std::string out, err;
};

// Runs one of the project's executables (by name, from build/bin) with arguments (shell-quoted
// by the caller where needed).
CommandResult run_tool(const std::string& tool, const std::string& args, const std::string& env = "");
stdfs::path bin_dir();
stdfs::path source_dir();

// ../shared/data as told by LUNGPLAN_DATA, when present.
std::optional<stdfs::path> data_dir();
#define LUNGPLAN_REQUIRE_DATA(var, rel)                                                                 \
  const auto var##_root = ::lungplan::test::data_dir();                                                 \
  if (!var##_root || !std::filesystem::exists(*var##_root / (rel)))                                     \
    GTEST_SKIP() << "real data not found: set LUNGPLAN_DATA to ../shared/data (needs " << (rel) << ")"; \
  const std::filesystem::path var = *var##_root / (rel)

// Debian's python3 with numpy, scipy, scikit-image and nibabel, for oracles.
std::string python();
void write_text(const stdfs::path& path, const std::string& text);
std::string read_text(const stdfs::path& path);

}  // namespace lungplan::test
