#include "fdtune/models/simbody_check.h"

#include <gtest/gtest.h>

TEST(SimbodyCheck, ConservativePendulumKeepsItsEnergy) {
  const auto r = fdtune::models::double_pendulum_energy_drift(5.0, 1e-9);
  EXPECT_EQ(r.steps, 500);
  EXPECT_GT(std::abs(r.initial_energy), 1.0);
  EXPECT_LT(r.max_relative_drift, 1e-6) << "initial energy " << r.initial_energy;
}
