#pragma once
// Internal: run-time choice of the instruction set the SDP solver runs at. The solver's files
// (the interior-point core, the structured mode's blocks, kernels and maps, the generic mode's
// problem) are compiled once per level: for baseline x86-64 into the engine itself, and for
// each level of FDTUNE_ISA_LEVELS (x86-64-v4, AVX-512; x86-64-v3, AVX2 + FMA) into one
// relocatable object whose symbols are all local except its entry table (IsaEntry). The public
// solve functions call the entry of the level chosen once per process (active_isa). See
// docs/SOLVER.md, "Instruction-set dispatch".

#include "fdtune/engine/sdp/frequency_lmi.h"
#include "fdtune/engine/sdp/problem.h"
#include "fdtune/engine/sdp/solver.h"

#include <string_view>

namespace fdtune::sdp::detail {

/// The solver's entry points as compiled for one level.
struct IsaEntry {
  const char* name;  ///< "generic", "x86-64-v3", "x86-64-v4" or "native" (a -march=native build)
  Result (*solve_structured)(const FrequencyLmiProblem&, const Options&, const WarmStart*);
  Result (*solve_sdpa)(const SdpaProblem&, const Options&, const WarmStart*);
};

/// The solves themselves (frequency_lmi.cpp, problem.cpp), compiled at every level.
Result solve_structured(const FrequencyLmiProblem& p, const Options& options, const WarmStart* warm);
Result solve_sdpa(const SdpaProblem& p, const Options& options, const WarmStart* warm);

enum class IsaLevel { Generic, V3, V4 };
constexpr IsaLevel kIsaLevels[] = {IsaLevel::Generic, IsaLevel::V3, IsaLevel::V4};

/// The level's entry in this build; nullptr when the build has no copy for it (a -march=native
/// build has one level, its own, returned for Generic).
const IsaEntry* isa_entry(IsaLevel level);
/// Whether this CPU (and its operating system) runs the level's instructions.
bool cpu_supports(IsaLevel level);
/// The level to run: the highest one this build has and the CPU supports, or the one `request`
/// names (the FDTUNE_ISA environment variable: "generic", "v3"/"x86-64-v3", "v4"/"x86-64-v4";
/// "native" in a -march=native build; empty: the highest). Throws std::invalid_argument ("FDTUNE_ISA: ...") for an unknown name, a
/// level this build lacks or one the CPU lacks (`supported` tells; cpu_supports by default).
IsaLevel choose_isa(std::string_view request, bool (*supported)(IsaLevel) = cpu_supports);
/// The entry chosen once per process from FDTUNE_ISA (choose_isa); throws as choose_isa does.
const IsaEntry& active_isa();

}  // namespace fdtune::sdp::detail
