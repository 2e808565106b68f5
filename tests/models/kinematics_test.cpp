#include "fdtune/models/cylindrical_kinematics.h"

#include "test_utilities.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <numbers>

namespace fdtune::models {
namespace {

using test::CompareMatrices;
using test::Tolerance;

TEST(CylindricalKinematics, InverseThenForwardReturnsThePointOverTheWorkingVolume) {
  const CylindricalArmGeometry g;
  int n = 0;
  double worst = 0.0;
  for (double r = 0.15; r <= 0.55 + 1e-12; r += 0.02)
    for (double h = g.l1 - 0.125; h <= g.l1 + 0.125 + 1e-12; h += 0.0125)
      for (double theta : {-2.0, 0.0, 1.3}) {
        const Eigen::Vector3d y(r, theta, h);
        const Eigen::Vector3d q = inverse_kinematics(g, y);
        EXPECT_GE(q[2], 0.0);
        EXPECT_LE(q[2], std::numbers::pi);
        const Eigen::Vector3d back = forward_kinematics(g, q);
        worst = std::max(worst, (back - y).cwiseAbs().maxCoeff());
        ++n;
      }
  EXPECT_GT(n, 1000);
  EXPECT_LT(worst, 1e-12) << "worst FK∘IK error over " << n << " points";
}

TEST(CylindricalKinematics, ForwardThenInverseReturnsTheJoints) {
  const CylindricalArmGeometry g;
  for (double q2 = 0.3; q2 < 2.8; q2 += 0.25)
    for (double q3 = 0.2; q3 < 3.0; q3 += 0.25) {
      const Eigen::Vector3d q(0.4, q2, q3);
      EXPECT_TRUE(CompareMatrices(inverse_kinematics(g, forward_kinematics(g, q)), q, 1e-9, Tolerance::Absolute));
    }
}

TEST(CylindricalKinematics, KnownPose) {
  // q2 = π/2 puts the upper arm horizontal; q3 = π/2 folds the forearm straight down.
  const CylindricalArmGeometry g{0.3, 0.35, 0.25};
  const Eigen::Vector3d y = forward_kinematics(g, Eigen::Vector3d(0.1, std::numbers::pi / 2, std::numbers::pi / 2));
  EXPECT_TRUE(CompareMatrices(y, Eigen::Vector3d(0.35, 0.1, 0.05), 1e-15, Tolerance::Absolute));
}

TEST(CylindricalKinematics, UnreachablePointIsRejectedWithItsCoordinates) {
  const CylindricalArmGeometry g;
  try {
    inverse_kinematics(g, Eigen::Vector3d(0.9, 0.0, 0.3));
    FAIL() << "accepted an unreachable point";
  } catch (const std::invalid_argument& e) {
    EXPECT_THAT(e.what(), ::testing::HasSubstr("position: r = 0.9 m, h = 0.3 m is out of reach"));
  }
  try {
    cartesian_to_cylindrical(Eigen::Vector3d(0.0, 0.0, 0.2));
    FAIL();
  } catch (const std::invalid_argument& e) {
    EXPECT_THAT(e.what(), ::testing::HasSubstr("on the arm's axis"));
  }
  CylindricalArmGeometry bad;
  bad.l2 = -1;
  EXPECT_THROW(bad.validate(), std::invalid_argument);
}

TEST(CylindricalKinematics, ToolSpaceRoundTrip) {
  const Eigen::Vector3d y(0.42, -1.1, 0.25);
  EXPECT_TRUE(CompareMatrices(cartesian_to_cylindrical(cylindrical_to_cartesian(y)), y, 1e-15, Tolerance::Absolute));
}

}  // namespace
}  // namespace fdtune::models
