// The config loader: any bytes as a run config, through YAML parsing, the schema's validation and
// the cross-key checks. Usage errors are the expected outcome; anything else is a bug.
#include "core/error.hpp"
#include "fuzz/common.hpp"
#include "pipeline/config.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const auto path = lungplan::fuzz::input_file("run.yaml", data, size);
  try {
    (void)lungplan::pipeline::load_config(path, {}, false);
  } catch (const lungplan::Error& e) {
    if (e.code() != lungplan::ExitCode::usage && e.code() != lungplan::ExitCode::input) throw;
  }
  return 0;
}
