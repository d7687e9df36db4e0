// lungplan: the pipeline driver and its companions, one subcommand per file beside this one
// (subcommand.hpp): `run CONFIG` runs every stage whose settings or inputs changed and skips the
// rest; `status CONFIG` says which artifacts are fresh, stale or missing; `stages` lists the
// stages; `provenance FILE...` prints each artifact's origin; `adopt FILE...` keeps artifacts
// edited by hand; `cohort`, `igtl-serve` and `serve` plan a cohort, answer OpenIGTLink and run
// the planning station.
#include <array>
#include <vector>

#include "core/cli.hpp"
#include "tools/lungplan/subcommand.hpp"

using namespace lungplan;

int main(int argc, char** argv) {
  return cli::run_main("lungplan", [&] {
    CLI::App app{
        "lungplan: scan-to-plan pipeline for a three-stage steerable-needle lung robot.\n"
        "Exit codes: 0 success, 1 an environment failure (a port in use, a full disk), 2 usage or config error, 3 "
        "unusable input data, 4 no plan found, 5 (cohort) a workflow job failed; serve and igtl-serve end with 130 "
        "or 143 on SIGINT or SIGTERM."};
    cli::configure_app(app);
    app.require_subcommand(1);
    constexpr std::array adders = {
        &tool::add_run,        &tool::add_status, &tool::add_stages, &tool::add_config_reference,
        &tool::add_provenance, &tool::add_adopt,  &tool::add_cohort, &tool::add_igtl_serve,
        &tool::add_serve};
    std::vector<tool::Subcommand> subcommands;
    for (const auto add : adders) subcommands.push_back(add(app));
    cli::parse(app, argc, argv);
    for (const auto& s : subcommands)
      if (s.app->parsed()) return s.run();
    return 2;  // unreachable: CLI11 requires one subcommand
  });
}
