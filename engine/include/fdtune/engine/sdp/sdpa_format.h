#pragma once
// SDPA sparse format (.dat-s): read and write.

#include "fdtune/engine/sdp/problem.h"

#include <iosfwd>
#include <string>

namespace fdtune::sdp {

/// Parses SDPA sparse text ("..." / '*' comment lines, separators , ( ) { } allowed).
/// A comment line "* objective offset: V" sets SdpaProblem::objective_offset.
/// Throws std::invalid_argument naming the line and the field on malformed input.
SdpaProblem read_sdpa(std::istream& in, const std::string& source = "sdpa");
SdpaProblem read_sdpa_file(const std::string& path);

/// Writes SDPA sparse text with %.17g numbers; `comment` lines are prefixed with '*'.
void write_sdpa(std::ostream& out, const SdpaProblem& problem, const std::string& comment = "");
void write_sdpa_file(const std::string& path, const SdpaProblem& problem, const std::string& comment = "");

}  // namespace fdtune::sdp
