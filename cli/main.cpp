#include "commands.h"
#include "malloc_setup.h"

#include <iostream>
#include <string>
#include <vector>

int main(int argc, char** argv) {
  fdtune::configure_malloc(argv);
  const std::vector<std::string> args(argv + 1, argv + argc);
  return fdtune::run_cli(args, std::cout, std::cerr);
}
