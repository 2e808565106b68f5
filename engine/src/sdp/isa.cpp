// Instruction-set dispatch of the SDP solver (isa.h) and the public solve functions through it.
#include "isa.h"

#include "fdtune/engine/sdp/isa.h"

#include "fdtune/engine/types.h"

#include <cstdlib>
#include <string>

// The per-level objects' entry tables (isa_entry.cpp), those the build has (FDTUNE_ISA_LEVELS).
#if defined(FDTUNE_ISA_HAVE_v3)
extern "C" const fdtune::sdp::detail::IsaEntry fdtune_isa_v3;
#endif
#if defined(FDTUNE_ISA_HAVE_v4)
extern "C" const fdtune::sdp::detail::IsaEntry fdtune_isa_v4;
#endif

namespace fdtune::sdp {
namespace detail {
namespace {

#if defined(FDTUNE_ISA_NATIVE)
constexpr IsaEntry kBaseline{"native", &solve_structured, &solve_sdpa};
#else
constexpr IsaEntry kBaseline{"generic", &solve_structured, &solve_sdpa};
#endif

const char* level_name(IsaLevel level) {
  switch (level) {
    case IsaLevel::Generic: return "generic";
    case IsaLevel::V3: return "x86-64-v3";
    case IsaLevel::V4: return "x86-64-v4";
  }
  return "?";
}

}  // namespace

const IsaEntry* isa_entry(IsaLevel level) {
  switch (level) {
    case IsaLevel::Generic: return &kBaseline;
#if defined(FDTUNE_ISA_HAVE_v3)
    case IsaLevel::V3: return &fdtune_isa_v3;
#endif
#if defined(FDTUNE_ISA_HAVE_v4)
    case IsaLevel::V4: return &fdtune_isa_v4;
#endif
    default: break;
  }
  return nullptr;
}

bool cpu_supports(IsaLevel level) {
#if defined(__x86_64__) && defined(__GNUC__)
  __builtin_cpu_init();
  // (the features GCC's -march=x86-64-v3 / -v4 enable; __builtin_cpu_supports checks that the
  // operating system saves the AVX and AVX-512 registers too)
  const bool v3 = __builtin_cpu_supports("avx") && __builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma") &&
                  __builtin_cpu_supports("bmi") && __builtin_cpu_supports("bmi2") && __builtin_cpu_supports("f16c") &&
                  __builtin_cpu_supports("movbe") && __builtin_cpu_supports("popcnt");
  switch (level) {
    case IsaLevel::Generic: return true;
    case IsaLevel::V3: return v3;
    case IsaLevel::V4:
      return v3 && __builtin_cpu_supports("avx512f") && __builtin_cpu_supports("avx512dq") &&
             __builtin_cpu_supports("avx512cd") && __builtin_cpu_supports("avx512bw") && __builtin_cpu_supports("avx512vl");
  }
  return false;
#else
  return level == IsaLevel::Generic;
#endif
}

IsaLevel choose_isa(std::string_view request, bool (*supported)(IsaLevel)) {
  if (request.empty()) {
    IsaLevel best = IsaLevel::Generic;
    for (IsaLevel l : kIsaLevels)
      if (isa_entry(l) && supported(l)) best = l;
    return best;
  }
#if defined(FDTUNE_ISA_NATIVE)
  if (request == "native") return IsaLevel::Generic;
  throw_invalid("FDTUNE_ISA", "this build has one level, native (built with FDTUNE_NATIVE), got \"" +
                                  std::string(request) + "\"");
#endif
  IsaLevel level;
  if (request == "generic") level = IsaLevel::Generic;
  else if (request == "v3" || request == "x86-64-v3") level = IsaLevel::V3;
  else if (request == "v4" || request == "x86-64-v4") level = IsaLevel::V4;
  else
    throw_invalid("FDTUNE_ISA", "unknown level \"" + std::string(request) + "\" (expected generic, v3 or v4)");
  if (!isa_entry(level))
    throw_invalid("FDTUNE_ISA", std::string(level_name(level)) + " is not in this build (FDTUNE_ISA_DISPATCH, FDTUNE_ISA_LEVELS)");
  if (!supported(level))
    throw_invalid("FDTUNE_ISA", std::string(level_name(level)) + " needs instructions this CPU lacks");
  return level;
}

const IsaEntry& active_isa() {
  static const IsaEntry& chosen = *isa_entry([] {
    const char* env = std::getenv("FDTUNE_ISA");
    return choose_isa(env ? env : "");
  }());
  return chosen;
}

}  // namespace detail

const char* isa_level() { return detail::active_isa().name; }

Result solve(const FrequencyLmiProblem& problem, const Options& options, const WarmStart* warm) {
  return detail::active_isa().solve_structured(problem, options, warm);
}

Result solve(const SdpaProblem& problem, const Options& options, const WarmStart* warm) {
  return detail::active_isa().solve_sdpa(problem, options, warm);
}

}  // namespace fdtune::sdp
