#pragma once
// The instruction set the SDP solvers run at (docs/SOLVER.md, "Instruction-set dispatch").

namespace fdtune::sdp {

/// The instruction-set level the solvers run at in this process: "generic" (baseline x86-64),
/// "x86-64-v3" (AVX2, FMA), "x86-64-v4" (AVX-512), or "native" in a build with FDTUNE_NATIVE.
/// The highest level the CPU supports, unless the environment variable FDTUNE_ISA names one
/// (generic, v3, v4). Throws std::invalid_argument ("FDTUNE_ISA: ...") when FDTUNE_ISA names an
/// unknown level or one the build or the CPU lacks; the solve functions then throw the same.
const char* isa_level();

}  // namespace fdtune::sdp
