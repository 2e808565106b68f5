// Benchmarks of the LPV 2DoF design. Prints Markdown tables for BENCHMARKS.md.
// Usage: bench_design [paper [ITERATIONS [FREQUENCIES]]] [warm]   (default: paper 5 500, then warm)
//   paper: a whole design (feedback iterations + one feedforward step) on the parametric plant
//          family at the paper's size: 15 operating points, 3x3, order 18 (6 per output), LPV
//          degree 1, H2 on T_yd + H-inf on T_yv, feedforward H2 on T_eyd + H-inf on T_yyd; on the
//          measured grid, then on a 120-point log grid (with the resonance neighbourhoods), each
//          with the certification of the H-inf bounds on the measured grid on and off.
//   warm:  3 operating points x 200 frequencies, order 6 (2 per output): design, change one
//          weight (T_yv bound gain 2 -> 2.2), re-solve one feedback step from the warm start.
#include "malloc_setup.h"
#include "load_average.h"
#include "fdtune/engine/sdp/isa.h"
#include "fdtune/engine/synthesis/design.h"
#include "fdtune/testing/plant_family.h"
#include "fdtune/engine/synthesis/spec.h"

#include <nlohmann/json.hpp>

#include <chrono>
#include <cstdio>
#include <algorithm>
#include <cctype>
#include <cstdlib>
#include <string>
#include <vector>

using namespace fdtune;
using namespace fdtune::synthesis;
using nlohmann::json;

namespace {

using fdtune::bench::load_average;

double now() { return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count(); }

/// grid: {"type": "measured"} unless given.
json spec_json(int order, int iterations, bool feedforward, double tv_gain, json grid = {{"type", "measured"}}) {
  json j = {{"schema", "fdtune.design_spec/1"},
            {"frf", "bench"},
            {"grid", std::move(grid)},
            {"scheduling", {{"variable", "r"}, {"degree", 1}}},
            {"controller", {{"order_per_output", order}}},
            {"objectives",
             {{{"channel", "T_yd"}, {"norm", "H2"}, {"weight", {{"type", "integrator"}}}},
              {{"channel", "T_yv"},
               {"norm", "Hinf"},
               {"weight",
                {{"type", "product"},
                 {"factors",
                  {{{"type", "lowpass1"}, {"cutoff_rad_s", 125.66}, {"gain", tv_gain}, {"inverse", true}},
                   {{"type", "lowpass1"}, {"cutoff_rad_s", 1256.6}}}}}}}}},
            {"initial_controller", {{"type", "pid"}, {"bandwidth_rad_s", 30.0}, {"phase_margin_deg", 60.0}}},
            {"iterations", {{"max", iterations}, {"relative_tolerance", 0.0}}},
            {"solver", {{"threads", 2}}}};
  if (feedforward)
    j["feedforward"] = {{"controller", {{"order_per_output", order}}},
                        {"objectives",
                         {{{"channel", "T_eyd"}, {"norm", "H2"}, {"weight", {{"type", "double_integrator"}}}},
                          {{"channel", "T_yyd"}, {"norm", "Hinf"}, {"weight", {{"type", "constant"}, {"gain", 0.5}}}}}}};
  return j;
}

std::vector<double> sigmas(int n) {
  std::vector<double> s;
  for (int i = 0; i < n; ++i) s.push_back(n == 1 ? 0.0 : -1.0 + 2.0 * i / (n - 1));
  return s;
}

void print_steps(const DesignResult& r) {
  std::printf("| stage | step | solver status | solver iterations | final gap | objective | certification rounds | wall time (s) |\n"
              "|---|---|---|---|---|---|---|---|\n");
  for (const StepRecord& s : r.history)
    std::printf("| %s | %d | %s%s | %d | %.1e | %.8g | %d | %.3f |\n", s.stage.c_str(), s.step, sdp::to_string(s.solver_status).c_str(),
                s.near_optimal ? " (near optimal)" : "", s.solver_iterations, s.solver_gap, s.objective, s.certify_rounds, s.time_s);
}

/// One paper-size design; returns it and prints its steps.
DesignResult paper_design(const FrequencyResponseSet& frf, int iterations, const json& grid, double& total) {
  DesignSpec spec = parse_design_spec(spec_json(6, iterations, true, 2.0, grid), frf.sample_time);
  // (the spec's solver.intermediate_gap_tolerance, for comparisons with other values)
  if (const char* v = std::getenv("BENCH_INTERMEDIATE_GAP")) spec.solver_intermediate_gap_tolerance = std::atof(v);
  DesignOptions opt;
  opt.analyse = true;
  opt.progress = [](const DesignProgress& p) {
    static const bool verbose = std::getenv("BENCH_VERBOSE") != nullptr;
    if (p.solver && (verbose || p.solver->iteration % 10 == 0))
      std::fprintf(stderr, "  %s step %d it %d (%.1f s) p %.8g d %.8g gap %.2e pres %.2e dres %.2e steps %.3f %.3f\n", p.stage.c_str(), p.step,
                   p.solver->iteration, p.solver->elapsed_s, p.solver->primal_objective, p.solver->dual_objective, p.solver->gap,
                   p.solver->primal_residual, p.solver->dual_residual, p.solver->step_primal, p.solver->step_dual);
  };
  const std::string load_before = load_average();
  const double t0 = now();
  DesignResult r = design(frf, spec, opt);
  total = now() - t0;
  std::printf("#### grid %s, certification %s\n\n", grid.dump().c_str(), spec.grid.certify ? "on" : "off");
  print_steps(r);
  double steps = 0;
  for (const StepRecord& s : r.history) steps += s.time_s;
  std::printf("\nstatus %s (%s); total wall time %.2f s (convex steps %.2f s, PID/fit/analysis %.2f s); goal <= 5 s: %s; load average before %s, after %s\n\n",
              to_string(r.status).c_str(), (r.message.empty() ? meaning(r.status) : r.message).c_str(), total, steps, total - steps, total <= 5 ? "met" : "NOT met", load_before.c_str(),
              load_average().c_str());
  return r;
}

/// The paper-size design on the measured grid and on a 120-point log grid, each with the
/// certification on and off, side by side.
void paper(int iterations, int frequencies) {
  PlantFamilyOptions fam;
  fam.damping = 0.05;
  const FrequencyResponseSet frf = plant_family_frf(fam, sigmas(15), frequencies);
  std::printf("### Whole design at the paper's size: 15 points x %d frequencies, 3x3, order 18, %d feedback step(s) + 1 feedforward step\n\n"
              "solver instruction set %s\n\n",
              frequencies, iterations, fdtune::sdp::isa_level());
  struct Row {
    std::string grid;
    bool certify;
    DesignResult r;
    double total;
  };
  std::vector<Row> rows;
  for (const json& g : {json{{"type", "measured"}}, json{{"type", "log"}, {"points", 120}}})
    for (bool certify : {true, false}) {
      json grid = g;
      grid["certify"] = certify;
      Row row{g.at("type").get<std::string>(), certify, {}, 0};
      row.r = paper_design(frf, iterations, grid, row.total);
      rows.push_back(std::move(row));
    }
  std::printf("| grid | certification | status | design samples | samples added | rounds | solver iterations | worst H-inf ratio (measured grid) | "
              "total wall time (s) |\n|---|---|---|---|---|---|---|---|---|\n");
  for (const Row& row : rows) {
    int its = 0;
    for (const StepRecord& s : row.r.history) its += s.solver_iterations;
    std::printf("| %s | %s | %s | %d | %d | %d | %d | %.7f | %.2f |\n", row.grid.c_str(), row.certify ? "on" : "off",
                to_string(row.r.status).c_str(), static_cast<int>(row.r.design_frequencies.size()),
                static_cast<int>(row.r.certification.added_frequencies.size()), row.r.certification.rounds, its, row.r.worst_hinf_check,
                row.total);
  }
  std::printf("\n");
}

void warm() {
  PlantFamilyOptions fam;
  fam.damping = 0.05;
  const FrequencyResponseSet frf = plant_family_frf(fam, sigmas(3), 200);
  const DesignSpec base = parse_design_spec(spec_json(2, 3, false, 2.0), frf.sample_time);
  DesignOptions opt;
  opt.analyse = false;
  double t0 = now();
  const DesignResult first = design(frf, base, opt);
  const double cold = now() - t0;
  const DesignSpec changed = parse_design_spec(spec_json(2, 1, false, 2.2), frf.sample_time);
  // Cold single step on the changed spec (from the PID) for comparison.
  t0 = now();
  const DesignResult cold1 = design(frf, changed, opt);
  const double cold_one = now() - t0;
  DesignOptions wopt;
  wopt.analyse = false;
  wopt.warm = &first;
  wopt.max_iterations = 1;
  const std::string load_before = load_average();
  const int reps = 5;
  double best = 1e30, sum = 0;
  DesignResult w;
  for (int i = 0; i < reps; ++i) {
    t0 = now();
    w = design(frf, changed, wopt);
    const double t = now() - t0;
    best = std::min(best, t);
    sum += t;
  }
  std::printf("### Small design re-solved after one weight change: 3 points x 200 frequencies, order 6\n\n");
  std::printf("| run | status | solver iterations | objective | wall time (ms) | goal (ms) |\n|---|---|---|---|---|---|\n");
  std::printf("| first design, 3 feedback steps, cold | %s | %d | %.8g | %.0f | - |\n", to_string(first.status).c_str(),
              first.history.empty() ? 0 : first.history.back().solver_iterations, first.objective, 1e3 * cold);
  std::printf("| changed weight, 1 step, cold (PID start) | %s | %d | %.8g | %.0f | - |\n", to_string(cold1.status).c_str(),
              cold1.history.empty() ? 0 : cold1.history.back().solver_iterations, cold1.objective, 1e3 * cold_one);
  std::printf("| changed weight, 1 step, warm start (best of %d, mean %.0f ms) | %s | %d | %.8g | %.0f | 200 (%s) |\n", reps,
              1e3 * sum / reps, to_string(w.status).c_str(), w.history.empty() ? 0 : w.history.back().solver_iterations, w.objective,
              1e3 * best, best <= 0.2 ? "met" : "NOT met");
  std::printf("\nload average before the warm runs %s, after %s\n\n", load_before.c_str(), load_average().c_str());
}

}  // namespace

int main(int argc, char** argv) {
  fdtune::configure_malloc(argv);
  std::printf("(malloc: GLIBC_TUNABLES=%s, see cli/malloc_setup.h)\n\n", std::getenv("GLIBC_TUNABLES") ? std::getenv("GLIBC_TUNABLES") : "unset");
  std::vector<std::string> a(argv + 1, argv + argc);
  if (a.empty()) a = {"paper", "warm"};
  for (size_t i = 0; i < a.size(); ++i) {
    if (a[i] == "paper") {
      int it = 5, nf = 500;
      if (i + 1 < a.size() && std::isdigit(static_cast<unsigned char>(a[i + 1][0]))) it = std::atoi(a[++i].c_str());
      if (i + 1 < a.size() && std::isdigit(static_cast<unsigned char>(a[i + 1][0]))) nf = std::atoi(a[++i].c_str());
      paper(it, nf);
    } else if (a[i] == "warm") {
      warm();
    } else {
      std::fprintf(stderr, "usage: bench_design [paper [ITERATIONS [FREQUENCIES]]] [warm]\n");
      return 2;
    }
    std::fflush(stdout);
  }
  return 0;
}
