#pragma once
// Process start-up for fdtune's programs (the CLI, the benchmarks): glibc's malloc tuned in
// process (mallopt), nothing a long-running process (the server) cannot live with:
//   M_MMAP_THRESHOLD = 32 MB  chunks below it come from the heaps, whose pages a design's next
//                             convex step reuses, rather than from fresh mappings faulted in page
//                             by page every step (a paper-size step's problem data and moment
//                             arrays are a few hundred MB);
//   M_TRIM_THRESHOLD = 256 MB free memory at the top of a heap beyond it goes back to the system,
//                             so a process does not keep its peak heap until it exits.
// The solver's own large buffers (the lane store, the kernels' constant data) are advised for
// transparent huge pages where they are allocated (MADV_HUGEPAGE, engine/src/sdp/lane_buffer.cpp)
// and recycled between solves. FDTUNE_MALLOC=default keeps glibc's defaults.

#include <malloc.h>

#include <cstdlib>
#include <cstring>

namespace fdtune {

/// Call first in main() (argv unused: kept for the programs' start-up code).
inline void configure_malloc(char** /*argv*/ = nullptr) {
  const char* mode = std::getenv("FDTUNE_MALLOC");
  if (mode && std::strcmp(mode, "default") == 0) return;
  mallopt(M_MMAP_THRESHOLD, 32 << 20);
  mallopt(M_TRIM_THRESHOLD, 256 << 20);
}

}  // namespace fdtune
