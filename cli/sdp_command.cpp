// fdtune sdp solve FILE.dat-s [--json] [--threads N] [--iterates]: the generic block-angular interior-point
// mode on any SDPA sparse file. Wire in from run_cli: `if (args[0] == "sdp") return
// fdtune::run_sdp_command({args.begin() + 1, args.end()}, out, err);`
#include "fdtune/engine/sdp/problem.h"
#include "fdtune/engine/sdp/sdpa_format.h"

#include <nlohmann/json.hpp>

#include <cmath>
#include <cstdio>
#include <ostream>
#include <stdexcept>
#include <string>
#include <vector>

namespace fdtune {

constexpr const char* kSdpHelp =
    "Usage: fdtune sdp solve FILE.dat-s [--json] [--threads N] [--iterates]\n"
    "\n"
    "Solves an SDP in SDPA sparse format (minimise c^T x s.t. sum_i x_i F_i - F_0 >= 0) with the\n"
    "interior-point core in generic block-angular mode (variables occurring in a single block are\n"
    "eliminated per block). Prints status, objective (SDPA sign convention), dual objective,\n"
    "relative gap, residuals, iterations and wall time; --json prints them as a JSON object.\n"
    "--iterates prints every iteration first (objectives, residuals, gap, mu, step lengths; %.17g).\n";

/// Runs `fdtune sdp <args...>`; returns 0 when a result was computed (whatever its status),
/// 2 on usage or input errors ("fdtune: sdp: <problem>" on err).
int run_sdp_command(const std::vector<std::string>& args, std::ostream& out, std::ostream& err) {
  auto usage = [&](const std::string& msg) {
    err << "fdtune: sdp: " << msg << "\n";
    return 2;
  };
  if (args.empty() || args[0] == "--help" || args[0] == "-h") {
    out << kSdpHelp;
    return args.empty() ? 2 : 0;
  }
  if (args[0] != "solve") return usage("unknown subcommand '" + args[0] + "' (expected 'solve')");
  std::string file;
  bool json = false;
  sdp::Options options;
  for (size_t i = 1; i < args.size(); ++i) {
    if (args[i] == "--json") {
      json = true;
    } else if (args[i] == "--iterates") {
      options.progress = [&out](const sdp::IterationInfo& it) {
        char line[512];
        std::snprintf(line, sizeof line, "it %d p %.17g d %.17g pres %.17g dres %.17g gap %.17g mu %.17g ap %.17g ad %.17g\n",
                      it.iteration, it.primal_objective, it.dual_objective, it.primal_residual, it.dual_residual, it.gap,
                      it.mu, it.step_primal, it.step_dual);
        out << line;
      };
    } else if (args[i] == "--help") {
      out << kSdpHelp;
      return 0;
    } else if (args[i] == "--threads") {
      if (i + 1 >= args.size()) return usage("--threads needs a value");
      try {
        size_t used = 0;
        options.threads = std::stoi(args[++i], &used);
        if (used != args[i].size() || options.threads < 1) throw std::invalid_argument("");
      } catch (const std::exception&) {
        return usage("--threads: expected a positive integer, got '" + args[i] + "'");
      }
    } else if (!args[i].empty() && args[i][0] == '-') {
      return usage("unknown option '" + args[i] + "'");
    } else if (file.empty()) {
      file = args[i];
    } else {
      return usage("more than one input file ('" + file + "', '" + args[i] + "')");
    }
  }
  if (file.empty()) return usage("missing FILE.dat-s");
  sdp::Result r;
  sdp::SdpaProblem p;
  try {
    p = sdp::read_sdpa_file(file);
    r = sdp::solve(p, options);
  } catch (const std::invalid_argument& e) {
    return usage(e.what());
  }
  if (json) {
    nlohmann::json j;
    j["status"] = sdp::to_string(r.status);
    j["objective"] = r.objective;
    j["dual_objective"] = r.dual_objective;
    j["gap"] = r.gap;
    j["primal_residual"] = r.primal_residual;
    j["dual_residual"] = r.dual_residual;
    j["iterations"] = r.iterations;
    j["wall_time_s"] = r.wall_time_s;
    j["variables"] = p.num_variables;
    j["blocks"] = p.block_sizes.size();
    j["x"] = std::vector<double>(r.x.data(), r.x.data() + r.x.size());
    if (!r.message.empty()) j["message"] = r.message;
    out << j.dump(2) << "\n";
  } else {
    char line[256];
    out << "status: " << sdp::to_string(r.status) << "\n";
    std::snprintf(line, sizeof line, "objective: %.12g\ndual objective: %.12g\ngap: %.3g\n", r.objective,
                  r.dual_objective, r.gap);
    out << line;
    std::snprintf(line, sizeof line, "residuals: primal %.3g, dual %.3g\niterations: %d\ntime: %.3f s\n",
                  r.primal_residual, r.dual_residual, r.iterations, r.wall_time_s);
    out << line;
    if (!r.message.empty()) out << "message: " << r.message << "\n";
  }
  return 0;
}

}  // namespace fdtune
