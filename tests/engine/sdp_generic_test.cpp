// Generic block-angular mode and the SDPA format: optimum against csdp on the same file,
// round trips, infeasibility, thread independence, bad input.
#include "fdtune/engine/sdp/problem.h"
#include "fdtune/engine/sdp/sdpa_format.h"

#include "sdp_csdp_util.h"
#include "test_utilities.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <filesystem>
#include <random>
#include <sstream>

namespace fdtune::sdp {
namespace {

using ::testing::HasSubstr;
using test::CompareScalars;

std::string temp_path(const std::string& name) {
  return (std::filesystem::temp_directory_path() / ("fdtune_sdp_" + name + ".dat-s")).string();
}

void add_sym(SdpaProblem& p, int matrix, int block, const Eigen::MatrixXd& M) {
  for (int r = 0; r < M.rows(); ++r)
    for (int c = r; c < M.cols(); ++c)
      if (M(r, c) != 0.0) p.entries.push_back({matrix, block, r, c, M(r, c)});
}

/// A random block-angular SDP: `shared` variables in every block, `local` variables per block;
/// strictly feasible (x0 interior) and bounded (c = A*(Z0) with Z0 ≻ 0).
SdpaProblem random_problem(std::mt19937& rng, int blocks, int n, int shared, int local) {
  std::normal_distribution<double> g(0.0, 1.0);
  auto sym = [&](int k) {
    Eigen::MatrixXd a(k, k);
    for (int i = 0; i < k; ++i)
      for (int j = 0; j < k; ++j) a(i, j) = g(rng);
    return Eigen::MatrixXd(0.5 * (a + a.transpose()));
  };
  const int m = shared + blocks * local;
  SdpaProblem p;
  p.num_variables = m;
  p.block_sizes.assign(blocks, n);
  p.c = Eigen::VectorXd::Zero(m);
  Eigen::VectorXd x0(m);
  for (int i = 0; i < m; ++i) x0(i) = g(rng);
  for (int b = 0; b < blocks; ++b) {
    Eigen::MatrixXd Fx = Eigen::MatrixXd::Zero(n, n);
    Eigen::MatrixXd Zb = sym(n);
    Zb = Zb * Zb.transpose() + Eigen::MatrixXd::Identity(n, n);
    auto var = [&](int i) {
      const Eigen::MatrixXd Fi = sym(n);
      add_sym(p, i + 1, b, Fi);
      Fx += x0(i) * Fi;
      p.c(i) += (Fi.array() * Zb.array()).sum();
    };
    for (int i = 0; i < shared; ++i) var(i);
    for (int i = 0; i < local; ++i) var(shared + b * local + i);
    // F0 = Σ x0_i F_i − I so that F(x0) = I ≻ 0.
    add_sym(p, 0, b, Fx - Eigen::MatrixXd::Identity(n, n));
  }
  return p;
}

std::string to_text(const SdpaProblem& p) {
  std::ostringstream os;
  write_sdpa(os, p, "test");
  return os.str();
}

TEST(SdpaFormat, RoundTripKeepsEveryNumber) {
  std::mt19937 rng(1234);
  SdpaProblem p = random_problem(rng, 3, 4, 2, 2);
  p.objective_offset = 0.125;
  std::istringstream in(to_text(p));
  const SdpaProblem q = read_sdpa(in);
  ASSERT_EQ(q.num_variables, p.num_variables);
  EXPECT_EQ(q.block_sizes, p.block_sizes);
  EXPECT_EQ(q.c, p.c);
  EXPECT_EQ(q.objective_offset, p.objective_offset);
  ASSERT_EQ(q.entries.size(), p.entries.size());
  for (size_t k = 0; k < p.entries.size(); ++k) {
    EXPECT_EQ(q.entries[k].matrix, p.entries[k].matrix);
    EXPECT_EQ(q.entries[k].block, p.entries[k].block);
    EXPECT_EQ(q.entries[k].row, p.entries[k].row);
    EXPECT_EQ(q.entries[k].col, p.entries[k].col);
    EXPECT_EQ(q.entries[k].value, p.entries[k].value);
  }
  EXPECT_EQ(to_text(q), to_text(p));
}

TEST(SdpaFormat, ReadsSeparatorsCommentsAndDiagonalBlocks) {
  std::istringstream in(
      "\"a comment\n* another\n2 =mdim\n2 =nblocks\n{2, -1}\n(1.0, 0.0)\n0 1 1 2 1\n0 2 1 1 -2\n1 1 1 1 1\n"
      "2 1 2 2 1\n2 2 1 1 -1\n");
  const SdpaProblem p = read_sdpa(in);
  EXPECT_EQ(p.num_variables, 2);
  EXPECT_EQ(p.block_sizes, (std::vector<int>{2, -1}));
  EXPECT_EQ(p.entries.size(), 5u);
}

TEST(SdpaFormat, MalformedInputNamesLineAndField) {
  auto message = [](const std::string& text) {
    std::istringstream in(text);
    try {
      read_sdpa(in, "f.dat-s");
    } catch (const std::invalid_argument& e) {
      return std::string(e.what());
    }
    return std::string("no exception");
  };
  EXPECT_THAT(message("2\n1\n2\n1 x\n"), HasSubstr("f.dat-s:4: c[2]"));
  EXPECT_THAT(message("2\n1\n2\n1 0\n3 1 1 1 1\n"), HasSubstr("3 out of range 0..2"));
  EXPECT_THAT(message("1\n1\n2\n1\n1 1 1 3 1\n"), HasSubstr("(1, 3) out of range 1..2"));
  EXPECT_THAT(message("1\n1\n-2\n1\n1 1 1 2 1\n"), HasSubstr("off-diagonal entry in a diagonal block"));
  EXPECT_THAT(message("1\n1\n2\n1\n1 1 1 1 nan\n"), HasSubstr("value is not finite"));
  EXPECT_THAT(message("1\n1\n"), HasSubstr("unexpected end of file"));
}

TEST(SdpGeneric, TinyProblemHasKnownOptimum) {
  // min x1 s.t. [x1 1; 1 x2] ⪰ 0, x2 ≤ 2  →  x1 = 1/2, x2 = 2.
  std::istringstream in("2\n2\n2 -1\n1 0\n0 1 1 2 1\n0 2 1 1 -2\n1 1 1 1 1\n2 1 2 2 1\n2 2 1 1 -1\n");
  const SdpaProblem p = read_sdpa(in);
  const Result r = solve(p);
  ASSERT_EQ(r.status, Status::Optimal) << r.message;
  EXPECT_TRUE(CompareScalars(r.objective, 0.5, 1e-8));
  EXPECT_TRUE(CompareScalars(r.x(1), 2.0, 1e-6));
  EXPECT_LT(r.iterations, 30);
}

TEST(SdpGeneric, RandomBlockAngularAgreesWithCsdp) {
  if (!test::csdp_available()) GTEST_SKIP() << "csdp not installed (/usr/bin/csdp): apt-get install coinor-csdp";
  std::mt19937 rng(1234);
  for (int instance = 0; instance < 4; ++instance) {
    const SdpaProblem p = random_problem(rng, 2 + 3 * instance, 3 + instance, 3, 2);
    const std::string file = temp_path("random" + std::to_string(instance));
    write_sdpa_file(file, p);
    const Result r = solve(p);
    ASSERT_EQ(r.status, Status::Optimal) << r.message;
    const test::CsdpResult c = test::run_csdp(file);
    ASSERT_EQ(c.return_code, 0) << c.output;
    EXPECT_LE(std::abs(r.objective - c.objective), 1e-6 * std::max(1.0, std::abs(c.objective)))
        << "fdtune " << r.objective << " csdp " << c.objective;
    for (double lmin : block_min_eigenvalues(p, r.x)) EXPECT_GE(lmin, -1e-8);
    std::filesystem::remove(file);
  }
}

TEST(SdpGeneric, ThreadCountDoesNotChangeTheResult) {
  std::mt19937 rng(1234);
  const SdpaProblem p = random_problem(rng, 40, 3, 4, 2);
  Options o1, o2;
  o2.threads = 2;
  const Result a = solve(p, o1), b = solve(p, o2);
  ASSERT_EQ(a.status, Status::Optimal);
  ASSERT_EQ(a.iterations, b.iterations);
  EXPECT_TRUE(test::CompareMatrices(a.x, b.x, 1e-10, test::Tolerance::Absolute));
}

TEST(SdpGeneric, InfeasibleReportedByBothSolvers) {
  // x1 ≥ 1 and [x1 1; 1 -x1 + 0.5] ⪰ 0 needs x1 ≤ 0.5 - 1/x1: infeasible for x1 ≥ 1.
  SdpaProblem p;
  p.num_variables = 1;
  p.block_sizes = {2, -1};
  p.c = Eigen::VectorXd::Ones(1);
  p.entries = {{1, 0, 0, 0, 1.0}, {1, 0, 1, 1, -1.0}, {0, 0, 0, 1, -1.0}, {0, 0, 1, 1, -0.5},
               {1, 1, 0, 0, 1.0}, {0, 1, 0, 0, 1.0}};
  const Result r = solve(p);
  EXPECT_EQ(r.status, Status::Infeasible) << to_string(r.status) << " " << r.message;
  if (!test::csdp_available()) GTEST_SKIP() << "csdp not installed (/usr/bin/csdp)";
  const std::string file = temp_path("infeasible");
  write_sdpa_file(file, p);
  const test::CsdpResult c = test::run_csdp(file);
  EXPECT_EQ(c.return_code, 2) << c.output;  // csdp: "dual infeasible" = its dual is our LMI form
  std::filesystem::remove(file);
}

TEST(SdpGeneric, BadProblemsThrowNamingTheValue) {
  SdpaProblem p;
  p.num_variables = 2;
  p.block_sizes = {2};
  p.c = Eigen::VectorXd::Ones(1);
  try {
    solve(p);
    FAIL() << "no exception";
  } catch (const std::invalid_argument& e) {
    EXPECT_THAT(e.what(), HasSubstr("c: has 1 entries, expected num_variables = 2"));
  }
  p.c = Eigen::VectorXd::Ones(2);
  p.entries = {{1, 0, 0, 0, 1.0}};
  try {
    solve(p);
    FAIL() << "no exception";
  } catch (const std::invalid_argument& e) {
    EXPECT_THAT(e.what(), HasSubstr("variable 2: occurs in no block"));
  }
}

}  // namespace
}  // namespace fdtune::sdp
