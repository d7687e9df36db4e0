// `lungplan cohort CONFIG`: a cohort of scans with robot variants, planned through Snakemake
// (docs/cohort.md): here, or with --slurm one Slurm job per workflow job.
#include "cohort/cohort.hpp"

#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cerrno>
#include <cstdlib>
#include <cstring>
#include <iostream>
#include <memory>

#include <spawn.h>

#include "core/error.hpp"
#include "core/fs.hpp"
#include "tools/lungplan/subcommand.hpp"

extern char** environ;

namespace lungplan::tool {

namespace {

// A workflow job failed (Snakemake's log above names it).
constexpr int kCohortJobFailed = 5;

volatile sig_atomic_t g_child = 0;

void forward_signal(int sig) {
  if (g_child > 0) ::kill(pid_t(g_child), sig);
}

// Runs the command, forwarding SIGINT and SIGTERM to it; its exit code, or 128 + the signal.
int run_child(const std::vector<std::string>& cmd) {
  std::vector<char*> argv;
  for (const auto& a : cmd) argv.push_back(const_cast<char*>(a.c_str()));
  argv.push_back(nullptr);
  pid_t pid = 0;
  if (const int err = posix_spawnp(&pid, argv[0], nullptr, nullptr, argv.data(), environ); err != 0)
    throw_usage("cannot run '" + cmd.front() + "' (" + std::strerror(err) +
                "); install Debian's snakemake (scripts/setup does)");
  g_child = pid;
  struct sigaction sa {};
  sa.sa_handler = forward_signal;
  sigaction(SIGINT, &sa, nullptr);
  sigaction(SIGTERM, &sa, nullptr);
  int status = 0;
  while (waitpid(pid, &status, 0) < 0 && errno == EINTR) {
  }
  g_child = 0;
  if (WIFSIGNALED(status)) return 128 + WTERMSIG(status);
  return WEXITSTATUS(status);
}

int run_cohort(const std::string& file, const cohort::Launch& launch) {
  const cohort::Cohort c = cohort::load(file);
  const std::filesystem::path wf = cohort::workflow_dir();
  if (!std::filesystem::is_regular_file(wf / "Snakefile"))
    throw_usage("no workflow at '" + wf.string() + "' (set LUNGPLAN_WORKFLOW to the repository's workflow/ folder)");
  if (launch.slurm && std::system("command -v sbatch >/dev/null 2>&1") != 0)
    throw_usage("--slurm: no sbatch on PATH (scripts/slurm-local start, then eval \"$(scripts/slurm-local env)\")");
  fs::ensure_dir(c.output);
  fs::lock_workspace(c.output, "lungplan cohort");
  char self[4096] = {0};
  const ssize_t n = readlink("/proc/self/exe", self, sizeof self - 1);
  const std::filesystem::path bin = n > 0 ? std::filesystem::path(self).parent_path() : std::filesystem::path(".");
  const auto config = cohort::prepare(c, bin, wf);
  std::cerr << "lungplan cohort: " << c.scans.size() << " scan(s) x " << c.robots.size() << " robot(s) into "
            << c.output.string() << (launch.slurm ? ", on Slurm" : ", on this machine") << "\n";
  const int code = run_child(cohort::snakemake_command(c, config, wf, launch));
  if (code == 0) {
    if (!launch.dry_run) std::cerr << "lungplan cohort: done; " << (c.output / "report.md").string() << "\n";
    return 0;
  }
  if (code >= 128) return code;
  std::cerr << "lungplan cohort: a workflow job failed (its log is above); rerun the same command to redo only what "
               "is unfinished\n";
  return kCohortJobFailed;
}

}  // namespace

Subcommand add_cohort(CLI::App& app) {
  struct State {
    std::string file;
    cohort::Launch launch;
  };
  auto s = std::make_shared<State>();
  auto* cmd =
      app.add_subcommand("cohort", "Plan a cohort of scans with robot variants through Snakemake (docs/cohort.md)");
  cmd->add_option("config", s->file, "Cohort configuration (YAML)")->required()->type_name("CONFIG");
  cmd->add_flag("--slurm", s->launch.slurm, "Submit each job to Slurm (sbatch) instead of running it here");
  cmd->add_option("--jobs", s->launch.jobs, "Here: cores to use (0 = all); Slurm: jobs queued at once (0 = 64)")
      ->check(CLI::Range(0, 100000));
  cmd->add_flag("--dry-run", s->launch.dry_run, "Only say which jobs would run");
  return {cmd, [s] { return run_cohort(s->file, s->launch); }};
}

}  // namespace lungplan::tool
