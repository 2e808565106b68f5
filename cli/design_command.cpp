// fdtune design --spec SPEC --out DESIGN [--iterations N] [--export-sdpa FILE] [--header FILE]
//               [--verbose] [--log FILE]:
// a thin layer over synthesis::design (docs/DESIGN_SPEC.md, docs/CLI.md).
#include "design_progress.h"

#include "fdtune/engine/codecs.h"
#include "fdtune/engine/sdp/solver.h"
#include "fdtune/engine/synthesis/design.h"
#include "fdtune/engine/synthesis/design_json.h"
#include "fdtune/engine/synthesis/export.h"
#include "fdtune/engine/synthesis/spec.h"

#include <nlohmann/json.hpp>

#include <unistd.h>

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <ostream>
#include <stdexcept>
#include <string>
#include <vector>

namespace fdtune {

constexpr const char* kDesignHelp =
    "Usage: fdtune design --spec SPEC --out DESIGN [--iterations N] [--export-sdpa FILE] [--header FILE]\n"
    "                     [--verbose] [--log FILE]\n"
    "\n"
    "Data-driven LPV 2DoF synthesis from FRFs (docs/DESIGN_SPEC.md). SPEC is an fdtune.design_spec/1\n"
    "JSON file; its \"frf\" (and \"initial_controller.file\") are read relative to the spec's directory.\n"
    "Writes the fdtune.design/1 result to DESIGN atomically and prints status (with its meaning),\n"
    "objective, worst H-inf ratio on the measured grid and per-point stability on stdout. Progress\n"
    "goes to stderr: on a terminal one line per convex step, updated at every solver iteration, then\n"
    "the step's summary; otherwise only the summaries.\n"
    "  --iterations N      overrides iterations.max (feedback convex steps)\n"
    "  --export-sdpa FILE  writes the first feedback convex step in SDPA sparse format (e.g. for csdp)\n"
    "  --header FILE       writes the deployable C99 header (fixed-step update, LPV evaluation from sigma)\n"
    "  --verbose           the full log on stderr instead: one line per solver iteration and per stage\n"
    "  --log FILE          writes the full log to FILE as well\n"
    "Exit status 0 when a design result was written (whatever its status: see \"status\"), 2 on usage or\n"
    "input errors (the message names the spec field).\n";

namespace {
std::string one_line_text(std::string s) {
  for (char& c : s)
    if (c == '\n' || c == '\r') c = ' ';
  return s;
}

/// The result's summary on stdout: status and meaning, objectives, worst H-inf ratio, per-point
/// stability, one line per convex step.
void print_result(std::ostream& out, const synthesis::DesignResult& result, bool header_requested) {
  const bool have_controller = result.feedback.D1.size() > 0;
  char line[256];
  out << "status: " << synthesis::to_string(result.status) << " (" << synthesis::meaning(result.status) << ")\n";
  if (!result.message.empty()) out << "message: " << one_line_text(result.message) << "\n";
  if (!std::isnan(result.min_gamma)) {
    std::snprintf(line, sizeof line, "smallest gamma: %.6g\n", result.min_gamma);
    out << line;
  }
  if (have_controller) {
    std::snprintf(line, sizeof line, "objective: %.8g (initial %.8g)\n", result.objective, result.initial_objective);
    out << line;
    if (result.feedforward) {
      std::snprintf(line, sizeof line, "feedforward objective: %.8g\n", result.feedforward_objective);
      out << line;
    }
    std::snprintf(line, sizeof line, "worst H-inf ratio on the measured grid: %.5f (%s)\n", result.worst_hinf_check,
                  result.worst_hinf_where.c_str());
    out << line;
    const synthesis::CertificationReport& c = result.certification;
    if (c.enabled) {
      std::snprintf(line, sizeof line, "certification: %s, worst ratio %.8f (%s %s/%s at %.6g rad/s), %d round(s), %d sample(s) added\n",
                    c.certified ? "certified" : "NOT certified", c.worst_ratio, c.stage.c_str(), c.point.c_str(), c.channel.c_str(),
                    c.frequency_rad_s, c.rounds, static_cast<int>(c.added_frequencies.size()));
      out << line;
    }
    for (const auto& p : result.points) out << "point " << p.name << ": " << (p.stable ? "stable" : "UNSTABLE") << "\n";
  }
  for (const auto& s : result.history) {
    std::snprintf(line, sizeof line, "%s step %d: %s%s, objective %.8g, %d certification round(s), %.3f s%s\n", s.stage.c_str(), s.step,
                  sdp::to_string(s.solver_status).c_str(), s.near_optimal ? " (near optimal)" : "", s.objective, s.certify_rounds, s.time_s,
                  s.accepted ? "" : " (rejected)");
    out << line;
  }
  if (header_requested && !have_controller) out << "header: not written (no controller)\n";
  std::snprintf(line, sizeof line, "time: %.3f s\n", result.total_time_s);
  out << line;
}
}  // namespace

/// Runs `fdtune design <args...>`; see kDesignHelp.
int run_design_command(const std::vector<std::string>& args, std::ostream& out, std::ostream& err) {
  auto usage = [&](const std::string& msg) {
    err << "fdtune: design: " << one_line_text(msg) << "\n";
    return 2;
  };
  std::string spec_path, out_path, sdpa_path, header_path, log_path;
  int iterations = 0;
  bool verbose = false;
  for (size_t i = 0; i < args.size(); ++i) {
    const std::string& a = args[i];
    if (a == "--help" || a == "-h") {
      out << kDesignHelp;
      return 0;
    }
    auto value = [&](std::string& dst) {
      if (i + 1 >= args.size()) throw std::invalid_argument(a + ": missing value");
      if (!dst.empty()) throw std::invalid_argument(a + ": given twice");
      dst = args[++i];
      if (dst.empty()) throw std::invalid_argument(a + ": empty value");
    };
    try {
      if (a == "--spec") value(spec_path);
      else if (a == "--out") value(out_path);
      else if (a == "--export-sdpa") value(sdpa_path);
      else if (a == "--header") value(header_path);
      else if (a == "--log") value(log_path);
      else if (a == "--verbose") verbose = true;
      else if (a == "--iterations") {
        std::string v;
        value(v);
        size_t used = 0;
        try {
          iterations = std::stoi(v, &used);
        } catch (const std::exception&) {
          used = 0;
        }
        if (used != v.size() || iterations < 1) throw std::invalid_argument("--iterations: expected a positive integer, got '" + v + "'");
      } else if (!a.empty() && a[0] == '-') {
        throw std::invalid_argument("unknown option " + a);
      } else {
        throw std::invalid_argument("unexpected argument '" + a + "'");
      }
    } catch (const std::invalid_argument& e) {
      return usage(e.what());
    }
  }
  if (spec_path.empty()) return usage("missing --spec SPEC");
  if (out_path.empty()) return usage("missing --out DESIGN");

  std::ofstream log_file;
  if (!log_path.empty()) {
    log_file.open(log_path);
    if (!log_file) return usage("--log: cannot write '" + log_path + "'");
  }
  // A terminal gets the redrawn progress line: stderr is the process's and a terminal.
  const bool terminal = &err == &std::cerr && isatty(STDERR_FILENO) == 1;
  using Mode = DesignProgressPrinter::Mode;
  DesignProgressPrinter printer(err, verbose ? Mode::Verbose : terminal ? Mode::Terminal : Mode::Plain, log_path.empty() ? nullptr : &log_file);
  synthesis::DesignResult result;
  try {
    const nlohmann::json j = parse_json(read_file(spec_path), spec_path);
    const std::filesystem::path base = std::filesystem::path(spec_path).parent_path();
    std::filesystem::path frf_path = synthesis::spec_frf_path(j);
    if (frf_path.is_relative() && !base.empty()) frf_path = base / frf_path;
    FrequencyResponseSet frf;
    try {
      frf = read_frf_file(frf_path.string());
    } catch (const std::exception& e) {
      throw std::invalid_argument(std::string("frf: ") + e.what());
    }
    const synthesis::DesignSpec spec = synthesis::parse_design_spec(j, frf.sample_time, base.string());
    synthesis::DesignOptions opt;
    opt.max_iterations = iterations;
    if (!sdpa_path.empty())
      opt.first_step = [&](const sdp::FrequencyLmiProblem& step) { write_file_atomic(sdpa_path, synthesis::sdpa_text(step)); };
    opt.progress = [&](const synthesis::DesignProgress& p) { printer(p); };
    result = synthesis::design(frf, spec, opt);
    printer.finish();
  } catch (const std::invalid_argument& e) {
    printer.finish();
    return usage(e.what());
  } catch (const std::runtime_error& e) {  // unreadable files
    printer.finish();
    return usage(e.what());
  }
  try {
    write_file_atomic(out_path, dump_json_checked(synthesis::to_json(result), 1) + "\n");
  } catch (const std::exception& e) {
    return usage(std::string("--out: ") + e.what());
  }
  const bool have_controller = result.feedback.D1.size() > 0;
  if (!header_path.empty() && have_controller) {
    try {
      write_file_atomic(header_path, synthesis::c_header(result, "fdtune_ctrl"));
    } catch (const std::exception& e) {
      return usage(std::string("--header: ") + e.what());
    }
  }
  print_result(out, result, !header_path.empty());
  return 0;
}

}  // namespace fdtune
