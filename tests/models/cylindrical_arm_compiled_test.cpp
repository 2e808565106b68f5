// The compiled dynamics path (Options::dynamics = Compiled) against the Simbody reference model.
#include "fdtune/models/cylindrical_arm.h"
#include "fdtune/models/cylindrical_kinematics.h"
#include "fdtune/models/cylindrical_rig.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <iostream>
#include <numbers>
#include <random>
#include <stdexcept>
#include <string>

namespace fdtune::models {
namespace {

using ::testing::HasSubstr;
using Dynamics = CylindricalArmSimulation::Dynamics;

const std::string kModelPath = std::string(FDTUNE_SOURCE_DIR) + "/models/cylindrical_arm.json";
constexpr double kTick = 2.5e-4;  // the rig's driver tick: one RK4 step per tick

CylindricalArmSimulation::Options options(Dynamics d, bool gravity = true, bool damping = true) {
  CylindricalArmSimulation::Options o;
  o.dynamics = d;
  o.fixed_step = kTick;
  o.gravity = gravity;
  o.damping = damping;
  return o;
}

// The 12 state coordinates in four groups of 3: q, v, q̇, v̇.
std::array<double, 12> flat(const ArmState& s) {
  std::array<double, 12> x{};
  for (std::size_t i = 0; i < 3; ++i) {
    x[i] = s.q[i];
    x[3 + i] = s.v[i];
    x[6 + i] = s.q_dot[i];
    x[9 + i] = s.v_dot[i];
  }
  return x;
}

// Both paths at fixed-step RK4 with the same step (0.25 ms) from the rest state at three poses,
// driven by the holding torques plus white (per-tick, so broadband up to 2 kHz) random motor
// torques of 10% of the limit, over 2 s. The two paths evaluate the same ODE to rounding (see
// AccelerationsMatchSimbodyAtRandomStates: ~1e-12 relative, set by the conditioning of the mass
// matrix, rotor vs link inertias), and RK4 with identical steps only propagates those
// differences through the (stable, lightly damped) dynamics: over 8000 steps they should stay
// well below 1e-9 of each group's range (measured ~1.5e-12). Relative error per group (q, v, q̇, v̇)
// = max |compiled − Simbody| over the run / max |Simbody| over the run.
TEST(CylindricalArmCompiled, TrajectoriesMatchSimbodyUnderRandomTorques) {
  const CylindricalArmParameters p = load_cylindrical_arm(kModelPath);
  CylindricalArmSimulation simbody(p, options(Dynamics::Simbody));
  CylindricalArmSimulation compiled(p, options(Dynamics::Compiled));
  const std::array<std::array<double, 3>, 3> poses{{{0.0, 0.4, 1.2}, {1.0, -0.3, 2.2}, {-2.0, 0.9, 0.6}}};
  std::mt19937 rng(20261215);
  std::normal_distribution<double> noise(0.0, 1.0);
  double worst = 0.0;
  const char* names[4] = {"q", "v", "q_dot", "v_dot"};
  for (const auto& pose : poses) {
    std::array<double, 3> hold{};
    const ArmState rest = simbody.equilibrium(pose, &hold);
    simbody.reset(rest);
    compiled.reset(rest);
    std::array<double, 4> diff{}, range{};
    std::array<double, 3> travel{};
    for (int k = 0; k < 8000; ++k) {
      std::array<double, 3> torque{};
      for (std::size_t i = 0; i < 3; ++i) torque[i] = hold[i] + 0.1 * p.joints[i].torque_limit * noise(rng);
      simbody.set_motor_torques(torque);
      compiled.set_motor_torques(torque);
      simbody.advance(kTick);
      compiled.advance(kTick);
      const std::array<double, 12> a = flat(compiled.state()), b = flat(simbody.state());
      for (std::size_t c = 0; c < 12; ++c) {
        diff[c / 3] = std::max(diff[c / 3], std::abs(a[c] - b[c]));
        range[c / 3] = std::max(range[c / 3], std::abs(b[c]));
      }
      for (std::size_t i = 0; i < 3; ++i) travel[i] = std::max(travel[i], std::abs(b[i] - rest.q[i]));
    }
    EXPECT_NEAR(compiled.time(), simbody.time(), 1e-15);
    std::cout << "pose [" << pose[0] << ", " << pose[1] << ", " << pose[2] << "], travel [" << travel[0] << ", "
              << travel[1] << ", " << travel[2] << "] rad:";
    for (std::size_t g = 0; g < 4; ++g) {
      const double rel = diff[g] / range[g];
      worst = std::max(worst, rel);
      std::cout << " " << names[g] << " " << diff[g] << " / " << range[g] << " = " << rel;
    }
    std::cout << "\n";
    EXPECT_GT(*std::max_element(travel.begin(), travel.end()), 1e-3);  // the arm really moves
  }
  std::cout << "compiled vs Simbody RK4 over 3 x 2 s: worst relative state difference " << worst << "\n";
  EXPECT_LT(worst, 1e-9);
}

// Accelerations, energy and tool position at random states (deflected gears, velocities, motor
// torques) against Simbody's realize(Acceleration): relative to each group's magnitude.
TEST(CylindricalArmCompiled, AccelerationsMatchSimbodyAtRandomStates) {
  const CylindricalArmParameters p = load_cylindrical_arm(kModelPath);
  CylindricalArmSimulation simbody(p, options(Dynamics::Simbody));
  CylindricalArmSimulation compiled(p, options(Dynamics::Compiled));
  std::mt19937 rng(42);
  std::uniform_real_distribution<double> angle(-3.0, 3.0), elbow(0.0, std::numbers::pi), unit(-1.0, 1.0);
  double worst_acc = 0.0, worst_energy = 0.0, worst_tool = 0.0;
  for (int k = 0; k < 200; ++k) {
    ArmState s;
    s.q = {angle(rng), angle(rng), elbow(rng)};
    std::array<double, 3> torque{};
    for (std::size_t i = 0; i < 3; ++i) {
      const double r = p.joints[i].gear_ratio;
      s.v[i] = r * (s.q[i] + 2e-3 * unit(rng));
      s.q_dot[i] = 2.0 * unit(rng);
      s.v_dot[i] = r * s.q_dot[i] + 50.0 * unit(rng);
      torque[i] = p.joints[i].torque_limit * unit(rng);
    }
    simbody.reset(s);
    compiled.reset(s);
    simbody.set_motor_torques(torque);
    compiled.set_motor_torques(torque);
    const std::array<double, 6> a = compiled.accelerations(), b = simbody.accelerations();
    for (std::size_t g = 0; g < 2; ++g) {
      double d = 0.0, scale = 0.0;
      for (std::size_t i = 0; i < 3; ++i) {
        d = std::max(d, std::abs(a[3 * g + i] - b[3 * g + i]));
        scale = std::max(scale, std::abs(b[3 * g + i]));
      }
      worst_acc = std::max(worst_acc, d / scale);
    }
    worst_energy = std::max(worst_energy, std::abs(compiled.energy() - simbody.energy()) / std::abs(simbody.energy()));
    const std::array<double, 3> tc = compiled.tool_position(), ts = simbody.tool_position();
    for (std::size_t i = 0; i < 3; ++i) worst_tool = std::max(worst_tool, std::abs(tc[i] - ts[i]));
    if (k == 0)
      std::cout << "state 0: q_ddot compiled [" << a[0] << ", " << a[1] << ", " << a[2] << "] Simbody [" << b[0] << ", "
                << b[1] << ", " << b[2] << "]; v_ddot compiled [" << a[3] << ", " << a[4] << ", " << a[5]
                << "] Simbody [" << b[3] << ", " << b[4] << ", " << b[5] << "]\n";
  }
  std::cout << "200 random states: worst relative acceleration difference " << worst_acc << ", energy " << worst_energy
            << ", tool position " << worst_tool << " m/rad\n";
  EXPECT_LT(worst_acc, 1e-10);
  EXPECT_LT(worst_energy, 1e-12);
  EXPECT_LT(worst_tool, 1e-14);
}

// Acceptance item (energy), now for the compiled path: damping and gravity off, no torques, the
// total energy drifts by less than 1e-6 relative over 10 s. That holds with two RK4 steps per
// driver tick (125 µs); at the rig's one step per tick (250 µs) RK4's own truncation (O(h⁴),
// the Simbody RK4 path has the same) gives ~1e-5, printed and bounded for information.
double energy_drift(const CylindricalArmParameters& p, double step) {
  CylindricalArmSimulation::Options o = options(Dynamics::Compiled, false, false);
  o.fixed_step = step;
  CylindricalArmSimulation sim(p, o);
  ArmState s;  // the initial state of the Simbody energy test in cylindrical_arm_test.cpp
  s.q = {0.2, 0.4, 1.6};
  s.q_dot = {0.5, -0.3, 0.8};
  for (std::size_t i = 0; i < 3; ++i) {
    s.v[i] = p.joints[i].gear_ratio * (s.q[i] + 1e-3);
    s.v_dot[i] = p.joints[i].gear_ratio * s.q_dot[i] * 1.2;
  }
  sim.reset(s);
  const double e0 = sim.energy();
  EXPECT_GT(e0, 0.0);
  double worst = 0.0, elastic_seen = 0.0;
  for (int k = 1; k <= 1000; ++k) {
    sim.advance(0.01);
    worst = std::max(worst, std::abs(sim.energy() - e0) / e0);
    for (std::size_t i = 0; i < 3; ++i) elastic_seen = std::max(elastic_seen, std::abs(sim.gear_deflection()[i]));
  }
  std::cout << "compiled, RK4 step " << step << " s: energy " << e0 << " J, max relative drift over 10 s " << worst
            << "\n";
  EXPECT_NEAR(sim.time(), 10.0, 1e-12);
  EXPECT_GT(elastic_seen, 5e-4);  // the gears really oscillate
  EXPECT_GT(std::abs(sim.state().v[0] - s.v[0]), 20.0);  // several wave-generator turns
  return worst;
}

TEST(CylindricalArmCompiled, EnergyIsConservedWithoutDampingAndGravity) {
  const CylindricalArmParameters p = load_cylindrical_arm(kModelPath);
  EXPECT_LT(energy_drift(p, kTick / 2), 1e-6);
  EXPECT_LT(energy_drift(p, kTick), 1e-4);
}

// The rest state and holding torques are the same on both paths, and the compiled arm stays at
// rest under them (as EquilibriumHoldsAgainstGravity for Simbody).
TEST(CylindricalArmCompiled, EquilibriumMatchesSimbodyAndHolds) {
  const CylindricalArmParameters p = load_cylindrical_arm(kModelPath);
  CylindricalArmSimulation simbody(p, options(Dynamics::Simbody));
  CylindricalArmSimulation compiled(p, options(Dynamics::Compiled));
  double worst_v = 0.0, worst_hold = 0.0;
  for (const std::array<double, 3>& q : {std::array<double, 3>{0.3, 0.9, 1.4}, {-1.0, -0.4, 2.5}, {2.0, 1.2, 0.2}}) {
    std::array<double, 3> hold_s{}, hold_c{};
    const ArmState a = simbody.equilibrium(q, &hold_s), b = compiled.equilibrium(q, &hold_c);
    for (std::size_t i = 0; i < 3; ++i) {
      worst_v = std::max(worst_v, std::abs(a.v[i] - b.v[i]) / std::max(1.0, std::abs(a.v[i])));
      worst_hold = std::max(worst_hold, std::abs(hold_s[i] - hold_c[i]));
    }
  }
  std::cout << "equilibrium: worst motor-angle difference " << worst_v << " (relative), holding torque " << worst_hold
            << " N·m\n";
  EXPECT_LT(worst_v, 1e-13);
  EXPECT_LT(worst_hold, 1e-12);

  std::array<double, 3> hold{};
  const ArmState rest = compiled.equilibrium({0.3, 0.9, 1.4}, &hold);
  compiled.reset(rest);
  EXPECT_GT(std::abs(compiled.gear_deflection()[1]), 1e-4);
  compiled.set_motor_torques(hold);
  compiled.advance(0.5);
  const ArmState after = compiled.state();
  for (std::size_t i = 0; i < 3; ++i) {
    EXPECT_NEAR(after.q[i], rest.q[i], 1e-9) << "joint " << i;
    EXPECT_NEAR(after.v[i], rest.v[i], 1e-7) << "motor " << i;
    EXPECT_NEAR(after.q_dot[i], 0.0, 1e-8) << "joint " << i;
  }
  compiled.reset(rest);  // reset() zeroes the torques: without them it falls
  compiled.advance(0.1);
  EXPECT_GT(std::abs(compiled.state().q[1] - rest.q[1]), 1e-3);
}

// The rig's rest state (drivers preloaded with the holding torques) is the same with both paths,
// and a held command keeps either at rest; a small step response agrees between the paths.
TEST(CylindricalArmCompiled, RigRestAndStepAgreeWithSimbody) {
  const CylindricalArmParameters p = load_cylindrical_arm(kModelPath);
  CylindricalRigOptions o;
  o.gains = default_driver_gains(p);
  o.quantize = false;
  o.simulation = options(Dynamics::Simbody);
  CylindricalRig simbody(p, o);
  o.simulation.dynamics = Dynamics::Compiled;
  CylindricalRig compiled(p, o);
  const Eigen::Vector3d y0(0.35, 0.0, 0.30);
  simbody.reset(y0);
  compiled.reset(y0);
  const std::array<double, 12> a = flat(compiled.simulation().state()), b = flat(simbody.simulation().state());
  double rest_diff = 0.0;
  for (std::size_t c = 0; c < 12; ++c) rest_diff = std::max(rest_diff, std::abs(a[c] - b[c]));
  const ArmState rest = compiled.simulation().state();
  const Eigen::Vector3d sagged = forward_kinematics(compiled.geometry(), Eigen::Vector3d(rest.q[0], rest.q[1], rest.q[2]));
  double held = 0.0, step_diff = 0.0, step_motion = 0.0;
  for (int k = 0; k < 200; ++k) {
    const Eigen::Vector3d yc = compiled.step(y0), ys = simbody.step(y0);
    held = std::max({held, (yc - sagged).cwiseAbs().maxCoeff(), (ys - sagged).cwiseAbs().maxCoeff()});
  }
  const Eigen::Vector3d u = y0 + Eigen::Vector3d(2e-3, 5e-3, 2e-3);
  for (int k = 0; k < 300; ++k) {
    const Eigen::Vector3d yc = compiled.step(u), ys = simbody.step(u);
    step_diff = std::max(step_diff, (yc - ys).cwiseAbs().maxCoeff());
    step_motion = std::max(step_motion, (ys - y0).cwiseAbs().maxCoeff());
  }
  std::cout << "rig: rest-state difference " << rest_diff << ", held worst |y - FK(q_rest)| " << held
            << ", step response max |y_compiled - y_Simbody| " << step_diff << " (motion " << step_motion << ")\n";
  EXPECT_LT(rest_diff, 1e-12);
  EXPECT_LT(held, 1e-9);
  EXPECT_GT(step_motion, 1e-3);
  EXPECT_LT(step_diff, 1e-10);
}

TEST(CylindricalArmCompiled, RejectsCompiledWithoutFixedStep) {
  const CylindricalArmParameters p = load_cylindrical_arm(kModelPath);
  CylindricalArmSimulation::Options o;
  o.dynamics = Dynamics::Compiled;
  try {
    CylindricalArmSimulation sim(p, o);
    FAIL() << "no std::invalid_argument thrown";
  } catch (const std::invalid_argument& e) {
    EXPECT_THAT(e.what(), HasSubstr("fixed_step"));
  }
}

}  // namespace
}  // namespace fdtune::models
