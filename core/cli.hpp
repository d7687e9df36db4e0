#pragma once
// The shell of every executable: error reporting with context, documented exit codes, and
// command-line flags generated from the parameter declarations.
#include <functional>
#include <map>
#include <string>
#include <vector>

#include <CLI/CLI.hpp>

#include "core/config.hpp"

namespace lungplan::cli {

// Runs body and turns what escapes it into a message on stderr and an exit code:
// lungplan::Error -> its code; CLI11 parse errors -> 2 (--help -> 0); anything else -> 1.
int run_main(const std::string& tool, const std::function<int()>& body);

// Parses the command line; --help prints and ends the program with 0, a parse error prints
// CLI11's message and ends it with 2 (through run_main).
void parse(CLI::App& app, int argc, char** argv);

// Flags given on the command line, by parameter key, as text to be parsed by the schema.
using Overrides = std::map<std::string, std::string>;

// Adds one option per declared parameter that has a flag and belongs to one of `stages`
// (all stages when empty). Help text shows type, unit, default and range.
void add_parameter_flags(CLI::App& app, const config::SpecTable& table, const std::vector<std::string>& stages,
                         Overrides& overrides);

// Formats a CLI11 app the same way for every tool.
void configure_app(CLI::App& app);

}  // namespace lungplan::cli
