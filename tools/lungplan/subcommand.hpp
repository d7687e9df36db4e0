#pragma once
// The subcommands of `lungplan`, one file each (tools/lungplan/<name>.cpp). Each file's add_*
// function adds its subcommand to the app, binding the options to state the returned runner owns,
// and returns the subcommand with what runs it; main.cpp lists them, parses and runs the one given.
// A new subcommand is a new file here, one line in main.cpp's list and one in CMakeLists.txt.
#include <functional>

#include <CLI/CLI.hpp>

namespace lungplan::tool {

struct Subcommand {
  CLI::App* app = nullptr;
  std::function<int()> run;  // its exit code (errors are thrown, as lungplan::Error)
};

Subcommand add_run(CLI::App& app);
Subcommand add_status(CLI::App& app);
Subcommand add_stages(CLI::App& app);
Subcommand add_config_reference(CLI::App& app);
Subcommand add_provenance(CLI::App& app);
Subcommand add_adopt(CLI::App& app);
Subcommand add_cohort(CLI::App& app);
Subcommand add_igtl_serve(CLI::App& app);
Subcommand add_serve(CLI::App& app);

}  // namespace lungplan::tool
