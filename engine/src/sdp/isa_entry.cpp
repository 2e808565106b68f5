// The entry table of one instruction-set level's copy of the solver (compiled only into the
// per-level objects, with FDTUNE_ISA_SYMBOL and FDTUNE_ISA_NAME set by engine/CMakeLists.txt).
#include "isa.h"

// (isa_eigen.h, included first: the baseline's Eigen packets, layout and allocation)
static_assert(EIGEN_MAX_STATIC_ALIGN_BYTES == 16 && EIGEN_MAX_ALIGN_BYTES == 16 && EIGEN_DEFAULT_ALIGN_BYTES == 16);
static_assert(EIGEN_MALLOC_ALREADY_ALIGNED, "Eigen allocates with malloc, as in the baseline build");
#if defined(EIGEN_VECTORIZE_AVX) || defined(EIGEN_VECTORIZE_AVX512)
#error "Eigen vectorizes with AVX in a per-level copy (isa_eigen.h)"
#endif

// (C linkage: the one symbol the level's object keeps global, found by name.)
extern "C" const fdtune::sdp::detail::IsaEntry FDTUNE_ISA_SYMBOL = {
    FDTUNE_ISA_NAME, &fdtune::sdp::detail::solve_structured, &fdtune::sdp::detail::solve_sdpa};
