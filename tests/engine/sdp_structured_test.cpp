// Structured mode: seeded synthetic instances (SISO and 3×3; H2, H∞, mixed; equalities; one
// infeasible) against csdp and the generic mode on the exported SDPA file; block feasibility;
// thread independence; warm start; bad input.
#include "fdtune/engine/sdp/frequency_lmi.h"
#include "fdtune/engine/sdp/sdpa_format.h"
#include "fdtune/testing/synthetic.h"

#include "sdp_csdp_util.h"
#include "test_utilities.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <random>
#include <string>
#include <thread>

namespace fdtune::sdp {
namespace {

using ::testing::HasSubstr;

struct Case {
  std::string name;
  SyntheticOptions options;
};

SyntheticOptions opts(int outputs, int points, int freqs, int order, bool lpv, bool h2, bool hinf, bool integral,
                      unsigned seed) {
  SyntheticOptions o;
  o.outputs = outputs;
  o.points = points;
  o.frequencies = freqs;
  o.chain_order = order;
  o.lpv = lpv;
  o.h2 = h2;
  o.hinf = hinf;
  o.integral_action = integral;
  o.seed = seed;
  return o;
}

std::vector<Case> feasible_cases() {
  return {
      {"siso_h2", opts(1, 1, 30, 3, false, true, false, true, 1234)},
      {"siso_hinf", opts(1, 2, 30, 3, true, false, true, true, 1235)},
      {"siso_mixed", opts(1, 3, 25, 4, true, true, true, true, 1236)},
      {"siso_mixed_no_eq", opts(1, 2, 25, 3, false, true, true, false, 1237)},
      {"mimo_h2", opts(3, 1, 15, 2, false, true, false, true, 1238)},
      {"mimo_hinf", opts(3, 2, 12, 2, true, false, true, true, 1239)},
      {"mimo_mixed", opts(3, 2, 15, 2, true, true, true, true, 1240)},
      {"mimo_mixed_no_eq", opts(3, 1, 15, 3, false, true, true, false, 1241)},
      {"mimo_mixed_lpv3", opts(3, 3, 10, 2, true, true, true, true, 1242)},
      {"siso_mixed_order6", opts(1, 2, 40, 6, true, true, true, true, 1243)},
  };
}

std::string temp_file(const std::string& name) {
  return (std::filesystem::temp_directory_path() / ("fdtune_sdp_struct_" + name + ".dat-s")).string();
}

/// csdp on the exported file agrees with the structured optimum to 1e-6 relative (csdp installed).
void expect_csdp_optimum(const std::string& name, const SdpaExport& ex, double objective) {
  const std::string file = temp_file(name);
  write_sdpa_file(file, ex.sdpa);
  const test::CsdpResult cs = test::run_csdp(file);
  ASSERT_EQ(cs.return_code, 0) << cs.output.substr(0, 2000);
  const double csdp_obj = cs.objective + ex.sdpa.objective_offset;
  EXPECT_LE(std::abs(objective - csdp_obj), 1e-6 * std::max(1.0, std::abs(csdp_obj)))
      << "structured " << objective << " csdp " << csdp_obj;
  std::filesystem::remove(file);
}

TEST(SdpStructured, SeededInstancesAgreeWithCsdpAndSatisfyEveryBlock) {
  const bool have_csdp = test::csdp_available();
  for (const Case& c : feasible_cases()) {
    SCOPED_TRACE(c.name);
    SyntheticInstance inst = make_synthetic_instance(c.options);
    // H∞-only instances have no objective; solve their min-γ form so the optimum means something.
    if (!c.options.h2) inst.problem.minimize_gamma = true;
    const Result r = solve(inst.problem);
    ASSERT_EQ(r.status, Status::Optimal) << to_string(r.status) << " " << r.message;
    EXPECT_LE(r.iterations, 60);
    if (!c.options.h2) {
      EXPECT_GT(r.objective, 0.0);
    }
    double worst = 1;
    for (double v : scaled_min_eigenvalues(inst.problem, r)) worst = std::min(worst, v);
    EXPECT_GE(worst, -1e-8) << "worst scaled min eigenvalue";
    if (c.options.integral_action) {
      const Eigen::VectorXd res = inst.problem.A_eq * r.x - inst.problem.b_eq;
      EXPECT_LE(res.norm(), 1e-10 * (1 + r.x.norm()));
    }
    const SdpaExport ex = to_sdpa(inst.problem);
    if (have_csdp) expect_csdp_optimum(c.name, ex, r.objective);
  }
  if (!have_csdp) GTEST_SKIP() << "csdp not installed (/usr/bin/csdp): structured checks ran, csdp comparison skipped";
}

TEST(SdpStructured, GenericModeOnExportedFileGivesTheSameOptimum) {
  const SyntheticInstance inst = make_synthetic_instance(opts(3, 2, 8, 2, true, true, true, true, 99));
  const Result r = solve(inst.problem);
  ASSERT_EQ(r.status, Status::Optimal) << r.message;
  const SdpaExport ex = to_sdpa(inst.problem);
  const Result g = solve(ex.sdpa);
  ASSERT_EQ(g.status, Status::Optimal) << g.message;
  EXPECT_LE(std::abs(r.objective - g.objective), 1e-7 * std::max(1.0, std::abs(g.objective)))
      << "structured " << r.objective << " generic " << g.objective;
  for (double v : block_min_eigenvalues(ex.sdpa, g.x)) EXPECT_GE(v, -1e-8);
}

TEST(SdpStructured, InfeasibleSensitivityBoundReportedByBothWithMinGamma) {
  SyntheticOptions o = opts(3, 2, 12, 2, true, true, true, true, 4321);
  o.sensitivity_weight = 2.0;  // |S| ≤ 1/2 at every frequency: forbidden by Bode's sensitivity integral
  const SyntheticInstance inst = make_synthetic_instance(o);
  const Result r = solve(inst.problem);
  ASSERT_EQ(r.status, Status::Infeasible) << to_string(r.status) << " " << r.message;
  EXPECT_GT(r.min_gamma, 1.0) << r.message;
  if (!test::csdp_available()) GTEST_SKIP() << "csdp not installed (/usr/bin/csdp)";
  const SdpaExport ex = to_sdpa(inst.problem);
  const std::string file = temp_file("infeasible");
  write_sdpa_file(file, ex.sdpa);
  const test::CsdpResult cs = test::run_csdp(file);
  EXPECT_EQ(cs.return_code, 2) << cs.output.substr(0, 2000);  // csdp "dual infeasible" = LMIs infeasible
  std::filesystem::remove(file);
}

TEST(SdpStructured, LiftedExportHasTheSameOptimumInCsdpAndSdpa) {
  const SyntheticInstance inst = make_synthetic_instance(opts(1, 2, 15, 3, true, true, true, true, 1234));
  const Result r = solve(inst.problem);
  ASSERT_EQ(r.status, Status::Optimal) << r.message;
  if (!test::csdp_available()) GTEST_SKIP() << "csdp not installed (/usr/bin/csdp)";
  const std::string file = temp_file("lifted");
  write_sdpa_file(file, to_sdpa_lifted(inst.problem));
  const test::CsdpResult cs = test::run_csdp(file);
  ASSERT_EQ(cs.return_code, 0) << cs.output.substr(0, 2000);
  EXPECT_LE(std::abs(r.objective - cs.objective), 1e-6 * std::max(1.0, std::abs(cs.objective)))
      << "structured " << r.objective << " csdp (lifted) " << cs.objective;
  if (std::filesystem::exists("/usr/bin/sdpa")) {
    const std::string out = file + ".out";
    ASSERT_EQ(std::system(("/usr/bin/sdpa -ds '" + file + "' -o '" + out + "' > /dev/null 2>&1").c_str()), 0);
    std::ifstream in(out);
    const std::string text((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    const size_t pos = text.find("objValPrimal = ");
    ASSERT_NE(pos, std::string::npos) << text.substr(0, 500);
    const double obj = std::strtod(text.c_str() + pos + 15, nullptr);
    EXPECT_LE(std::abs(r.objective - obj), 1e-6 * std::max(1.0, std::abs(obj)))
        << "structured " << r.objective << " sdpa (lifted) " << obj;
    std::filesystem::remove(out);
  }
  std::filesystem::remove(file);
}

// Points on different frequency grids (and so with different basis values) are separate classes
// of the coordinate map, which forms U_k = Θ a_kb per class and chunk of frequencies. The
// controller factors must be the parametrisation's values on every grid, and the solve must agree
// with csdp and with the generic mode on the exported file (whose coefficients come from the
// map's forward, so this checks its adjoint and Hessian against it).
TEST(SdpStructured, PointsOnDifferentGridsGiveTheParametrisationAndTheOptimum) {
  SyntheticInstance inst = make_synthetic_instance(opts(3, 3, 20, 2, true, true, true, true, 4321));
  FrequencyLmiProblem& p = inst.problem;
  auto& pt = p.points[1];  // its last 13 of the 20 frequencies: not a multiple of the 8 SIMD lanes either
  pt.samples.erase(pt.samples.begin(), pt.samples.begin() + 7);
  for (auto& B : pt.basis) B = B.bottomRows(13).eval();
  std::mt19937 rng(17);
  std::normal_distribution<double> nd;
  Eigen::VectorXd x(num_params(p));
  for (Eigen::Index i = 0; i < x.size(); ++i) x(i) = nd(rng);
  const std::vector<Eigen::MatrixXcd> U = controller_factors(p, x);
  const int r = p.nu + p.ny;
  size_t k_all = 0;
  double worst = 0;
  for (const auto& point : p.points)
    for (size_t k = 0; k < point.samples.size(); ++k, ++k_all) {
      ASSERT_LT(k_all, U.size());
      int off = 0;
      for (int b = 0; b < p.ny; ++b) {
        const Eigen::Map<const Eigen::MatrixXd> Th(x.data() + off, r, p.column_params[b]);
        off += r * p.column_params[b];
        const Eigen::VectorXcd direct = Th.cast<std::complex<double>>() *
                                        (point.lift[b].cast<std::complex<double>>() * point.basis[b].row(k).transpose());
        worst = std::max(worst, (U[k_all].col(b) - direct).norm() / (1 + direct.norm()));
      }
    }
  EXPECT_EQ(k_all, U.size());
  EXPECT_LE(worst, 1e-13) << "largest relative difference of U_k from Θ lift β";

  const Result res = solve(p);
  ASSERT_EQ(res.status, Status::Optimal) << res.message;
  double worst_eig = 1;
  for (double v : scaled_min_eigenvalues(p, res)) worst_eig = std::min(worst_eig, v);
  EXPECT_GE(worst_eig, -1e-8) << "worst scaled min eigenvalue";
  const SdpaExport ex = to_sdpa(p);
  const Result g = solve(ex.sdpa);
  ASSERT_EQ(g.status, Status::Optimal) << g.message;
  EXPECT_LE(std::abs(res.objective - g.objective), 1e-7 * std::max(1.0, std::abs(g.objective)))
      << "structured " << res.objective << " generic " << g.objective;
  if (!test::csdp_available()) GTEST_SKIP() << "csdp not installed (/usr/bin/csdp): the csdp comparison skipped";
  expect_csdp_optimum("two_grids", ex, res.objective);
}

TEST(SdpStructured, OneAndTwoThreadsGiveTheSameResult) {
  const SyntheticInstance inst = make_synthetic_instance(opts(3, 3, 40, 3, true, true, true, true, 77));
  Options o1, o2;
  o2.threads = 2;
  const Result a = solve(inst.problem, o1), b = solve(inst.problem, o2);
  ASSERT_EQ(a.status, Status::Optimal) << a.message;
  ASSERT_EQ(a.iterations, b.iterations);
  EXPECT_TRUE(test::CompareMatrices(a.x, b.x, 1e-10, test::Tolerance::Absolute));
  EXPECT_TRUE(test::CompareScalars(a.objective, b.objective, 1e-10));
}

TEST(SdpStructured, BatchedKernelsAgreeWithTheBlockByBlockPath) {
  // The SIMD batches (one lane per sample) and the per-block reference path compute the same
  // formulas in another order: same iterations and corrections, optimum to rounding (x itself
  // where the optimum is unique). 3×3 and SISO shapes, the
  // min-γ form, and a sample count that leaves a partial batch.
  for (const SyntheticOptions& o : {opts(3, 2, 21, 2, true, true, true, true, 91), opts(1, 3, 29, 4, true, true, true, true, 92)})
    for (bool gamma : {false, true}) {
      SyntheticInstance inst = make_synthetic_instance(o);
      inst.problem.minimize_gamma = gamma;
      Options batched, reference;
      reference.batched = false;
      const Result a = solve(inst.problem, batched), b = solve(inst.problem, reference);
      SCOPED_TRACE("outputs " + std::to_string(o.outputs) + (gamma ? ", min-gamma" : ""));
      ASSERT_EQ(a.status, Status::Optimal) << a.message;
      ASSERT_EQ(b.status, Status::Optimal) << b.message;
      EXPECT_EQ(a.iterations, b.iterations);
      EXPECT_EQ(a.corrections, b.corrections);
      EXPECT_TRUE(test::CompareScalars(a.objective, b.objective, 1e-9, 1e-9));
      if (!gamma) {
        EXPECT_TRUE(test::CompareMatrices(a.x, b.x, 1e-6 * (1 + b.x.norm()), test::Tolerance::Absolute));
      } else {  // min γ has a face of minimisers (only the worst frequencies bind): both on it
        for (const Result* r : {&a, &b}) {
          const std::vector<double> eig = scaled_min_eigenvalues(inst.problem, *r);
          EXPECT_GE(*std::min_element(eig.begin(), eig.end()), -1e-8) << "worst scaled min eigenvalue";
        }
        std::printf("min-gamma, %d outputs: batched and per-block x differ by %.3g (|x| %.3g), gamma %.12g %.12g\n", o.outputs,
                    (a.x - b.x).cwiseAbs().maxCoeff(), b.x.norm(), a.objective, b.objective);
      }
    }
}

TEST(SdpStructured, ReusedWorkspaceGivesTheResultOfAFreshSolve) {
  // One Workspace through solves of different sizes (3×3, then SISO, then 3×3 again) and the
  // generic mode: each result equals that of a solve with its own storage.
  const SyntheticInstance big = make_synthetic_instance(opts(3, 2, 20, 2, true, true, true, true, 301));
  const SyntheticInstance small = make_synthetic_instance(opts(1, 2, 25, 3, true, true, true, true, 302));
  Workspace storage;
  Options shared, fresh;
  shared.workspace = &storage;
  const Result a1 = solve(big.problem, shared);
  const Result s1 = solve(small.problem, shared);
  const Result a2 = solve(big.problem, shared);
  const Result ref = solve(big.problem, fresh), sref = solve(small.problem, fresh);
  ASSERT_EQ(ref.status, Status::Optimal) << ref.message;
  for (const Result* r : {&a1, &a2}) {
    EXPECT_EQ(r->iterations, ref.iterations);
    EXPECT_TRUE(test::CompareMatrices(r->x, ref.x, 1e-12, test::Tolerance::Absolute));
  }
  EXPECT_EQ(s1.iterations, sref.iterations);
  EXPECT_TRUE(test::CompareMatrices(s1.x, sref.x, 1e-12, test::Tolerance::Absolute));
}

TEST(SdpStructured, CongruenceScaledBlocksHaveTheSameOptimumAndFeasibleSet) {
  SyntheticOptions o = opts(3, 3, 40, 3, true, true, true, true, 91);
  const SyntheticInstance plain = make_synthetic_instance(o);
  o.scale_blocks = true;
  const SyntheticInstance scaled = make_synthetic_instance(o);
  const Result a = solve(plain.problem), b = solve(scaled.problem);
  ASSERT_EQ(a.status, Status::Optimal) << a.message;
  ASSERT_EQ(b.status, Status::Optimal) << b.message;
  std::printf("unscaled %.10g (%d iterations), scaled %.10g (%d iterations)\n", a.objective, a.iterations, b.objective,
              b.iterations);
  EXPECT_LE(std::abs(a.objective - b.objective), 1e-6 * std::max(1.0, std::abs(a.objective)))
      << "unscaled " << a.objective << " scaled " << b.objective;
  // The scaled solution satisfies the unscaled LMIs: the same x, and Γ = Γ'/w in each H2 block.
  Result back = b;
  size_t j = 0;
  for (const auto& pt : plain.problem.points)
    for (const auto& sample : pt.samples)
      for (const LmiBlock& blk : sample) {
        if (blk.kind == LmiKind::H2 && blk.weight > 0) back.local[j] = b.local[j] / blk.weight;
        ++j;
      }
  ASSERT_EQ(j, back.local.size());
  const std::vector<double> eig = scaled_min_eigenvalues(plain.problem, back);
  const double worst = *std::min_element(eig.begin(), eig.end());
  std::printf("worst scaled min eigenvalue of the unscaled blocks at the scaled solution: %.3g\n", worst);
  EXPECT_GE(worst, -1e-8);
}

// The next design iteration: a slightly different specification, started from this solution.
// An interior-point warm start from a final (boundary) iterate is erratic instance by instance
// (here 18-26 iterations against 25-29 cold), so the claim is over three nearby problems.
TEST(SdpStructured, WarmStartFromPreviousSolutionNeedsFewerIterations) {
  SyntheticOptions o = opts(3, 2, 30, 3, true, true, true, true, 55);
  const SyntheticInstance inst = make_synthetic_instance(o);
  const Result cold = solve(inst.problem);
  ASSERT_EQ(cold.status, Status::Optimal) << cold.message;
  int sum_cold = 0, sum_warm = 0;
  for (double gain : {1.02, 1.05, 1.10}) {
    o.hinf_gain = gain;
    const SyntheticInstance next = make_synthetic_instance(o);
    const Result next_cold = solve(next.problem);
    WarmStart w{cold.x, cold.local, cold.Z};
    const Result next_warm = solve(next.problem, {}, &w);
    ASSERT_EQ(next_cold.status, Status::Optimal) << next_cold.message;
    ASSERT_EQ(next_warm.status, Status::Optimal) << next_warm.message;
    std::printf("H-inf gain %.2f: cold %d iterations, warm %d\n", gain, next_cold.iterations, next_warm.iterations);
    EXPECT_LE(std::abs(next_warm.objective - next_cold.objective), 1e-6 * std::max(1.0, std::abs(next_cold.objective)))
        << "warm " << next_warm.objective << " cold " << next_cold.objective;
    sum_cold += next_cold.iterations;
    sum_warm += next_warm.iterations;
  }
  EXPECT_LT(sum_warm, sum_cold);
}

// The centrality correction changes the path, not the problem: with and without it the same
// optimum, every block satisfied; and it must actually run on some of these instances.
TEST(SdpStructured, CentralityCorrectionKeepsTheOptimumAndSatisfiesEveryBlock) {
  std::vector<Case> cases = feasible_cases();
  cases.push_back({"mimo_mixed_40", opts(3, 3, 40, 3, true, true, true, true, 77)});
  cases.push_back({"mimo_mixed_scaled", opts(3, 3, 40, 3, true, true, true, true, 91)});
  cases.back().options.scale_blocks = true;
  int corrections = 0;
  for (const Case& c : cases) {
    SCOPED_TRACE(c.name);
    SyntheticInstance inst = make_synthetic_instance(c.options);
    if (!c.options.h2) inst.problem.minimize_gamma = true;
    Options on, off;
    off.centrality_correction = false;
    const Result a = solve(inst.problem, on), b = solve(inst.problem, off);
    ASSERT_EQ(a.status, Status::Optimal) << a.message;
    ASSERT_EQ(b.status, Status::Optimal) << b.message;
    std::printf("%-20s with correction %2d iterations (%d corrections), without %2d; optima %.12g %.12g\n", c.name.c_str(),
                a.iterations, a.corrections, b.iterations, a.objective, b.objective);
    EXPECT_LE(std::abs(a.objective - b.objective), 1e-6 * std::max(1.0, std::abs(b.objective)))
        << "with " << a.objective << " without " << b.objective;
    const std::vector<double> eig = scaled_min_eigenvalues(inst.problem, a);
    EXPECT_GE(*std::min_element(eig.begin(), eig.end()), -1e-8) << "worst scaled min eigenvalue";
    EXPECT_EQ(b.corrections, 0);
    corrections += a.corrections;
  }
  EXPECT_GT(corrections, 0) << "no instance needed a correction: the test exercises nothing";
}

// A looser dual residual tolerance (with a looser gap) stops earlier, but the returned x stays
// primal feasible: every block holds and the objective is not below the tight optimum.
TEST(SdpStructured, DualFeasibilityToleranceLoosensOnlyTheDualCertificate) {
  SyntheticOptions o = opts(3, 3, 40, 3, true, true, true, true, 91);
  o.scale_blocks = true;
  const SyntheticInstance inst = make_synthetic_instance(o);
  Options tight, gap_only, loose;
  gap_only.gap_tolerance = loose.gap_tolerance = 1e-3;
  loose.dual_feasibility_tolerance = 1e-3;
  const Result a = solve(inst.problem, tight), g = solve(inst.problem, gap_only), b = solve(inst.problem, loose);
  ASSERT_EQ(a.status, Status::Optimal) << a.message;
  ASSERT_EQ(g.status, Status::Optimal) << g.message;
  ASSERT_EQ(b.status, Status::Optimal) << b.message;
  std::printf("tight %d iterations (%.12g, dual residual %.2e); gap 1e-3 %d; gap and dual residual 1e-3 %d (%.12g, primal "
              "residual %.2e, dual residual %.2e)\n",
              a.iterations, a.objective, a.dual_residual, g.iterations, b.iterations, b.objective, b.primal_residual, b.dual_residual);
  EXPECT_LT(b.iterations, a.iterations);
  EXPECT_LE(b.iterations, g.iterations);
  EXPECT_LE(b.primal_residual, loose.feasibility_tolerance);
  EXPECT_LE(b.dual_residual, 1e-3);
  EXPECT_GT(b.dual_residual, tight.feasibility_tolerance) << "the loose solve did not stop early on the dual residual";
  const std::vector<double> eig = scaled_min_eigenvalues(inst.problem, b);
  EXPECT_GE(*std::min_element(eig.begin(), eig.end()), -1e-8) << "worst scaled min eigenvalue";
  EXPECT_GE(b.objective, a.objective - 1e-7 * (1 + std::abs(a.objective))) << "loose " << b.objective << " tight " << a.objective;
  EXPECT_LE(b.objective, a.objective + 1e-2 * (1 + std::abs(a.objective))) << "loose " << b.objective << " tight " << a.objective;
  Options bad;
  bad.dual_feasibility_tolerance = -1;
  try {
    (void)solve(inst.problem, bad);
    ADD_FAILURE() << "a negative dual_feasibility_tolerance was accepted";
  } catch (const std::invalid_argument& e) {
    EXPECT_THAT(e.what(), HasSubstr("options.dual_feasibility_tolerance: must be finite and >= 0 (0: feasibility_tolerance), got -1"));
  }
}

// The snapshot is an earlier iterate (relative gap and residuals ≤ snapshot_gap), returned in the
// result's layout, and a warm start for a nearby problem that reaches that problem's optimum.
TEST(SdpStructured, SnapshotIsAnEarlierIterateAndAWarmStartForTheNextProblem) {
  SyntheticOptions o = opts(3, 2, 30, 3, true, true, true, true, 55);
  const SyntheticInstance inst = make_synthetic_instance(o);
  Options so;
  so.snapshot_gap = 1e-1;
  std::vector<IterationInfo> infos;
  so.progress = [&](const IterationInfo& info) { infos.push_back(info); };
  const Result r = solve(inst.problem, so);
  ASSERT_EQ(r.status, Status::Optimal) << r.message;
  ASSERT_EQ(r.snapshot.x.size(), r.x.size());
  ASSERT_EQ(r.snapshot.local.size(), r.local.size());
  ASSERT_EQ(r.snapshot.Z.size(), r.Z.size());
  EXPECT_GT((r.snapshot.x - r.x).norm(), 1e-6 * (1 + r.x.norm())) << "the snapshot is the final iterate";
  // the first reported iterate within the threshold
  const auto first = std::find_if(infos.begin(), infos.end(), [](const IterationInfo& i) {
    return std::max({i.gap, i.primal_residual, i.dual_residual}) <= 1e-1;
  });
  ASSERT_NE(first, infos.end());
  std::printf("snapshot at iteration %d of %d (gap %.3g)\n", first->iteration, r.iterations, first->gap);
  Options off;
  const Result plain = solve(inst.problem, off);
  EXPECT_TRUE(plain.snapshot.x.size() == 0) << "snapshot without snapshot_gap";

  o.hinf_gain = 1.05;
  const SyntheticInstance next = make_synthetic_instance(o);
  const Result next_cold = solve(next.problem);
  WarmStart w{r.snapshot.x, r.snapshot.local, {}};
  const Result next_warm = solve(next.problem, {}, &w);
  ASSERT_EQ(next_cold.status, Status::Optimal) << next_cold.message;
  ASSERT_EQ(next_warm.status, Status::Optimal) << next_warm.message;
  std::printf("next problem: cold %d iterations, from the snapshot %d\n", next_cold.iterations, next_warm.iterations);
  EXPECT_LE(std::abs(next_warm.objective - next_cold.objective), 1e-6 * std::max(1.0, std::abs(next_cold.objective)))
      << "from the snapshot " << next_warm.objective << " cold " << next_cold.objective;

  // generic mode: the snapshot in the SDPA variables' layout
  const SdpaExport ex = to_sdpa(make_synthetic_instance(opts(3, 2, 8, 2, true, true, true, true, 99)).problem);
  const Result g = solve(ex.sdpa, so);
  ASSERT_EQ(g.status, Status::Optimal) << g.message;
  EXPECT_EQ(g.snapshot.x.size(), g.x.size());
}

TEST(SdpStructured, CancellationAndIterationLimitAreReported) {
  const SyntheticInstance inst = make_synthetic_instance(opts(1, 1, 20, 3, false, true, true, true, 3));
  std::atomic<bool> cancel{true};
  Options o;
  o.cancel = &cancel;
  EXPECT_EQ(solve(inst.problem, o).status, Status::Cancelled);
  Options lim;
  lim.max_iterations = 2;
  int calls = 0;
  lim.progress = [&](const IterationInfo&) { ++calls; };
  const Result r = solve(inst.problem, lim);
  EXPECT_EQ(r.status, Status::IterationLimit);
  EXPECT_EQ(calls, 2);
}

/// Largest entry differences of two results' dual matrices and local variables (block by block).
struct StateDifference {
  double Z = 0, local = 0;
};
StateDifference state_difference(const Result& a, const Result& b) {
  StateDifference d;
  for (size_t j = 0; j < a.Z.size(); ++j) {
    d.Z = std::max(d.Z, (a.Z[j] - b.Z[j]).cwiseAbs().maxCoeff());
    if (a.local[j].size() > 0) d.local = std::max(d.local, (a.local[j] - b.local[j]).cwiseAbs().maxCoeff());
  }
  return d;
}

// A run stopped by the time limit leaves the last update to the epilogue (the residual pass that
// would apply it does not run): its result must be the iterate of a run stopped by the iteration
// limit after as many updates. 3×3, two points of 20 samples (batches of 8, 8 and 4 per point).
TEST(SdpStructured, TimeLimitReturnsTheUpdatedIterate) {
  const SyntheticInstance inst = make_synthetic_instance(opts(3, 2, 20, 2, true, true, true, true, 5));
  Options lim;
  lim.max_iterations = 3;
  const Result by_iterations = solve(inst.problem, lim);
  ASSERT_EQ(by_iterations.status, Status::IterationLimit);
  Options timed;
  timed.time_limit_s = 0.5;
  timed.progress = [](const IterationInfo& info) {  // the limit passes during iteration 2
    if (info.iteration == 2) std::this_thread::sleep_for(std::chrono::milliseconds(600));
  };
  const Result by_time = solve(inst.problem, timed);
  ASSERT_EQ(by_time.status, Status::TimeLimit);
  EXPECT_EQ(by_time.iterations, 3);
  EXPECT_LE((by_time.x - by_iterations.x).cwiseAbs().maxCoeff(), 0.0) << by_time.x.transpose() << "\n"
                                                                       << by_iterations.x.transpose();
  ASSERT_EQ(by_time.Z.size(), by_iterations.Z.size());
  const StateDifference d = state_difference(by_time, by_iterations);
  EXPECT_EQ(d.Z, 0.0) << "largest difference of a block's Z";
  EXPECT_EQ(d.local, 0.0) << "largest difference of a block's local variables";
}

// A cancellation can land inside the pass that applies the last update (with the fused Newton
// assembly the residual pass runs inside it, batch by batch); the epilogue completes the update,
// so wherever it lands the result is the iterate of a run stopped by the iteration limit after
// as many iterations. 3×3, three points of 200 samples: a pass takes a few ms; the cancelling
// thread fires after 2, 5, … 80 ms, so some of the runs stop in the middle of one (an epilogue
// that updated the fused pass's batches again failed this test in 1 of 3 runs with 6 delays).
TEST(SdpStructured, CancellationAtAnyMomentReturnsAConsistentIterate) {
  const SyntheticInstance inst = make_synthetic_instance(opts(3, 3, 200, 3, true, true, true, true, 7));
  int checked = 0;
  for (int delay_ms = 2; delay_ms <= 80; delay_ms += 3) {
    std::atomic<bool> cancel{false};
    Options o;
    o.threads = 2;
    o.cancel = &cancel;
    std::thread canceller([&] {
      std::this_thread::sleep_for(std::chrono::milliseconds(delay_ms));
      cancel.store(true);
    });
    const Result r = solve(inst.problem, o);
    canceller.join();
    if (r.status != Status::Cancelled || r.iterations == 0) continue;  // (done first, or stopped in the set-up)
    Options lim;
    lim.threads = 2;
    lim.max_iterations = r.iterations;
    const Result ref = solve(inst.problem, lim);
    ASSERT_EQ(ref.status, Status::IterationLimit);
    ASSERT_EQ(ref.iterations, r.iterations);
    ASSERT_EQ(r.Z.size(), ref.Z.size());
    const StateDifference d = state_difference(r, ref);
    EXPECT_EQ((r.x - ref.x).cwiseAbs().maxCoeff(), 0.0) << "cancelled after " << delay_ms << " ms, iteration " << r.iterations;
    EXPECT_EQ(d.Z, 0.0) << "largest difference of a block's Z, cancelled after " << delay_ms << " ms";
    EXPECT_EQ(d.local, 0.0) << "largest difference of a block's local variables, cancelled after " << delay_ms << " ms";
    ++checked;
  }
  std::printf("%d runs cancelled during their iterations: x, Z and local variables as after as many iterations\n", checked);
  EXPECT_GE(checked, 1) << "no run was cancelled during its iterations";
}

TEST(SdpStructured, BadInputThrowsNamingTheValue) {
  SyntheticInstance inst = make_synthetic_instance(opts(1, 1, 5, 2, false, true, true, true, 3));
  auto message = [](const FrequencyLmiProblem& p) {
    try {
      solve(p);
    } catch (const std::invalid_argument& e) {
      return std::string(e.what());
    }
    return std::string("no exception");
  };
  FrequencyLmiProblem p = inst.problem;
  p.points[0].samples[2][1].F0(0, 1) = 1.0;
  EXPECT_THAT(message(p), HasSubstr("points[0].samples[2][1].F0: is not Hermitian"));
  p = inst.problem;
  p.points[0].samples[1][0].K(1, 0) = std::numeric_limits<double>::quiet_NaN();
  EXPECT_THAT(message(p), HasSubstr("points[0].samples[1][0].K: entry (1, 0) is not finite"));
  p = inst.problem;
  p.points[0].basis[0].conservativeResize(3, Eigen::NoChange);
  EXPECT_THAT(message(p), HasSubstr("points[0].basis[0]: has 3 rows, expected 5"));
  p = inst.problem;
  p.b_eq = Eigen::VectorXd::Ones(p.b_eq.size() + 1);
  EXPECT_THAT(message(p), HasSubstr("b_eq: has"));
  p = inst.problem;
  p.points[0].samples[0][0].weight = -1;
  EXPECT_THAT(message(p), HasSubstr("weight: must be finite and >= 0, got -1"));
}

TEST(SdpStructured, BadInputOnSeveralPointsNamesTheFirstPoint) {
  // The points are validated in parallel; the error reported is the first in point order,
  // whatever the thread count and whichever point a thread reaches first.
  SyntheticInstance inst = make_synthetic_instance(opts(1, 4, 5, 2, true, true, true, true, 4));
  FrequencyLmiProblem p = inst.problem;
  p.points[3].samples[0][0].K(0, 0) = std::numeric_limits<double>::infinity();
  p.points[1].samples[4][1].F0(1, 0) = 2.0;
  for (int threads : {1, 2, 4}) {
    SCOPED_TRACE("threads " + std::to_string(threads));
    Options o;
    o.threads = threads;
    try {
      solve(p, o);
      ADD_FAILURE() << "no exception";
    } catch (const std::invalid_argument& e) {
      EXPECT_THAT(std::string(e.what()), HasSubstr("points[1].samples[4][1].F0: is not Hermitian"));
    }
    EXPECT_THROW(validate(p, threads), std::invalid_argument);
  }
}

}  // namespace
}  // namespace fdtune::sdp
