#include "commands.h"
#include "malloc_setup.h"

#include <cstring>
#include <iostream>
#include <string>
#include <vector>

int main(int argc, char** argv) {
  // `serve` runs for days with many clients and keeps glibc's defaults (docs/SOLVER.md, Memory).
  if (argc < 2 || std::strcmp(argv[1], "serve") != 0) fdtune::configure_malloc(argv);
  const std::vector<std::string> args(argv + 1, argv + argc);
  return fdtune::run_cli(args, std::cout, std::cerr);
}
