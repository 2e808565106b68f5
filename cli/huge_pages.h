#pragma once
// Process start-up for fdtune's programs (the CLI, the benchmarks): glibc's malloc with
// transparent huge pages. A paper-size design allocates and first-touches a few hundred MB (the
// solver's problem data, moment arrays and lane store, rebuilt every convex step); in the VMs
// fdtune runs on, a first touch costs ~3.5 ms per MB in 4 KB pages and ~1 ms per MB in 2 MB pages
// (BENCHMARKS.md). Debian 12's glibc has the switch (`glibc.malloc.hugetlb=1`: madvise its heaps
// and large chunks for huge pages) but reads GLIBC_TUNABLES only when a process starts, so the
// program re-executes itself once with it set. FDTUNE_HUGE_PAGES=0 turns this off; an explicit
// glibc.malloc.hugetlb in GLIBC_TUNABLES is kept as given.

#include <unistd.h>

#include <cstdlib>
#include <cstring>
#include <string>

namespace fdtune {

/// Call first in main(): returns only in the process that runs (at most one exec; if the exec
/// fails the program runs on with glibc's default malloc).
inline void use_huge_page_malloc(char** argv) {
  const char* off = std::getenv("FDTUNE_HUGE_PAGES");
  if (off && std::strcmp(off, "0") == 0) return;
  const char* tunables = std::getenv("GLIBC_TUNABLES");
  if (tunables && std::strstr(tunables, "glibc.malloc.hugetlb")) return;  // set: by the user, or by our exec
  const std::string value =
      tunables && *tunables ? std::string(tunables) + ":glibc.malloc.hugetlb=1" : std::string("glibc.malloc.hugetlb=1");
  if (setenv("GLIBC_TUNABLES", value.c_str(), 1) != 0) return;
  execv("/proc/self/exe", argv);
}

}  // namespace fdtune
