#pragma once
// run_cli in-process with its status and both streams captured (the CLI tests' common helper).
#include "commands.h"

#include <sstream>
#include <string>
#include <vector>

namespace fdtune {

struct Result {
  int code = -1;
  std::string out, err;
};

inline Result RunCli(const std::vector<std::string>& args) {
  std::ostringstream out, err;
  Result r;
  r.code = run_cli(args, out, err);
  r.out = out.str();
  r.err = err.str();
  return r;
}

}  // namespace fdtune
