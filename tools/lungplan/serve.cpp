// `lungplan serve CONFIG`: the planning station in the browser (docs/serve.md).
#include <iostream>
#include <memory>
#include <optional>

#include "core/cli.hpp"
#include "core/progress.hpp"
#include "export/igtl.hpp"
#include "pipeline/config.hpp"
#include "serve/http.hpp"
#include "tools/lungplan/subcommand.hpp"

namespace lungplan::tool {

namespace {

struct ServeState {
  std::string config_path, igtl;
  cli::Overrides overrides;
  serve::ServeOptions options;
  bool quiet = false;
};

void add_access_options(CLI::App& cmd, serve::ServeOptions& o) {
  cmd.add_option("--host", o.host, "Address to listen on")->type_name("ADDR")->capture_default_str();
  cmd.add_option("--port", o.port, "Port (0: any free one, which the ready line gives)")
      ->check(CLI::Range(0, 65535))
      ->capture_default_str();
  cmd.add_option("--token-file", o.token_file,
                 "Ask for the token in this file (its first line) instead of a random one drawn at start")
      ->type_name("FILE");
  cmd.add_flag("--no-token", o.no_token,
               "Ask for no token (loopback only, with a warning; the Host and Origin checks still hold)");
  cmd.add_option("--allow-host", o.allowed_hosts,
                 "Also answer requests that name the station so (a DNS name it is reached by); others get 403")
      ->type_name("NAME");
  cmd.add_option("--tls-cert", o.tls_cert, "Serve HTTPS with this certificate (PEM)")->type_name("FILE");
  cmd.add_option("--tls-key", o.tls_key, "The certificate's private key (PEM)")->type_name("FILE");
}

int run_serve(const ServeState& s) {
  const auto cfg = pipeline::load_config(std::filesystem::path(s.config_path), s.overrides, true);
  const ProgressScope progress("lungplan", s.quiet);
  const auto igtl_to =
      s.igtl.empty() ? std::optional<igtlink::Endpoint>() : std::optional(igtlink::parse_endpoint(s.igtl, "--igtl"));
  for (const auto& w : serve::check_options(s.options)) std::cerr << "warning: " << w << "\n";
  serve::prepare_workspaces(cfg);
  serve::Station station(cfg);
  if (igtl_to) station.send_plans_to(igtl_to->host, igtl_to->port);
  return serve::serve(station, s.options, std::cout);
}

}  // namespace

Subcommand add_serve(CLI::App& app) {
  auto s = std::make_shared<ServeState>();
  auto* cmd = app.add_subcommand(
      "serve",
      "The planning station: runs the stages up to reach that are missing, keeps the workspace loaded and answers "
      "over HTTP: the page (slices, 3D, click a target and watch its plan come) and the API (docs/serve.md); ends "
      "with SIGINT or SIGTERM");
  cmd->add_option("config", s->config_path, "Run configuration (YAML)")->required()->type_name("CONFIG");
  add_access_options(*cmd, s->options);
  cmd->add_option("--igtl", s->igtl,
                  "Also send each plan found to this OpenIGTLink server (3D Slicer's OpenIGTLinkIF, a robot "
                  "controller), as lungplan-export --igtl does")
      ->type_name("HOST:PORT");
  cmd->add_flag("-q,--quiet", s->quiet, "No progress lines");
  cli::add_parameter_flags(*cmd, pipeline::schema(), {}, s->overrides);
  return {cmd, [s] { return run_serve(*s); }};
}

}  // namespace lungplan::tool
