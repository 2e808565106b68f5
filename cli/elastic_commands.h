#pragma once
// The elastic arm's commands: `fdtune identify elastic` and the elastic branch of `fdtune measure`.

#include "options.h"

#include <iosfwd>
#include <string>
#include <vector>

namespace fdtune {

/// `fdtune identify elastic --out DIR [--quick] [--seed N] [--model MODEL] [--weight-order N] [--quiet]`.
int run_identify_command(const std::vector<std::string>& args, std::ostream& out, std::ostream& err);

/// `fdtune measure --model MODEL --grid default --out FRF [--quick] [--quiet]` with MODEL a
/// fdtune.elastic_arm/1 file: the closed-loop campaign of the elastic-joint paper.
int measure_elastic(const Parsed& a, const std::string& model, std::ostream& out, std::ostream& err);

}  // namespace fdtune
