// lungplan: the pipeline driver. `run CONFIG` runs every stage whose settings or inputs changed
// and skips the rest; `status CONFIG` says which artifacts are fresh, stale or missing;
// `provenance FILE...` prints what each artifact file carries of its origin; `adopt FILE...`
// keeps artifacts edited by hand; `serve CONFIG` is the planning station in the browser.
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cstring>
#include <iostream>

#include <spawn.h>

#include "cohort/cohort.hpp"
#include "core/cli.hpp"
#include "core/error.hpp"
#include "core/fs.hpp"
#include "core/io.hpp"
#include "core/progress.hpp"
#include "export/igtl.hpp"
#include "pipeline/config.hpp"
#include "pipeline/driver.hpp"
#include "serve/access.hpp"
#include "serve/http.hpp"

using namespace lungplan;

extern char** environ;

namespace {

// `lungplan cohort`: a workflow job failed (Snakemake's log above names it).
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

// Long because it is the tool's command line: each subcommand with its options and help, then
// the call for the one given.
int main(int argc, char** argv) {
  return cli::run_main("lungplan", [&] {
    CLI::App app{
        "lungplan: scan-to-plan pipeline for a three-stage steerable-needle lung robot.\n"
        "Exit codes: 0 success, 1 an environment failure (a port in use, a full disk), 2 usage or config error, 3 "
        "unusable input data, 4 no plan found, 5 (cohort) a workflow job failed; serve and igtl-serve end with 130 "
        "or 143 on SIGINT or SIGTERM."};
    cli::configure_app(app);
    app.require_subcommand(1);
    std::string config_path;
    cli::Overrides overrides;
    pipeline::RunOptions options;
    std::string force, until;
    bool quiet = false;

    auto* run = app.add_subcommand("run", "Run the stages whose settings or inputs changed");
    run->add_option("config", config_path, "Run configuration (YAML)")->required()->type_name("CONFIG");
    run->add_option("--force", force, "Rerun this stage and those after it, fresh or not ('all' for every stage)")
        ->type_name("STAGE");
    run->add_option("--until", until, "Stop after this stage")->type_name("STAGE");
    run->add_flag("--dry-run", options.dry_run, "Only say which stages would run");
    run->add_flag("-q,--quiet", quiet, "No progress lines");
    cli::add_parameter_flags(*run, pipeline::schema(), {}, overrides);

    auto* status = app.add_subcommand("status", "Say which artifacts are fresh, stale or missing, and why");
    status->add_option("config", config_path, "Run configuration (YAML)")->required()->type_name("CONFIG");
    cli::add_parameter_flags(*status, pipeline::schema(), {}, overrides);

    std::string reference_out;
    auto* reference = app.add_subcommand("config-reference", "Print (or write) the config reference in Markdown");
    reference->add_option("--out", reference_out, "Write it to this file instead of stdout")->type_name("PATH");

    std::vector<std::string> origin_files;
    auto* origin = app.add_subcommand(
        "provenance", "Print the tool, version, stage and settings that made each artifact file (as one JSON object)");
    origin->add_option("files", origin_files, "Artifact files: JSON, NIfTI, OBJ, PLY or GLB")
        ->required()
        ->type_name("FILE");

    std::vector<std::string> adopt_files;
    auto* adopt = app.add_subcommand(
        "adopt",
        "Keep artifacts edited by hand (a mask corrected in 3D Slicer): record each in its stage's manifest, rebuild "
        "what the stage makes from it, and make the stages after it stale so that the next run builds on the edit");
    adopt->add_option("files", adopt_files, "Edited artifact files of a workspace (e.g. W/segmentation/airways.nii.gz)")
        ->required()
        ->type_name("FILE");

    std::string cohort_file;
    cohort::Launch launch;
    auto* cohort_cmd =
        app.add_subcommand("cohort", "Plan a cohort of scans with robot variants through Snakemake (docs/cohort.md)");
    cohort_cmd->add_option("config", cohort_file, "Cohort configuration (YAML)")->required()->type_name("CONFIG");
    cohort_cmd->add_flag("--slurm", launch.slurm, "Submit each job to Slurm (sbatch) instead of running it here");
    cohort_cmd->add_option("--jobs", launch.jobs, "Here: cores to use (0 = all); Slurm: jobs queued at once (0 = 64)")
        ->check(CLI::Range(0, 100000));
    cohort_cmd->add_flag("--dry-run", launch.dry_run, "Only say which jobs would run");

    std::string igtl_workspace;
    igtlink::ServeOptions igtl;
    auto* igtl_cmd = app.add_subcommand(
        "igtl-serve",
        "Answer OpenIGTLink queries (GET_POINT, GET_TRAJ, GET_POLYDATA, GET_TRANS) for a workspace's plans, as 3D "
        "Slicer's OpenIGTLinkIF and robot controllers ask them (docs/export.md); ends with SIGINT or SIGTERM");
    igtl_cmd->add_option("--workspace", igtl_workspace, "Workspace with plans")->required()->type_name("W");
    igtl_cmd->add_option("--host", igtl.host, "Address to listen on")->type_name("ADDR")->capture_default_str();
    igtl_cmd->add_option("--port", igtl.port, "Port (0: any free one, which the ready line gives)")
        ->check(CLI::Range(0, 65535))
        ->capture_default_str();
    igtl_cmd->add_option("--max-clients", igtl.max_clients, "Clients served at once; one more is closed at once")
        ->check(CLI::Range(1, 256))
        ->capture_default_str();
    igtl_cmd
        ->add_option("--allow-peer", igtl.allowed_peers,
                     "Serve only clients from these IPv4 addresses (any other is closed and logged)")
        ->type_name("ADDR")
        ->check(CLI::ValidIPV4);

    serve::ServeOptions serve_options;
    auto* serve_cmd = app.add_subcommand(
        "serve",
        "The planning station: runs the stages up to reach that are missing, keeps the workspace loaded and answers "
        "over HTTP: the page (slices, 3D, click a target and watch its plan come) and the API (docs/serve.md); ends "
        "with SIGINT or SIGTERM");
    serve_cmd->add_option("config", config_path, "Run configuration (YAML)")->required()->type_name("CONFIG");
    serve_cmd->add_option("--host", serve_options.host, "Address to listen on")
        ->type_name("ADDR")
        ->capture_default_str();
    serve_cmd->add_option("--port", serve_options.port, "Port (0: any free one, which the ready line gives)")
        ->check(CLI::Range(0, 65535))
        ->capture_default_str();
    serve_cmd
        ->add_option("--token-file", serve_options.token_file,
                     "Ask for the token in this file (its first line) instead of a random one drawn at start")
        ->type_name("FILE");
    serve_cmd->add_flag("--no-token", serve_options.no_token,
                        "Ask for no token (loopback only, with a warning; the Host and Origin checks still hold)");
    serve_cmd
        ->add_option("--allow-host", serve_options.allowed_hosts,
                     "Also answer requests that name the station so (a DNS name it is reached by); others get 403")
        ->type_name("NAME");
    serve_cmd->add_option("--tls-cert", serve_options.tls_cert, "Serve HTTPS with this certificate (PEM)")
        ->type_name("FILE");
    serve_cmd->add_option("--tls-key", serve_options.tls_key, "The certificate's private key (PEM)")->type_name("FILE");
    std::string serve_igtl;
    serve_cmd
        ->add_option("--igtl", serve_igtl,
                     "Also send each plan found to this OpenIGTLink server (3D Slicer's OpenIGTLinkIF, a robot "
                     "controller), as lungplan-export --igtl does")
        ->type_name("HOST:PORT");
    serve_cmd->add_flag("-q,--quiet", quiet, "No progress lines");
    cli::add_parameter_flags(*serve_cmd, pipeline::schema(), {}, overrides);

    cli::parse(app, argc, argv);

    if (cohort_cmd->parsed()) return run_cohort(cohort_file, launch);
    if (igtl_cmd->parsed()) {
      if (!std::filesystem::is_directory(igtl_workspace)) throw_input("no workspace at '" + igtl_workspace + "'");
      if (!serve::is_loopback(igtl.host) && igtl.allowed_peers.empty())
        std::cerr << "warning: igtl-serve on " << igtl.host
                  << " with no --allow-peer: any machine that reaches it reads the plans (OpenIGTLink has no "
                     "authentication)\n";
      const igtlink::Catalogue catalogue{Workspace(igtl_workspace)};
      igtlink::serve(catalogue, igtl, std::cout);
    }

    if (origin->parsed()) {
      json out = json::object();
      for (const auto& f : origin_files) {
        if (!std::filesystem::is_regular_file(f)) throw_input("'" + f + "': no such file");
        const auto p = io::read_provenance(f);
        if (!p) throw_input("'" + f + "' carries no provenance (no lungplan stage wrote it)");
        out[f] = *p;
      }
      std::cout << out.dump(2) << "\n";
      return 0;
    }

    if (adopt->parsed()) {
      pipeline::adopt({adopt_files.begin(), adopt_files.end()}, std::cerr);
      return 0;
    }

    if (reference->parsed()) {
      const std::string md = pipeline::schema().markdown_reference("lungplan configuration reference") +
                             pipeline::robots_reference() + cohort::markdown_reference();
      if (reference_out.empty())
        std::cout << md;
      else
        fs::write_text_atomic(reference_out, md);
      return 0;
    }
    const auto cfg = pipeline::load_config(std::filesystem::path(config_path), overrides, true);
    if (status->parsed()) {
      pipeline::status(cfg, std::cout);
      return 0;
    }
    const ProgressScope progress("lungplan", quiet);
    if (serve_cmd->parsed()) {
      const auto igtl_to = serve_igtl.empty() ? std::optional<igtlink::Endpoint>()
                                              : std::optional(igtlink::parse_endpoint(serve_igtl, "--igtl"));
      for (const auto& w : serve::check_options(serve_options)) std::cerr << "warning: " << w << "\n";
      serve::prepare_workspaces(cfg);
      serve::Station station(cfg);
      if (igtl_to) station.send_plans_to(igtl_to->host, igtl_to->port);
      return serve::serve(station, serve_options, std::cout);
    }
    if (!force.empty()) options.force = force;
    if (!until.empty()) options.until = until;
    const auto summary = pipeline::run(cfg, options);
    std::cerr << "lungplan: " << summary.ran.size() << " stage(s) run, " << summary.skipped.size()
              << " fresh; workspace " << cfg.config.workspace << "\n";
    return int(summary.code);
  });
}
