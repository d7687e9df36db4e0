#include "core/cli.hpp"

#include <signal.h>
#include <unistd.h>

#include <algorithm>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <iostream>
#include <memory>
#include <new>

#include "core/error.hpp"
#include "core/fs.hpp"

namespace lungplan::cli {

namespace {
struct ExitRequest {
  int code;
};
}  // namespace

void parse(CLI::App& app, int argc, char** argv) {
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    const int rc = app.exit(e);
    throw ExitRequest{rc == 0 ? 0 : int(ExitCode::usage)};
  }
}

namespace {

char g_tool[64] = "lungplan";

// SIGINT and SIGTERM: remove the temporary files of the writes in flight, say what was
// interrupted, and exit 128 + the signal. The stage's manifest was removed when it started, so
// the interrupted stage reads as missing and reruns; the workspace lock goes with the process.
extern "C" void on_interrupt(int sig) {
  fs::remove_live_temps_signal_safe();
  const auto put = [](const char* text) {
    std::size_t n = 0;
    while (text[n]) ++n;
    if (::write(2, text, n) < 0) {
      // Nothing more can be said.
    }
  };
  put("\n");
  put(g_tool);
  put(": interrupted by ");
  put(sig == SIGINT ? "SIGINT" : "SIGTERM");
  put(" during ");
  put(fs::activity_signal_safe());
  put("; its temporary files are removed and it will run again next time\n");
  ::_exit(128 + sig);
}

void install_interrupt_handlers(const std::string& tool) {
  const std::size_t n = std::min(tool.size(), sizeof g_tool - 1);
  std::memcpy(g_tool, tool.data(), n);
  g_tool[n] = 0;
  struct sigaction sa {};
  sa.sa_handler = on_interrupt;
  sigemptyset(&sa.sa_mask);
  sigaction(SIGINT, &sa, nullptr);
  sigaction(SIGTERM, &sa, nullptr);
}

}  // namespace

int run_main(const std::string& tool, const std::function<int()>& body) {
  install_interrupt_handlers(tool);
  try {
    return body();
  } catch (const ExitRequest& e) {
    return e.code;
  } catch (const CLI::ParseError& e) {
    if (e.get_exit_code() == 0) return 0;
    std::cerr << tool << ": error: " << e.what() << "\n  (run '" << tool << " --help' for the options)\n";
    return int(ExitCode::usage);
  } catch (const Error& e) {
    std::cerr << tool << ": error: " << e.full_message() << "\n";
    return int(e.code());
  } catch (const std::bad_alloc&) {
    std::cerr << tool << ": error: out of memory during " << fs::activity_signal_safe()
              << " (the input is larger than this machine's memory allows)\n";
    return int(ExitCode::input);
  } catch (const std::filesystem::filesystem_error& e) {
    std::cerr << tool << ": error: during " << fs::activity_signal_safe() << ": " << e.what() << "\n";
    return int(ExitCode::input);
  } catch (const YAML::Exception& e) {
    std::cerr << tool << ": error: " << e.what() << "\n";
    return int(ExitCode::usage);
  } catch (const std::exception& e) {
    std::cerr << tool << ": internal error: " << e.what() << "\n";
    return int(ExitCode::internal);
  }
}

void add_parameter_flags(CLI::App& app, const config::SpecTable& table, const std::vector<std::string>& stages,
                         Overrides& overrides) {
  for (const auto& spec : table.specs()) {
    if (spec.flag.empty()) continue;
    const bool wanted = stages.empty() || spec.stages.empty() ||
                        std::any_of(spec.stages.begin(), spec.stages.end(), [&](const auto& s) {
                          return std::find(stages.begin(), stages.end(), s) != stages.end();
                        });
    if (!wanted || app.get_option_no_throw("--" + spec.flag)) continue;
    const std::string help = spec.help + " (" + spec.key + "; " + config::describe(spec) + ")";
    const std::string key = spec.key;
    if (spec.kind == config::Kind::boolean) {
      // --first-only, or --first-only=false
      app.add_flag_function(
          "--" + spec.flag, [&overrides, key](std::int64_t count) { overrides[key] = count > 0 ? "true" : "false"; },
          help);
    } else {
      auto* opt = app.add_option_function<std::string>(
          "--" + spec.flag, [&overrides, key](const std::string& v) { overrides[key] = v; }, help);
      opt->type_name(spec.kind == config::Kind::vec3 ? "X,Y,Z" : spec.kind == config::Kind::path ? "PATH" : "VALUE");
    }
  }
}

void configure_app(CLI::App& app) {
  app.set_help_flag("-h,--help", "Print this help and exit");
  app.get_formatter()->column_width(34);
}

}  // namespace lungplan::cli
