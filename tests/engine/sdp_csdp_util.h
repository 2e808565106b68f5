#pragma once
// Test helper: runs Debian's csdp on an SDPA file and parses its result.

#include <array>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <string>
#include <sys/wait.h>

namespace fdtune::test {

struct CsdpResult {
  int return_code = -1;       ///< 0 solved, 1 primal infeasible, 2 dual infeasible (= LMIs infeasible), ...
  double objective = 0;       ///< "Dual objective value" (SDPA convention: min c^T x)
  double primal_objective = 0;
  std::string output;
};

inline bool csdp_available() { return std::filesystem::exists("/usr/bin/csdp"); }

inline CsdpResult run_csdp(const std::string& file) {
  CsdpResult r;
  const std::string cmd = "/usr/bin/csdp '" + file + "' 2>&1";
  FILE* pipe = popen(cmd.c_str(), "r");
  if (!pipe) return r;
  std::array<char, 4096> buf{};
  while (fgets(buf.data(), buf.size(), pipe)) r.output += buf.data();
  const int status = pclose(pipe);
  r.return_code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  auto parse = [&](const std::string& key, double& v) {
    const size_t pos = r.output.find(key);
    if (pos != std::string::npos) v = std::strtod(r.output.c_str() + pos + key.size(), nullptr);
  };
  parse("Dual objective value:", r.objective);
  parse("Primal objective value:", r.primal_objective);
  return r;
}

}  // namespace fdtune::test
