#pragma once
// Shared test helpers: temporary folders, running the executables, finding the real data.
#include <filesystem>
#include <optional>
#include <random>
#include <string>

#include <gtest/gtest.h>

#include "core/volume.hpp"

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

// The real data (../shared/data) as LUNGPLAN_DATA tells: an absolute path, or a relative one
// resolved against the folder ctest was started from ($PWD) and then the source tree. Unset: none
// (the tests skip, saying so). Set but not found there: `problem` says where it was looked for,
// and the tests fail instead of skipping.
struct DataDir {
  std::optional<stdfs::path> root;
  std::string problem;
};
DataDir data_dir();
#define LUNGPLAN_REQUIRE_DATA(var, rel)                                                             \
  const auto var##_root = ::lungplan::test::data_dir();                                             \
  if (!var##_root.problem.empty()) GTEST_FAIL() << var##_root.problem;                              \
  if (!var##_root.root) GTEST_SKIP() << "real data not used: set LUNGPLAN_DATA to ../shared/data";  \
  if (!std::filesystem::exists(*var##_root.root / (rel)))                                           \
    GTEST_FAIL() << "LUNGPLAN_DATA is " << var##_root.root->string() << " but it has no " << (rel); \
  const std::filesystem::path var = *var##_root.root / (rel)

// The small phantom's workspace through reach (ctest's Fixture.SmallPhantomWorkspace, told by
// LUNGPLAN_SMALL_WORKSPACE) copied to dir/name; nothing when there is none (the run then makes
// its stages itself).
void copy_small_workspace(const TempDir& dir, const std::string& name = "ws");
// A config for the small phantom in dir (dir/small.yaml, its path returned): workspace dir/ws,
// copied from the fixture's unless `fresh`, so that a run finds its stages up to reach fresh
// (their outputs depend on neither the thread count nor the planner's settings) and only plans;
// the planner's time limit 1 s, first plan only, then `extra` (YAML lines, the planner section
// open).
std::string small_run(const TempDir& dir, const std::string& extra = "", bool fresh = false);

// A mask of g whose voxels are 1 with probability `density`, seeded.
Mask random_mask(const Grid& g, double density, unsigned seed);

// Debian's python3 with numpy, scipy, scikit-image and nibabel, for oracles.
std::string python();
void write_text(const stdfs::path& path, const std::string& text);
std::string read_text(const stdfs::path& path);

}  // namespace lungplan::test
