#pragma once
// The machine's load average, printed with benchmark timings (which mean little on a loaded machine).
#include <cstdio>
#include <cstdlib>
#include <string>

namespace fdtune::bench {

/// "1-min 5-min 15-min" load averages, or "n/a".
inline std::string load_average() {
  double l[3] = {0, 0, 0};
  if (getloadavg(l, 3) != 3) return "n/a";
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.2f %.2f %.2f", l[0], l[1], l[2]);
  return buf;
}

}  // namespace fdtune::bench
