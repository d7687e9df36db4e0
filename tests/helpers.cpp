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

std::optional<stdfs::path> data_dir() {
  const char* d = std::getenv("LUNGPLAN_DATA");
  if (!d || !*d || !stdfs::exists(d)) return std::nullopt;
  return stdfs::path(d);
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
