#include "commands.h"
#include "huge_pages.h"

#include <iostream>
#include <string>
#include <vector>

int main(int argc, char** argv) {
  fdtune::use_huge_page_malloc(argv);
  const std::vector<std::string> args(argv + 1, argv + argc);
  return fdtune::run_cli(args, std::cout, std::cerr);
}
