#pragma once
// The fdtune command line as a library function, so that tests can run it in-process.

#include <iosfwd>
#include <string>
#include <vector>

namespace fdtune {

/// Runs `fdtune <args...>` (args exclude the program name), writing results to `out` and
/// diagnostics to `err`. Returns the exit status: 0 success; 2 usage or input error (one line
/// "fdtune: <command>: <problem>" on `err`); 1 unexpected internal error.
int run_cli(const std::vector<std::string>& args, std::ostream& out, std::ostream& err);

}  // namespace fdtune
