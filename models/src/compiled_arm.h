#pragma once
// Private to models/: the cylindrical arm's equations of motion evaluated directly (no Simbody),
// used by CylindricalArmSimulation when Options::dynamics == Compiled. The same tree as the
// Simbody model in cylindrical_arm.cpp (3 links and 3 rotors on pin joints, same frames and mass
// properties), the same transmission force, gravity, friction and fixed-step RK4. Included by
// the C++17 Simbody TU, so this header has neither Simbody nor Eigen types.

#include "fdtune/models/cylindrical_arm.h"

#include <array>
#include <memory>

namespace fdtune::models {

class CompiledArm {
 public:
  /// fixed_step > 0 (s): the RK4 step bound, as in CylindricalArmSimulation::Options.
  CompiledArm(const CylindricalArmParameters& parameters, bool gravity, bool damping, double fixed_step);
  ~CompiledArm();
  CompiledArm(const CompiledArm&) = delete;
  CompiledArm& operator=(const CompiledArm&) = delete;

  void reset(const ArmState& state, double time);
  void set_motor_torques(const std::array<double, 3>& torques);
  /// Integrates to time() + dt with ceil(dt / fixed_step) equal RK4 steps (dt > 0 checked by the caller).
  void advance(double dt);

  double time() const;
  ArmState state() const;
  /// Kinetic + gravitational (zero at the base origin) + gear elastic energy (J), as Simbody's calcEnergy.
  double energy() const;
  /// Tool point [r; θ; h] from the body poses.
  std::array<double, 3> tool_position() const;
  /// [q̈ (3); v̈ (3)] (rad/s²) at the current state and motor torques.
  std::array<double, 6> accelerations() const;
  /// Generalised gravity forces on the three link coordinates at link angles q (N·m; the applied
  /// force, so the gear must supply −g at rest).
  std::array<double, 3> link_gravity_forces(const std::array<double, 3>& q) const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace fdtune::models
