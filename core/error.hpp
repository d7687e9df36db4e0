#pragma once
// Errors with an exit code and a chain of context (what was being done, on which file).
// Expected planning outcomes (no plan found) are statuses, not errors; see planner/.
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

namespace lungplan {

// Exit codes fixed by docs/interfaces.md.
enum class ExitCode : int {
  ok = 0,
  internal = 1,  // a bug or an environment failure (disk full, ...)
  usage = 2,     // bad command line or config
  input = 3,     // unusable input data
  no_plan = 4,   // the planner ran correctly but found no plan in its time
};

// A number as messages give it: four significant digits ("48.62", "0.0015", "1.2e+05").
std::string message_number(double v);

class Error : public std::runtime_error {
 public:
  Error(ExitCode code, const std::string& message) : std::runtime_error(message), code_(code) {}
  ExitCode code() const { return code_; }
  // Context lines, innermost first ("while reading CT 'x.nii.gz'").
  const std::vector<std::string>& context() const { return context_; }
  Error& add_context(std::string what) {
    context_.push_back(std::move(what));
    return *this;
  }
  std::string full_message() const;

 private:
  ExitCode code_;
  std::vector<std::string> context_;
};

// A write that failed for want of room (ENOSPC, EDQUOT): an input error (exit 3) like any file that
// cannot be written, told apart so that lungplan serve answers it with 507.
class NoSpace : public Error {
 public:
  explicit NoSpace(const std::string& message) : Error(ExitCode::input, message) {}
};

// `path` could not be written, `err` the errno of the failed call: NoSpace when the disk is full,
// an input error naming the cause otherwise.
[[noreturn]] void throw_write_failed(const std::string& path, int err);

[[noreturn]] inline void throw_usage(const std::string& message) { throw Error(ExitCode::usage, message); }
[[noreturn]] inline void throw_input(const std::string& message) { throw Error(ExitCode::input, message); }
[[noreturn]] inline void throw_internal(const std::string& message) { throw Error(ExitCode::internal, message); }

// Runs fn; an Error escaping it gets `what` appended to its context.
template <class Fn>
decltype(auto) with_context(const std::string& what, Fn&& fn) {
  try {
    return fn();
  } catch (Error& e) {
    e.add_context(what);
    throw;
  }
}

}  // namespace lungplan
