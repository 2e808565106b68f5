#include "fdtune/models/cylindrical_rig.h"

#include "fdtune/engine/types.h"

#include <algorithm>
#include <cmath>

namespace fdtune::models {
namespace {

CylindricalArmGeometry geometry_of(const CylindricalArmParameters& p) {
  CylindricalArmGeometry g;
  g.l1 = p.l1;
  g.l2 = p.l2;
  g.l3 = p.l3;
  return g;
}

MotorDriverConfig driver_config(const CylindricalRigOptions& o, const ArmJointParameters& j) {
  if (!(o.outer_sample_time > 0.0) || !std::isfinite(o.outer_sample_time))
    throw_invalid("outer_sample_time", "must be finite and > 0 s, got " + format_number(o.outer_sample_time));
  if (o.driver_ticks_per_sample < 2)
    throw_invalid("driver_ticks_per_sample",
                  "must be ≥ 2 (the driver runs faster than the outer loop), got " +
                      std::to_string(o.driver_ticks_per_sample));
  MotorDriverConfig c;
  c.sample_time = o.outer_sample_time / o.driver_ticks_per_sample;
  c.torque_limit = j.torque_limit;
  return c;
}

}  // namespace

std::array<MotorDriverGains, 3> default_driver_gains(const CylindricalArmParameters& p) {
  // Link inertias about each joint axis at the mid-range pose r = (l2 + l3)/2, h = l1 (point-mass
  // estimates; the motor loop is collocated, so the exact value only shapes the bandwidth).
  const double reach = 0.5 * (p.l2 + p.l3);
  const double m_fore = p.links[2].mass + p.tool_mass;
  const double link_inertia[3] = {
      p.links[0].inertia_axis + (p.links[1].mass + m_fore + p.joints[2].rotor_mass) * reach * reach,
      p.links[1].inertia_axis + p.links[1].mass * p.links[1].com_distance * p.links[1].com_distance +
          (m_fore + p.joints[2].rotor_mass) * reach * reach,
      p.links[2].inertia_axis + p.links[2].mass * p.links[2].com_distance * p.links[2].com_distance +
          p.tool_mass * p.l3 * p.l3};
  std::array<MotorDriverGains, 3> gains{};
  const double w = 300.0;  // rad/s
  for (std::size_t i = 0; i < 3; ++i) {
    const double r = p.joints[i].gear_ratio;
    const double j = p.joints[i].rotor_inertia + link_inertia[i] / (r * r);
    gains[i].kp = j * w * w;
    gains[i].kd = 2.0 * 0.7 * j * w;
    gains[i].ki = gains[i].kp * w / 10.0;
    gains[i].derivative_filter = 1.0 / (10.0 * w);
  }
  return gains;
}

CylindricalRig::CylindricalRig(const CylindricalArmParameters& parameters, const CylindricalRigOptions& options)
    : parameters_(parameters),
      options_(options),
      geometry_(geometry_of(parameters)),
      simulation_(parameters, options.simulation),
      drivers_{MotorDriver(driver_config(options, parameters.joints[0]), options.gains[0]),
               MotorDriver(driver_config(options, parameters.joints[1]), options.gains[1]),
               MotorDriver(driver_config(options, parameters.joints[2]), options.gains[2])} {
  geometry_.validate();
}

void CylindricalRig::set_compensation(std::function<std::array<double, 3>(const std::array<double, 3>&)> phi) {
  compensation_ = std::move(phi);
}

void CylindricalRig::reset(const Eigen::Vector3d& y0) { reset_joints(inverse_kinematics(geometry_, y0)); }

std::array<double, 3> CylindricalRig::read_encoders(const std::array<double, 3>& angles, bool motor) const {
  std::array<double, 3> out = angles;
  if (options_.quantize)
    for (std::size_t i = 0; i < 3; ++i)
      out[i] = quantize_angle(angles[i], motor ? parameters_.joints[i].motor_encoder_counts : parameters_.joints[i].joint_encoder_counts);
  return out;
}

Eigen::Vector3d CylindricalRig::measured_joint_angles() const {
  const std::array<double, 3> q = read_encoders(simulation_.state().q, false);
  return Eigen::Vector3d(q[0], q[1], q[2]);
}

Eigen::Vector3d CylindricalRig::measured_output() const { return forward_kinematics(geometry_, measured_joint_angles()); }

Eigen::Vector3d CylindricalRig::measured_motor_angles() const {
  const std::array<double, 3> v = read_encoders(simulation_.state().v, true);
  return Eigen::Vector3d(v[0], v[1], v[2]);
}

void CylindricalRig::reset_joints(const Eigen::Vector3d& q_ref) {
  for (Eigen::Index i = 0; i < 3; ++i)
    if (!std::isfinite(q_ref[i])) throw_invalid("q0[" + std::to_string(i) + "]", "is not finite");
  // Find the rest state whose motor angles equal the references R·q_ref (+ φ), so that the
  // drivers start with zero error and the integrators hold the gravity load.
  std::array<double, 3> q{q_ref[0], q_ref[1], q_ref[2]};
  std::array<double, 3> hold{};
  ArmState rest;
  for (int it = 0; it < 20; ++it) {
    rest = simulation_.equilibrium(q, &hold);
    std::array<double, 3> target{};
    const std::array<double, 3> phi = compensation_ ? compensation_(rest.v) : std::array<double, 3>{};
    double change = 0.0;
    for (std::size_t i = 0; i < 3; ++i) {
      target[i] = parameters_.joints[i].gear_ratio * q_ref[static_cast<Eigen::Index>(i)] + phi[i];
      const double dq = (target[i] - rest.v[i]) / parameters_.joints[i].gear_ratio;
      q[i] += dq;
      change = std::max(change, std::abs(dq));
    }
    if (change < 1e-15) break;
  }
  rest = simulation_.equilibrium(q, &hold);
  saturated_ = false;
  saturation_ticks_ = {};
  longest_saturation_ticks_ = {};
  simulation_.reset(rest, 0.0);
  simulation_.set_motor_torques(hold);
  const std::array<double, 3> v = read_encoders(rest.v, true);
  for (std::size_t i = 0; i < 3; ++i) {
    drivers_[i].reset(v[i], hold[i]);
  }
}

Eigen::Vector3d CylindricalRig::step(const Eigen::Vector3d& u) {
  return forward_kinematics(geometry_, step_joints(inverse_kinematics(geometry_, u)));
}

Eigen::Vector3d CylindricalRig::step_joints(const Eigen::Vector3d& q_ref) {
  const double dt = options_.outer_sample_time / options_.driver_ticks_per_sample;
  for (int tick = 0; tick < options_.driver_ticks_per_sample; ++tick) {
    const std::array<double, 3> measured = read_encoders(simulation_.state().v, true);
    const std::array<double, 3> phi = compensation_ ? compensation_(measured) : std::array<double, 3>{};
    std::array<double, 3> torque{};
    for (std::size_t i = 0; i < 3; ++i) {
      const ArmJointParameters& j = parameters_.joints[i];
      torque[i] = drivers_[i].update(j.gear_ratio * q_ref[static_cast<Eigen::Index>(i)] + phi[i], measured[i]);
      const bool at_limit = std::abs(torque[i]) >= j.torque_limit;
      saturated_ = saturated_ || at_limit;
      saturation_ticks_[i] = at_limit ? saturation_ticks_[i] + 1 : 0;
      longest_saturation_ticks_[i] = std::max(longest_saturation_ticks_[i], saturation_ticks_[i]);
    }
    simulation_.set_motor_torques(torque);
    simulation_.advance(dt);
  }
  return measured_joint_angles();
}

std::array<double, 3> CylindricalRig::longest_saturation_s() const {
  const double dt = options_.outer_sample_time / options_.driver_ticks_per_sample;
  std::array<double, 3> out{};
  for (std::size_t i = 0; i < 3; ++i) out[i] = longest_saturation_ticks_[i] * dt;
  return out;
}

}  // namespace fdtune::models
