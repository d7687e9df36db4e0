// The plan-file reader: any bytes as a plan file, through JSON parsing and Plan::from_json, and a
// plan read back is written and read again. Input errors are the expected outcome; anything else
// is a bug.
#include "core/error.hpp"
#include "fuzz/common.hpp"
#include "planner/plan.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const auto path = lungplan::fuzz::input_file("plan.json", data, size);
  try {
    const auto plan = lungplan::planner::Plan::read(path);
    (void)plan.needle_length();
    (void)plan.tube_length();
    const auto again = lungplan::planner::Plan::from_json(plan.to_json(lungplan::RobotSettings{}), "round trip");
    (void)again;
  } catch (const lungplan::Error& e) {
    if (e.code() != lungplan::ExitCode::input) throw;
  }
  return 0;
}
