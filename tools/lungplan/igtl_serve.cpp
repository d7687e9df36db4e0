// `lungplan igtl-serve --workspace W`: answers OpenIGTLink queries for a workspace's plans.
#include <filesystem>
#include <iostream>
#include <memory>

#include "core/error.hpp"
#include "export/igtl.hpp"
#include "pipeline/workspace.hpp"
#include "serve/access.hpp"
#include "tools/lungplan/subcommand.hpp"

namespace lungplan::tool {

Subcommand add_igtl_serve(CLI::App& app) {
  struct State {
    std::string workspace;
    igtlink::ServeOptions options;
  };
  auto s = std::make_shared<State>();
  auto* cmd = app.add_subcommand(
      "igtl-serve",
      "Answer OpenIGTLink queries (GET_POINT, GET_TRAJ, GET_POLYDATA, GET_TRANS) for a workspace's plans, as 3D "
      "Slicer's OpenIGTLinkIF and robot controllers ask them (docs/export.md); ends with SIGINT or SIGTERM");
  auto& o = s->options;
  cmd->add_option("--workspace", s->workspace, "Workspace with plans")->required()->type_name("W");
  cmd->add_option("--host", o.host, "Address to listen on")->type_name("ADDR")->capture_default_str();
  cmd->add_option("--port", o.port, "Port (0: any free one, which the ready line gives)")
      ->check(CLI::Range(0, 65535))
      ->capture_default_str();
  cmd->add_option("--max-clients", o.max_clients, "Clients served at once; one more is closed at once")
      ->check(CLI::Range(1, 256))
      ->capture_default_str();
  cmd->add_option("--allow-peer", o.allowed_peers,
                  "Serve only clients from these IPv4 addresses (any other is closed and logged)")
      ->type_name("ADDR")
      ->check(CLI::ValidIPV4);
  return {cmd, [s] {
            if (!std::filesystem::is_directory(s->workspace)) throw_input("no workspace at '" + s->workspace + "'");
            if (!serve::is_loopback(s->options.host) && s->options.allowed_peers.empty())
              std::cerr << "warning: igtl-serve on " << s->options.host
                        << " with no --allow-peer: any machine that reaches it reads the plans (OpenIGTLink has no "
                           "authentication)\n";
            const igtlink::Catalogue catalogue{Workspace(s->workspace)};
            igtlink::serve(catalogue, s->options, std::cout);
            return 0;
          }};
}

}  // namespace lungplan::tool
