// The generic path on badly scaled input: a Newton matrix singular to working precision
// (dependent variables of very different scale) and the robotic-arm LMIs without their
// congruence scaling reach the requested gap and csdp's optimum on the same SDPA file.
#include "fdtune/engine/sdp/problem.h"
#include "fdtune/engine/sdp/sdpa_format.h"

#include "sdp_csdp_util.h"
#include "sdp_unscaled_instance.h"

#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <sstream>
#include <string>

namespace fdtune::sdp {
namespace {

std::string temp_path(const std::string& name) {
  return (std::filesystem::temp_directory_path() / ("fdtune_sdp_unscaled_" + name + ".dat-s")).string();
}

/// min x1 + 1e6 x3 s.t. [x1 + 1e6 x3, 1; 1, x2] ⪰ 0, x2 ≤ 2, x1 + 1e6 x3 ≥ -10: x3 is x1 scaled
/// by 1e6, so the Newton matrix is singular (both shared: in two blocks). Optimum 1/2.
SdpaProblem dependent_variables() {
  std::istringstream in(
      "3\n2\n2 -2\n1 0 1000000\n0 1 1 2 -1\n0 2 1 1 -2\n0 2 2 2 -10\n1 1 1 1 1\n1 2 2 2 1\n2 1 2 2 1\n"
      "2 2 1 1 -1\n3 1 1 1 1000000\n3 2 2 2 1000000\n");
  return read_sdpa(in);
}

/// Optimal, within the requested gap, feasible, and at csdp's optimum (when csdp is installed).
void expect_solved_as_csdp(const SdpaProblem& p, const std::string& name, double offset, double tolerance) {
  Options o;
  const Result r = solve(p, o);
  ASSERT_EQ(r.status, Status::Optimal) << r.message << " (gap " << r.gap << ", " << r.iterations << " iterations)";
  EXPECT_LE(r.gap, o.gap_tolerance);
  EXPECT_LE(r.primal_residual, o.feasibility_tolerance);
  EXPECT_LE(r.dual_residual, o.feasibility_tolerance);
  for (double lmin : block_min_eigenvalues(p, r.x)) EXPECT_GE(lmin, -1e-7);
  if (!test::csdp_available()) GTEST_SKIP() << "csdp not installed (/usr/bin/csdp): apt-get install coinor-csdp";
  const std::string file = temp_path(name);
  write_sdpa_file(file, p);
  const test::CsdpResult c = test::run_csdp(file);
  std::filesystem::remove(file);
  ASSERT_EQ(c.return_code, 0) << c.output;
  const double csdp = c.objective + offset;
  EXPECT_LE(std::abs(r.objective - csdp), tolerance * std::max(1.0, std::abs(csdp)))
      << "fdtune " << r.objective << " csdp " << csdp;
}

TEST(SdpUnscaled, DependentVariablesOfDifferentScale) {
  const SdpaProblem p = dependent_variables();
  const Result r = solve(p);
  ASSERT_EQ(r.status, Status::Optimal) << r.message;
  EXPECT_NEAR(r.objective, 0.5, 1e-7);
  EXPECT_NEAR(r.x(0) + 1e6 * r.x(2), 0.5, 1e-6);
  expect_solved_as_csdp(p, "dependent", 0.0, 1e-6);
}

TEST(SdpUnscaled, ArmLmisThreePointsOrder18) {
  const test::UnscaledInstance inst = test::unscaled_arm_instance(3, 12, 6);
  expect_solved_as_csdp(inst.sdpa.sdpa, "arm_3x12", inst.sdpa.sdpa.objective_offset, 1e-6);
}

TEST(SdpUnscaled, ArmLmisTwoPointsLowOrder) {
  const test::UnscaledInstance inst = test::unscaled_arm_instance(2, 30, 4);
  expect_solved_as_csdp(inst.sdpa.sdpa, "arm_2x30", inst.sdpa.sdpa.objective_offset, 1e-6);
}

}  // namespace
}  // namespace fdtune::sdp
