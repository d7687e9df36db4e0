#include "tests/helpers.hpp"

#include <sys/wait.h>

#include <array>
#include <cstdio>
#include <fstream>
#include <sstream>

namespace lungplan::test {

TempDir::TempDir(const std::string& name) {
  const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
  std::string base = name;
  if (info) base = std::string(info->test_suite_name()) + "." + info->name() + "." + name;
  path_ = stdfs::path(LUNGPLAN_TEST_TMP) / base;
  std::error_code ec;
  stdfs::remove_all(path_, ec);
  stdfs::create_directories(path_);
}

TempDir::~TempDir() {
  const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
  if (info && info->result()->Failed()) return;  // keep the evidence
  std::error_code ec;
  stdfs::remove_all(path_, ec);
}

stdfs::path bin_dir() { return LUNGPLAN_BIN_DIR; }
stdfs::path source_dir() { return LUNGPLAN_SOURCE_DIR; }

CommandResult run_tool(const std::string& tool, const std::string& args, const std::string& env) {
  static int counter = 0;
  const stdfs::path tmp =
      stdfs::path(LUNGPLAN_TEST_TMP) / ("cmd-" + std::to_string(::getpid()) + "-" + std::to_string(counter++));
  const std::string out = tmp.string() + ".out", err = tmp.string() + ".err";
  const std::string cmd = env + " " + (bin_dir() / tool).string() + " " + args + " >" + out + " 2>" + err;
  const int status = std::system(cmd.c_str());
  CommandResult r;
  r.exit_code = WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
  r.out = read_text(out);
  r.err = read_text(err);
  std::error_code ec;
  stdfs::remove(out, ec);
  stdfs::remove(err, ec);
  return r;
}

DataDir data_dir() {
  const char* d = std::getenv("LUNGPLAN_DATA");
  if (!d || !*d) return {};
  const stdfs::path given(d);
  std::vector<stdfs::path> tried;
  if (given.is_absolute()) {
    tried.push_back(given);
  } else {
    // ctest runs each test in its own folder; the shell's $PWD is still where ctest was started.
    if (const char* pwd = std::getenv("PWD"); pwd && *pwd) tried.push_back(stdfs::path(pwd) / given);
    if (tried.empty() || tried.front().lexically_normal() != (source_dir() / given).lexically_normal())
      tried.push_back(source_dir() / given);
  }
  std::error_code ec;
  for (const auto& p : tried)
    if (stdfs::is_directory(p, ec)) return {stdfs::weakly_canonical(p, ec), ""};
  std::string where;
  for (const auto& p : tried) where += (where.empty() ? "" : ", ") + p.string();
  return {std::nullopt, "LUNGPLAN_DATA is set to '" + given.string() + "' but no such folder was found (looked at " +
                            where + "); unset it to leave the real-data tests out"};
}

void copy_small_workspace(const TempDir& dir, const std::string& name) {
  const char* shared = std::getenv("LUNGPLAN_SMALL_WORKSPACE");
  if (!shared || !*shared || !stdfs::exists(stdfs::path(shared) / "reach/manifest.json")) return;
  stdfs::copy(shared, dir / name, stdfs::copy_options::recursive);
}

std::string small_run(const TempDir& dir, const std::string& extra, bool fresh) {
  if (!fresh) copy_small_workspace(dir);
  const auto path = dir / "small.yaml";
  write_text(path,
             "workspace: ws\ninput:\n  phantom: {seed: 3, preset: small}\nplanner:\n  time_limit: 1\n  first_only: "
             "true\n" +
                 extra);
  return path.string();
}

Mask random_mask(const Grid& g, double density, unsigned seed) {
  Mask m(g, 0);
  std::mt19937 rng(seed);
  std::bernoulli_distribution b(density);
  for (auto& v : m.data) v = b(rng) ? 1 : 0;
  return m;
}

std::string python() { return "/usr/bin/python3"; }

void write_text(const stdfs::path& path, const std::string& text) { std::ofstream(path, std::ios::binary) << text; }

std::string read_text(const stdfs::path& path) {
  std::ifstream in(path, std::ios::binary);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

}  // namespace lungplan::test
