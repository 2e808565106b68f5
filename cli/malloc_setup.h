#pragma once
// Process start-up for fdtune's programs (the CLI, the benchmarks): glibc's malloc with
// transparent huge pages that keeps what it has faulted in. A paper-size design allocates and
// first-touches a few hundred MB (the solver's problem data, moment arrays and lane store, rebuilt
// every convex step); in the VMs fdtune runs on, a first touch costs ~3.5 ms per MB in 4 KB pages
// and ~1 ms per MB in fresh 2 MB pages (BENCHMARKS.md, docs/SOLVER.md). Debian 12's glibc has the
// switches, but reads GLIBC_TUNABLES only when a process starts, so the program re-executes itself
// once with them appended:
//   glibc.malloc.hugetlb=1            its heaps and large chunks advised for huge pages;
//   glibc.malloc.mmap_threshold=32 MB chunks below it come from the heaps (not fresh mmaps);
//   glibc.malloc.trim_threshold=16 GB freed heap memory stays mapped for the next step.
// The process then keeps its peak heap until it exits. FDTUNE_HUGE_PAGES=0 turns this off; a
// setting already in GLIBC_TUNABLES is kept as given.

#include <unistd.h>

#include <cstdlib>
#include <cstring>
#include <string>

namespace fdtune {

/// Call first in main(): returns only in the process that runs (at most one exec; if the exec
/// fails the program runs on with glibc's default malloc).
inline void configure_malloc(char** argv) {
  const char* off = std::getenv("FDTUNE_HUGE_PAGES");
  if (off && std::strcmp(off, "0") == 0) return;
  const char* given = std::getenv("GLIBC_TUNABLES");
  std::string value = given ? given : "";
  bool added = false;
  for (const char* t : {"glibc.malloc.hugetlb=1", "glibc.malloc.mmap_threshold=33554432",
                        "glibc.malloc.trim_threshold=17179869184"}) {
    const std::string name(t, std::strchr(t, '=') + 1);  // "glibc.malloc.x="
    if (value.find(name) != std::string::npos) continue;  // set: by the user, or by our exec
    value += value.empty() ? t : std::string(":") + t;
    added = true;
  }
  if (!added || setenv("GLIBC_TUNABLES", value.c_str(), 1) != 0) return;
  execv("/proc/self/exe", argv);
}

}  // namespace fdtune
