// Benchmarks of the structured interior-point solver. Prints Markdown tables for
// BENCHMARKS.md. Usage: bench_sdp [paper|paper1|paper2] [side] [scaling] [sdpa] [sdpa_sizes] [profile] [iterates] [iterates_paths]
// (default: paper side scaling; paper1/paper2 run the paper-size step with 1 or 2 threads only;
// profile: a short paper-size run for perf, per-iteration time printed (TIMES=1: each iteration's); POINTS, FREQS change its size,
// NO_CORRECTION=1 turns the centrality correction off;
// sdpa_sizes: sdpa on the lifted export of 15 points x 20 and x 100 frequencies;
// iterates: every iterate of a few solves at full precision, to compare two builds' solvers;
// iterates_paths: the same for the SISO shapes and the min-gamma phase I, and SDPA export digests)
#include "malloc_setup.h"
#include "fdtune/engine/sdp/frequency_lmi.h"
#include "fdtune/engine/sdp/isa.h"
#include "fdtune/engine/sdp/sdpa_format.h"
#include "fdtune/testing/synthetic.h"

#include <sys/resource.h>

#include <array>
#include <cctype>
#include <cmath>
#include <chrono>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <set>
#include <sstream>
#include <string>
#include <vector>

using namespace fdtune::sdp;

namespace {

double now() { return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count(); }

double peak_rss_mb() {
  rusage ru{};
  getrusage(RUSAGE_SELF, &ru);
  return ru.ru_maxrss / 1024.0;
}

SyntheticOptions paper_options(int points, int freqs) {
  SyntheticOptions o;
  o.outputs = 3;
  o.points = points;
  o.frequencies = freqs;
  o.chain_order = 6;  // order 18
  o.lpv = true;
  o.h2 = o.hinf = true;
  o.integral_action = true;
  o.scale_blocks = true;  // as the design builds its steps
  return o;
}

struct Run {
  Result r;
  double wall = 0;
};

Run timed_solve(const FrequencyLmiProblem& p, int threads, int max_iterations = 100, bool batched = true,
               Workspace* storage = nullptr, bool correction = true) {
  Options o;
  o.centrality_correction = correction;
  o.threads = threads;
  o.max_iterations = max_iterations;
  o.batched = batched;
  o.workspace = storage;
  const double t = now();
  Run run{solve(p, o), 0};
  run.wall = now() - t;
  return run;
}

/// Runs an external solver, returns wall time and the captured output.
double run_external(const std::string& cmd, std::string& output) {
  const double t = now();
  FILE* pipe = popen((cmd + " 2>&1").c_str(), "r");
  std::array<char, 4096> buf{};
  output.clear();
  while (pipe && fgets(buf.data(), buf.size(), pipe)) output += buf.data();
  if (pipe) pclose(pipe);
  return now() - t;
}

double parse_after(const std::string& text, const std::string& key) {
  const size_t pos = text.find(key);
  if (pos == std::string::npos) return std::nan("");
  size_t p = pos + key.size();
  while (p < text.size() && (text[p] == ' ' || text[p] == '=')) ++p;
  return std::strtod(text.c_str() + p, nullptr);
}

void paper(const std::vector<int>& thread_counts) {
  const SyntheticInstance inst = make_synthetic_instance(paper_options(15, 500));
  std::printf("### Paper-size convex step (15 points x 500 frequencies, 3x3, order 18, LPV, H2 + Hinf, Y(1)=0)\n\n");
  std::printf("%d parameters (%d after the %d equalities), %zu samples, %zu LMI blocks (6x6 complex); solver instruction set %s\n\n",
              num_params(inst.problem), num_params(inst.problem) - static_cast<int>(inst.problem.A_eq.rows()),
              static_cast<int>(inst.problem.A_eq.rows()), size_t(15 * 500), size_t(2 * 15 * 500), isa_level());
  std::printf("Kernels: `batched` = SIMD across samples (the default), `per block` = the block-by-block\n"
              "reference path (the baseline). Storage: `fresh` = allocated by this solve\n"
              "(a lane store of >= 32 MB may be one an earlier solve released, zeroed anew),\n"
              "`reused` = a Workspace kept from the previous solve (as a design's steps do).\n\n");
  std::printf("`no correction`: Options::centrality_correction = false (no centrality correction).\n\n");
  std::printf("| threads | kernels | storage | status | iterations (corrections) | wall time (s) | time / iteration (ms) | Newton assembly+solve / it (ms) | objective | peak RSS (MB) |\n");
  std::printf("|---|---|---|---|---|---|---|---|---|---|\n");
  auto row = [&](int threads, const char* kernels, const char* storage, const Run& run) {
    std::printf("| %d | %s | %s | %s | %d (%d) | %.3f | %.1f | %.1f | %.10g | %.0f |\n", threads, kernels, storage,
                to_string(run.r.status).c_str(), run.r.iterations, run.r.corrections, run.wall, 1e3 * run.wall / std::max(1, run.r.iterations),
                1e3 * run.r.newton_time_s / std::max(1, run.r.iterations), run.r.objective, peak_rss_mb());
    std::fflush(stdout);
  };
  for (int threads : thread_counts) {
    row(threads, "per block", "fresh", timed_solve(inst.problem, threads, 100, false));
    Workspace storage;
    row(threads, "batched", "fresh", timed_solve(inst.problem, threads, 100, true, &storage));
    row(threads, "batched", "reused", timed_solve(inst.problem, threads, 100, true, &storage));
    row(threads, "batched, no correction", "reused", timed_solve(inst.problem, threads, 100, true, &storage, false));
  }
  std::printf("\n");
}

void side_by_side() {
  const SyntheticInstance inst = make_synthetic_instance(paper_options(3, 100));
  const std::string file = (std::filesystem::temp_directory_path() / "fdtune_bench_3x100.dat-s").string();
  const SdpaExport ex = to_sdpa(inst.problem);
  write_sdpa_file(file, ex.sdpa, "fdtune bench: 3 points x 100 frequencies, order 18");
  const Run st = timed_solve(inst.problem, 2);
  const SdpaProblem sp = read_sdpa_file(file);
  Options o;
  o.threads = 2;
  double t = now();
  const Result gen = solve(sp, o);
  const double gen_wall = now() - t;
  std::string out;
  const double csdp_wall = run_external("/usr/bin/csdp " + file, out);
  const double csdp_obj = parse_after(out, "Dual objective value:") + ex.sdpa.objective_offset;
  std::printf("### Side by side: 3 points x 100 frequencies (order 18), same SDPA file (%d variables, %zu blocks 12x12)\n\n",
              sp.num_variables, sp.block_sizes.size());
  std::printf("| solver | status | iterations | wall time (s) | ratio to structured | optimum | rel. diff to csdp |\n");
  std::printf("|---|---|---|---|---|---|---|\n");
  auto rel = [&](double v) { return std::abs(v - csdp_obj) / std::max(1.0, std::abs(csdp_obj)); };
  std::printf("| fdtune structured (2 threads) | %s | %d | %.3f | 1 | %.10g | %.1e |\n", to_string(st.r.status).c_str(),
              st.r.iterations, st.wall, st.r.objective, rel(st.r.objective));
  std::printf("| fdtune sdp solve (generic, 2 threads) | %s | %d | %.3f | %.1f | %.10g | %.1e |\n",
              to_string(gen.status).c_str(), gen.iterations, gen_wall, gen_wall / st.wall, gen.objective, rel(gen.objective));
  std::printf("| csdp 6.2 | %s | - | %.3f | %.1f | %.10g | 0 |\n\n",
              out.find("Success") != std::string::npos ? "success" : "see log", csdp_wall, csdp_wall / st.wall, csdp_obj);
  std::filesystem::remove(file);
}

void scaling() {
  std::printf("### Scaling (15 points, 3x3, order 18, LPV, H2 + Hinf; frequencies per point varied; 2 threads;"
              " steady-state iterations 2-8, set-up and first iteration apart)\n\n");
  std::printf("| blocks | set-up + first iteration (s) | time / iteration (ms) | time / iteration / block (us) |\n");
  std::printf("|---|---|---|---|\n");
  for (int f : {50, 100, 200, 500, 1000}) {
    const SyntheticInstance inst = make_synthetic_instance(paper_options(15, f));
    Options o;
    o.threads = 2;
    o.max_iterations = 8;
    std::vector<double> at;
    o.progress = [&](const IterationInfo& info) { at.push_back(info.elapsed_s); };
    solve(inst.problem, o);
    const int blocks = 2 * 15 * f;
    const double per_it = at.size() > 1 ? (at.back() - at.front()) / double(at.size() - 1) : 0.0;
    std::printf("| %d | %.3f | %.2f | %.3f |\n", blocks, at.empty() ? 0.0 : at.front(), 1e3 * per_it, 1e6 * per_it / blocks);
    std::fflush(stdout);
  }
  std::printf("\n");
}

/// sdpa on the lifted export of the instance with `points` operating points × `freqs` frequencies.
struct SdpaRun {
  Run st;
  std::string phase = "?";
  double wall = 0, obj = 0, dobj = 0;
};
SdpaRun sdpa_lifted(int points, int freqs) {
  const SyntheticInstance inst = make_synthetic_instance(paper_options(points, freqs));
  const std::string file = (std::filesystem::temp_directory_path() / "fdtune_bench_lifted.dat-s").string();
  const SdpaProblem lifted = to_sdpa_lifted(inst.problem);
  write_sdpa_file(file, lifted, "fdtune bench: lifted problem");
  SdpaRun run;
  run.st = timed_solve(inst.problem, 2);
  std::string out;
  const std::string result = file + ".out";
  // SDPA's default parameters but λ* = 1 (its initial point X = Y = λ* I), tolerances ε* = ε̄ =
  // 1e-8 (relative gap, feasibility) and 200 iterations at most. From the default λ* = 100
  // (μ0 = 1e4, objectives of order 1e6 against an optimum of ~50) sdpa stalled on the 3000-block
  // export (noINFO after 24 iterations). From λ* = 1 with the default
  // ε̄ = 1e-7 it reached pdOPT there, but the ties (opposite inequality pairs: no interior) stayed
  // violated by ~4e-8, which put its optimum 1.8e-6 (relative) below the exact one; with ε̄ = 1e-9
  // they held to 4e-10 (optimum 2e-8 from fdtune's), but at the paper's size that run ended
  // noINFO (dual residual stuck at 2e-3) where ε̄ = 1e-8 ends pdOPT 1.5e-6 below.
  const std::string param = file + ".param";
  {
    std::ofstream pf(param);
    pf << "200\tunsigned int maxIteration;\n1.0E-8\tdouble 0.0 < epsilonStar;\n1.0E0\tdouble 0.0 < lambdaStar;\n"
          "2.0\tdouble 1.0 < omegaStar;\n-1.0E5\tdouble lowerBound;\n1.0E5\tdouble upperBound;\n"
          "0.1\tdouble 0.0 <= betaStar < 1.0;\n0.2\tdouble 0.0 <= betaBar < 1.0, betaStar <= betaBar;\n"
          "0.9\tdouble 0.0 < gammaStar < 1.0;\n1.0E-8\tdouble 0.0 < epsilonDash;\n"
          "%+8.3e\tchar* xPrint\n%+8.3e\tchar* XPrint\n%+8.3e\tchar* YPrint\n%+10.16e\tchar* infPrint\n";
  }
  // One thread: with its default thread count the paper-size run ended pFEAS 4e-3 off, where
  // one thread reached the optimum (its multithreaded Schur assembly sums in another order).
  run.wall = run_external("/usr/bin/sdpa -ds " + file + " -o " + result + " -p " + param + " -numThreads 1", out);
  std::string text;
  run_external("cat " + result, text);
  // sdpa minimises c^T x like the exported file; its "objValPrimal" is that value.
  run.obj = parse_after(text, "objValPrimal") + lifted.objective_offset;
  run.dobj = parse_after(text, "objValDual") + lifted.objective_offset;
  if (const size_t pos = text.find("phase.value"); pos != std::string::npos) {
    size_t a = text.find('=', pos);
    a = a == std::string::npos ? pos : a + 1;
    while (a < text.size() && text[a] == ' ') ++a;
    size_t e = a;
    while (e < text.size() && !std::isspace(static_cast<unsigned char>(text[e]))) ++e;
    run.phase = text.substr(a, e - a);
  }
  if (std::getenv("BENCH_KEEP_FILES")) {  // for sdpa runs by hand: the file, its output, the parameters
    std::fprintf(stderr, "kept %s, %s, %s\n", file.c_str(), result.c_str(), param.c_str());
  } else {
    std::filesystem::remove(file);
    std::filesystem::remove(result);
    std::filesystem::remove(param);
  }
  return run;
}

void sdpa_paper() {
  const SdpaRun r = sdpa_lifted(15, 500);
  const double ref = r.st.r.objective, scale = std::max(1.0, std::abs(ref));
  std::printf("### Paper size against sdpa (lifted export)\n\n| solver | status | wall time (s) | ratio | primal objective | dual objective | "
              "rel. diff to fdtune's primal (primal / dual) |\n|---|---|---|---|---|---|---|\n");
  std::printf("| fdtune structured (2 threads) | %s | %.3f | 1 | %.10g | %.10g | 0 / %.1e |\n", to_string(r.st.r.status).c_str(),
              r.st.wall, r.st.r.objective, r.st.r.dual_objective, std::abs(r.st.r.dual_objective - ref) / scale);
  std::printf("| sdpa 7 (lifted file) | %s | %.1f | %.0f | %.10g | %.10g | %.1e / %.1e |\n\n", r.phase.c_str(), r.wall,
              r.wall / r.st.wall, r.obj, r.dobj, std::abs(r.obj - ref) / scale, std::abs(r.dobj - ref) / scale);
}

/// Where sdpa stops reaching the optimum on the lifted export: 15 points, 20 and 100 frequencies.
void sdpa_sizes() {
  std::printf("### sdpa on the lifted export by size (15 points, default parameters)\n\n| blocks | fdtune status | "
              "fdtune (s) | fdtune objective | sdpa status | sdpa (s) | sdpa primal / dual objective | ratio | "
              "rel. diff |\n|---|---|---|---|---|---|---|---|---|\n");
  for (int freqs : {20, 100}) {
    const SdpaRun r = sdpa_lifted(15, freqs);
    const double rel = std::abs(r.obj - r.st.r.objective) / std::max(1.0, std::abs(r.st.r.objective));
    std::printf("| %d | %s | %.3f | %.10g | %s | %.1f | %.10g / %.10g | %.0f | %.1e |\n", 15 * freqs * 2,
                to_string(r.st.r.status).c_str(), r.st.wall, r.st.r.objective, r.phase.c_str(), r.wall, r.obj, r.dobj,
                r.wall / r.st.wall, rel);
  }
  std::printf("\n");
}

/// Every iterate of a solve at full precision (%.17g), then its outcome: the record two builds'
/// solvers are compared with (identical iterates give identical lines).
void print_iterates(const char* name, const FrequencyLmiProblem& problem, Options o, const WarmStart* warm = nullptr,
                    WarmStart* snapshot = nullptr) {
  std::printf("== %s (threads %d, batched %d, correction %d)\n", name, o.threads, o.batched ? 1 : 0,
              o.centrality_correction ? 1 : 0);
  o.progress = [](const IterationInfo& i) {
    std::printf("it %d p %.17g d %.17g pres %.17g dres %.17g gap %.17g mu %.17g ap %.17g ad %.17g\n", i.iteration,
                i.primal_objective, i.dual_objective, i.primal_residual, i.dual_residual, i.gap, i.mu, i.step_primal,
                i.step_dual);
  };
  const Result r = solve(problem, o, warm);
  double zsum = 0;
  for (const Eigen::MatrixXcd& Z : r.Z) zsum += Z.real().sum();
  std::printf("end %s iterations %d corrections %d objective %.17g dual %.17g |x| %.17g sum Z %.17g\n",
              to_string(r.status).c_str(), r.iterations, r.corrections, r.objective, r.dual_objective, r.x.norm(), zsum);
  std::fflush(stdout);
  if (snapshot) *snapshot = r.snapshot;
}

/// `iterates`: the paper-size step (batched, 2 threads; then warm-started from its snapshot, as a
/// design's next step), and a small instance on the block-by-block path and without the
/// centrality correction.
void iterates() {
  const SyntheticInstance inst = make_synthetic_instance(paper_options(15, 500));
  Options o;
  o.threads = 2;
  o.snapshot_gap = 1e-3;
  WarmStart snap;
  print_iterates("paper step", inst.problem, o, nullptr, &snap);
  o.snapshot_gap = 0;
  print_iterates("paper step, warm start from the snapshot", inst.problem, o, &snap);
  const SyntheticInstance small = make_synthetic_instance(paper_options(3, 100));
  Options b;
  b.batched = false;
  print_iterates("3 x 100, block by block", small.problem, b);
  b.batched = true;
  b.centrality_correction = false;
  print_iterates("3 x 100, batched, no correction", small.problem, b);
}

/// `iterates_paths`: the paths the paper step does not take (the SISO shapes, the min-γ phase I
/// of an infeasible instance), and digests of the two SDPA exports of a small instance.
void iterates_paths() {
  SyntheticOptions siso = paper_options(3, 40);
  siso.outputs = 1;
  print_iterates("SISO 3 x 40", make_synthetic_instance(siso).problem, Options{});
  SyntheticOptions infeasible = paper_options(3, 40);
  infeasible.sensitivity_weight = 2.0;
  print_iterates("3 x 40, infeasible (min-gamma phase I)", make_synthetic_instance(infeasible).problem, Options{});
  const SyntheticInstance small = make_synthetic_instance(paper_options(3, 40));
  auto digest = [](const char* name, const SdpaProblem& sp) {
    std::ostringstream text;
    write_sdpa(text, sp);
    std::uint64_t h = 1469598103934665603ull;  // FNV-1a of the %.17g text
    for (const unsigned char ch : text.str()) h = (h ^ ch) * 1099511628211ull;
    std::printf("%s: %zu bytes, FNV-1a %016llx\n", name, text.str().size(), static_cast<unsigned long long>(h));
  };
  digest("to_sdpa 3 x 40", to_sdpa(small.problem).sdpa);
  digest("to_sdpa_lifted 3 x 40", to_sdpa_lifted(small.problem));
}

}  // namespace

int main(int argc, char** argv) {
  fdtune::configure_malloc(argv);
  std::printf("(malloc: GLIBC_TUNABLES=%s, see cli/malloc_setup.h)\n\n", std::getenv("GLIBC_TUNABLES") ? std::getenv("GLIBC_TUNABLES") : "unset");
  std::set<std::string> what(argv + 1, argv + argc);
  if (what.empty()) what = {"paper", "side", "scaling"};
  if (what.count("paper")) paper({1, 2});
  if (what.count("paper1")) paper({1});
  if (what.count("paper2")) paper({2});
  if (what.count("side")) side_by_side();
  if (what.count("scaling")) scaling();
  if (what.count("sdpa")) sdpa_paper();
  if (what.count("sdpa_sizes")) sdpa_sizes();
  if (what.count("iterates")) iterates();
  if (what.count("iterates_paths")) iterates_paths();
  if (what.count("profile")) {
    // A short paper-size run to profile (perf): THREADS (default 1), ITERS (default 12), VERBOSE,
    // STEP_FRACTION, WARM_HEAP (a short solve first).
    const SyntheticInstance inst = make_synthetic_instance(paper_options(std::getenv("POINTS") ? std::atoi(std::getenv("POINTS")) : 15, std::getenv("FREQS") ? std::atoi(std::getenv("FREQS")) : 500));
    const int threads = std::getenv("THREADS") ? std::atoi(std::getenv("THREADS")) : 1;
    Options o;
    o.threads = threads;
    o.max_iterations = std::getenv("ITERS") ? std::atoi(std::getenv("ITERS")) : 12;
    if (std::getenv("STEP_FRACTION")) o.step_fraction = std::atof(std::getenv("STEP_FRACTION"));
    if (std::getenv("NO_CORRECTION")) o.centrality_correction = false;
    if (std::getenv("WARM_HEAP")) {  // one solve first, so that this one runs in a used heap (as the table's rows after the first)
      Options w = o;
      w.max_iterations = 3;
      (void)solve(inst.problem, w);
    }
    std::vector<double> at;
    o.progress = [&](const IterationInfo& info) {
      at.push_back(info.elapsed_s);
      if (std::getenv("VERBOSE"))
        std::printf("it %3d  p %.10g  d %.10g  pres %.1e  dres %.1e  gap %.1e  mu %.1e  ap %.3f  ad %.3f\n",
                    info.iteration, info.primal_objective, info.dual_objective, info.primal_residual,
                    info.dual_residual, info.gap, info.mu, info.step_primal, info.step_dual);
    };
    const double t = now();
    const Result r = solve(inst.problem, o);
    if (std::getenv("TIMES")) {  // each iteration's end and length, and the start for perf --time (steady clock: CLOCK_MONOTONIC)
      std::printf("solve started at %.6f s\n", t);
      for (size_t i = 0; i < at.size(); ++i)
        std::printf("time %3zu  %.4f s  %5.1f ms\n", i + 1, at[i], 1e3 * (at[i] - (i ? at[i - 1] : 0.0)));
    }
    std::printf("profile (%d threads): %s after %d iterations, %.3f s, Newton %.3f s; first iteration done at %.3f s,"
                " then %.1f ms per iteration\n", threads, to_string(r.status).c_str(), r.iterations, now() - t, r.newton_time_s,
                at.empty() ? 0.0 : at.front(),
                at.size() > 1 ? 1e3 * (at.back() - at.front()) / double(at.size() - 1) : 0.0);
  }
  return 0;
}
