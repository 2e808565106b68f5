#pragma once
// The cylindrical arm as seen by the 1 kHz outer loop (robotic-arm paper, Fig. 2): a tool-space
// command u = [r; θ; h] goes through the inverse kinematics to joint references, R·q_ref (plus an
// optional motor-reference offset φ) to the three motor drivers, which run at their own faster
// rate on quantised motor encoders; the outer loop reads the quantised joint encoders and returns
// y = FK(q). This is the plant P whose FRF the paper measures (Fig. 5).

#include "fdtune/models/cylindrical_arm.h"
#include "fdtune/models/cylindrical_kinematics.h"
#include "fdtune/models/motor_driver.h"

#include <Eigen/Core>

#include <array>
#include <functional>
#include <memory>

namespace fdtune::models {

struct CylindricalRigOptions {
  double outer_sample_time = 1e-3;           ///< s, outer loop period
  int driver_ticks_per_sample = 4;           ///< driver rate = ticks / outer_sample_time (≥ 2)
  std::array<MotorDriverGains, 3> gains{};   ///< per joint (motor side); see default_driver_gains()
  CylindricalArmSimulation::Options simulation{};
  bool quantize = true;                      ///< false: ideal encoders (for noise-free checks)
};

/// Motor PID gains that give each joint a collocated motor loop of about 300 rad/s bandwidth on
/// the rotor plus the reflected link inertia at a mid-range pose.
std::array<MotorDriverGains, 3> default_driver_gains(const CylindricalArmParameters& parameters);

class CylindricalRig {
 public:
  CylindricalRig(const CylindricalArmParameters& parameters, const CylindricalRigOptions& options);

  /// Puts the arm at rest at tool position y0 = [r; θ; h] (gears loaded by gravity, drivers'
  /// integrators preloaded with the holding torques); time restarts at 0.
  void reset(const Eigen::Vector3d& y0);
  /// Same at joint angles q0 (rad).
  void reset_joints(const Eigen::Vector3d& q0);
  /// Applies u for one outer period and returns the measured y = FK(quantised q) at its end.
  Eigen::Vector3d step(const Eigen::Vector3d& u);
  /// Joint-space step: the drivers follow R·q_ref (+ φ) for one outer period; returns the
  /// measured (quantised) joint angles q (rad) at its end.
  Eigen::Vector3d step_joints(const Eigen::Vector3d& q_ref);
  /// y = FK(q) from the joint encoders now (quantised unless disabled).
  Eigen::Vector3d measured_output() const;
  /// Joint angles q as the joint encoders read them now (rad, quantised unless disabled).
  Eigen::Vector3d measured_joint_angles() const;
  /// Motor angles v as the motor encoders read them now (rad, quantised unless disabled).
  Eigen::Vector3d measured_motor_angles() const;

  /// Motor-reference offset φ(v) (rad, motor side) added to R·q_ref, evaluated at the measured
  /// motor angles; −ε̂(v) cancels a kinematic error ε (eq. 5: R·q = v + ε(v)). Empty = none.
  void set_compensation(std::function<std::array<double, 3>(const std::array<double, 3>& v)> phi);

  double time() const { return simulation_.time(); }
  /// Outer-loop period (s).
  double outer_sample_time() const { return options_.outer_sample_time; }
  /// Whether any driver's torque reached its limit since the last reset().
  bool saturated() const { return saturated_; }
  /// Per driver, the longest run of consecutive driver ticks at the torque limit since the last
  /// reset() (s; 0: never saturated).
  std::array<double, 3> longest_saturation_s() const;
  const CylindricalArmParameters& parameters() const { return parameters_; }
  const CylindricalArmSimulation& simulation() const { return simulation_; }
  CylindricalArmSimulation& simulation() { return simulation_; }
  const CylindricalArmGeometry& geometry() const { return geometry_; }
  std::array<MotorDriver, 3>& drivers() { return drivers_; }

 private:
  CylindricalArmParameters parameters_;
  CylindricalRigOptions options_;
  CylindricalArmGeometry geometry_;
  CylindricalArmSimulation simulation_;
  std::array<MotorDriver, 3> drivers_;
  std::function<std::array<double, 3>(const std::array<double, 3>&)> compensation_;
  bool saturated_ = false;
  std::array<int, 3> saturation_ticks_{}, longest_saturation_ticks_{};  // current and longest run per driver

  /// Angles as the motor (motor = true) or joint encoders read them.
  std::array<double, 3> read_encoders(const std::array<double, 3>& angles, bool motor) const;
};

}  // namespace fdtune::models
