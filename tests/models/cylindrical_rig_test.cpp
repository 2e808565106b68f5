#include "fdtune/models/cylindrical_rig.h"
#include "fdtune/models/workflows.h"

#include "test_utilities.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <iostream>
#include <random>
#include <stdexcept>
#include <string>

namespace fdtune::models {
namespace {

using ::testing::HasSubstr;

const std::string kModelPath = std::string(FDTUNE_SOURCE_DIR) + "/models/cylindrical_arm.json";

CylindricalRigOptions rig_options(const CylindricalArmParameters& p) {
  CylindricalRigOptions o;
  o.gains = default_driver_gains(p);
  o.simulation.accuracy = 1e-7;
  return o;
}

// From rest at y0 the held command keeps the arm at rest: the drivers start at zero error and
// their integrators hold gravity. y differs from y0 by the gravity sag of the gears, which the
// motor loop cannot see (it controls v, not q): y = FK(q_rest) up to encoder resolution.
TEST(CylindricalRig, HoldsTheArmAtRest) {
  const CylindricalArmParameters p = load_cylindrical_arm(kModelPath);
  CylindricalRig rig(p, rig_options(p));
  const Eigen::Vector3d y0(0.35, 0.0, 0.30);
  rig.reset(y0);
  const ArmState rest = rig.simulation().state();
  const Eigen::Vector3d sagged = forward_kinematics(rig.geometry(), Eigen::Vector3d(rest.q[0], rest.q[1], rest.q[2]));
  double worst = 0.0;
  for (int k = 0; k < 200; ++k) worst = std::max(worst, (rig.step(y0) - sagged).cwiseAbs().maxCoeff());
  std::cout << "held at rest: gravity sag " << (sagged - y0).transpose() << ", worst |y - FK(q_rest)| " << worst
            << "\n";
  EXPECT_LT(worst, 2e-5);  // joint encoder counts (6e-6 rad) times the reach, plus motor-count limit cycles
  EXPECT_GT((sagged - y0).norm(), 1e-4);  // the sag is real
}

// The paper's Fig. 5: DC gain ≈ I from u to y. A small step in each direction moves y by the
// step (±5%) after 0.6 s and the other two coordinates by less than 5% of it.
TEST(CylindricalRig, StaticGainIsAboutIdentity) {
  const CylindricalArmParameters p = load_cylindrical_arm(kModelPath);
  CylindricalRigOptions o = rig_options(p);
  o.quantize = false;
  CylindricalRig rig(p, o);
  const Eigen::Vector3d y0(0.35, 0.0, 0.30);
  const Eigen::Vector3d steps(2e-3, 5e-3, 2e-3);
  Eigen::Matrix3d gain;
  const auto start = std::chrono::steady_clock::now();
  double simulated = 0.0;
  for (int dir = 0; dir < 3; ++dir) {
    rig.reset(y0);
    Eigen::Vector3d base = y0;
    for (int k = 0; k < 100; ++k) base = rig.step(y0);
    Eigen::Vector3d u = y0;
    u[dir] += steps[dir];
    Eigen::Vector3d y = base;
    for (int k = 0; k < 600; ++k) y = rig.step(u);
    simulated += rig.time();
    gain.col(dir) = (y - base) / steps[dir];
  }
  const double wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  std::cout << "static gain u -> y:\n" << gain << "\nreal-time factor " << simulated / wall << " (" << simulated
            << " s simulated in " << wall << " s)\n";
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) EXPECT_NEAR(gain(i, j), i == j ? 1.0 : 0.0, 0.05) << "(" << i << "," << j << ")";
}

TEST(CylindricalRig, RejectsBadOptions) {
  const CylindricalArmParameters p = load_cylindrical_arm(kModelPath);
  CylindricalRigOptions o = rig_options(p);
  o.driver_ticks_per_sample = 1;
  try {
    CylindricalRig rig(p, o);
    FAIL() << "no exception";
  } catch (const std::invalid_argument& e) {
    EXPECT_THAT(e.what(), HasSubstr("driver_ticks_per_sample: must be ≥ 2"));
  }
  CylindricalRig rig(p, rig_options(p));
  try {
    rig.reset(Eigen::Vector3d(0.9, 0.0, 0.3));
    FAIL() << "no exception";
  } catch (const std::invalid_argument& e) {
    EXPECT_THAT(e.what(), HasSubstr("r = 0.9 m"));
  }
}


// The fixed-step RK4 integrator (no restart per driver tick) reproduces the error-controlled
// reference under a broadband command: max |y_fixed − y_variable| over 2 s below 1e-8 m or rad
// (the excitation moves y by ~1e-3).
TEST(CylindricalRig, FixedStepIntegratorMatchesTheVariableStepReference) {
  const CylindricalArmParameters p = load_cylindrical_arm(kModelPath);
  CylindricalRigOptions reference = rig_options(p);
  reference.quantize = false;
  reference.simulation.accuracy = 1e-9;
  CylindricalRigOptions fast = reference;
  fast.simulation.fixed_step = 2.5e-4;
  CylindricalRig a(p, reference), b(p, fast);
  const Eigen::Vector3d y0(0.45, 0.0, 0.25);
  a.reset(y0);
  b.reset(y0);
  std::mt19937 rng(7);
  std::normal_distribution<double> noise(0.0, 1.0);
  double worst = 0.0, motion = 0.0, wall_a = 0.0, wall_b = 0.0;
  const Eigen::Vector3d scale(1e-3, 2e-3, 1e-3);
  for (int k = 0; k < 2000; ++k) {
    const Eigen::Vector3d u = y0 + scale.cwiseProduct(Eigen::Vector3d(noise(rng), noise(rng), noise(rng)));
    auto t0 = std::chrono::steady_clock::now();
    const Eigen::Vector3d ya = a.step(u);
    auto t1 = std::chrono::steady_clock::now();
    const Eigen::Vector3d yb = b.step(u);
    auto t2 = std::chrono::steady_clock::now();
    wall_a += std::chrono::duration<double>(t1 - t0).count();
    wall_b += std::chrono::duration<double>(t2 - t1).count();
    worst = std::max(worst, (ya - yb).cwiseAbs().maxCoeff());
    motion = std::max(motion, (ya - y0).cwiseAbs().maxCoeff());
  }
  std::cout << "fixed-step vs variable-step: max |dy| " << worst << " (motion " << motion << "); real-time factor "
            << a.time() / wall_a << " (variable) vs " << b.time() / wall_b << " (fixed)\n";
  EXPECT_GT(motion, 1e-4);
  EXPECT_LT(worst, 1e-8) << "fixed " << worst << " vs tolerance 1e-8";
}

// The longest saturation episode per driver: none while the arm is held; a 5 cm step in r drives
// at least one driver to its torque limit for a whole number of driver ticks, no longer than the
// run, never shrinking as the run goes on; a reset clears it.
TEST(CylindricalRig, LongestSaturationEpisodePerDriver) {
  const CylindricalArmParameters p = load_cylindrical_arm(kModelPath);
  CylindricalRig rig(p, standard_rig_options(p));
  const Eigen::Vector3d y0(0.35, 0.0, 0.30);
  rig.reset(y0);
  for (int k = 0; k < 100; ++k) rig.step(y0);
  EXPECT_FALSE(rig.saturated());
  for (double s : rig.longest_saturation_s()) EXPECT_EQ(s, 0.0);
  const Eigen::Vector3d far = y0 + Eigen::Vector3d(0.05, 0.0, 0.0);
  for (int k = 0; k < 20; ++k) rig.step(far);
  const std::array<double, 3> early = rig.longest_saturation_s();
  for (int k = 0; k < 280; ++k) rig.step(far);
  const std::array<double, 3> late = rig.longest_saturation_s();
  const double tick = rig.outer_sample_time() / standard_rig_options(p).driver_ticks_per_sample;
  std::cout << "longest saturation after a 5 cm step: " << late[0] * 1e3 << ", " << late[1] * 1e3 << ", " << late[2] * 1e3 << " ms\n";
  EXPECT_TRUE(rig.saturated());
  EXPECT_GT(*std::max_element(late.begin(), late.end()), 0.0);
  for (std::size_t i = 0; i < 3; ++i) {
    EXPECT_LE(late[i], 0.3 + 1e-12) << i;
    EXPECT_GE(late[i], early[i]) << i;
    EXPECT_NEAR(late[i] / tick, std::round(late[i] / tick), 1e-9) << i;
  }
  rig.reset(y0);
  for (double s : rig.longest_saturation_s()) EXPECT_EQ(s, 0.0);
}

}  // namespace
}  // namespace fdtune::models
