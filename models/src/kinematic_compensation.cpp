#include "fdtune/models/kinematic_compensation.h"

#include "fdtune/engine/types.h"

#include <algorithm>
#include <cmath>

namespace fdtune::models {

JointRunLog run_joint_reference(CylindricalRig& rig, const Eigen::MatrixXd& q_ref, const std::atomic<bool>* cancel) {
  if (q_ref.cols() != 3) throw_invalid("q_ref", "expected 3 columns (joints), got " + std::to_string(q_ref.cols()));
  if (!q_ref.allFinite()) throw_invalid("q_ref", "holds a non-finite value");
  const Eigen::Index n = q_ref.rows();
  JointRunLog log;
  log.time.resize(n);
  log.joint_reference = q_ref;
  log.joint_angle.resize(n, 3);
  log.motor_angle.resize(n, 3);
  for (Eigen::Index t = 0; t < n; ++t) {
    if (t % 100 == 0 && cancel != nullptr && cancel->load(std::memory_order_relaxed)) {
      log.time.conservativeResize(t);
      log.joint_reference.conservativeResize(t, 3);
      log.joint_angle.conservativeResize(t, 3);
      log.motor_angle.conservativeResize(t, 3);
      return log;
    }
    log.joint_angle.row(t) = rig.step_joints(q_ref.row(t).transpose()).transpose();
    log.motor_angle.row(t) = rig.measured_motor_angles().transpose();
    log.time(t) = rig.time();
  }
  return log;
}

Eigen::MatrixXd joint_ramp(const Eigen::Vector3d& q_start, int joint, double q_end, double link_speed, double dwell,
                           double sample_time) {
  if (joint < 0 || joint > 2) throw_invalid("joint", "must be 0, 1 or 2, got " + std::to_string(joint));
  if (!(link_speed > 0.0) || !std::isfinite(link_speed)) throw_invalid("link_speed", "must be finite and > 0 rad/s, got " + format_number(link_speed));
  if (!(dwell >= 0.0) || !std::isfinite(dwell)) throw_invalid("dwell", "must be finite and ≥ 0 s, got " + format_number(dwell));
  if (!(sample_time > 0.0)) throw_invalid("sample_time", "must be > 0 s, got " + format_number(sample_time));
  if (!std::isfinite(q_end)) throw_invalid("q_end", "is not finite");
  const double distance = q_end - q_start[joint];
  const Eigen::Index rest = static_cast<Eigen::Index>(std::ceil(dwell / sample_time));
  const Eigen::Index moving = static_cast<Eigen::Index>(std::ceil(std::abs(distance) / (link_speed * sample_time)));
  Eigen::MatrixXd q(2 * rest + moving + 1, 3);
  for (Eigen::Index t = 0; t < q.rows(); ++t) {
    q.row(t) = q_start.transpose();
    const double s = std::clamp(static_cast<double>(t - rest) / std::max<Eigen::Index>(moving, 1), 0.0, 1.0);
    q(t, joint) = q_start[joint] + s * distance;
  }
  return q;
}

std::array<KinematicErrorModel, 3> calibrate_kinematic_error(CylindricalRig& rig, const KinematicCalibrationOptions& o) {
  for (Eigen::Index i = 0; i < 3; ++i)
    if (!(o.span[i] > 0.0) || !std::isfinite(o.span[i]))
      throw_invalid("span[" + std::to_string(i) + "]", "must be finite and > 0 rad, got " + format_number(o.span[i]));
  rig.set_compensation({});
  std::array<KinematicErrorModel, 3> models;
  const double ts = rig.outer_sample_time();
  const Eigen::Vector3d pose = inverse_kinematics(rig.geometry(), o.tool);
  for (int joint = 0; joint < 3; ++joint) {
    Eigen::Vector3d start = pose;
    start[joint] -= 0.5 * o.span[joint];
    rig.reset_joints(start);
    const Eigen::MatrixXd q = joint_ramp(start, joint, start[joint] + o.span[joint], o.link_speed, o.dwell, ts);
    const JointRunLog log = run_joint_reference(rig, q, o.cancel);
    if (o.cancel != nullptr && o.cancel->load(std::memory_order_relaxed)) break;
    // Keep the constant-speed part only (the first and last dwell are transients, not a sweep).
    const Eigen::Index skip = static_cast<Eigen::Index>(std::ceil(o.dwell / ts)) + static_cast<Eigen::Index>(std::ceil(0.1 / ts));
    const Eigen::Index keep = log.time.size() - 2 * skip;
    if (keep < 100) throw_invalid("span", "the sweep is too short at this speed");
    const double ratio = rig.parameters().joints[static_cast<std::size_t>(joint)].gear_ratio;
    models[static_cast<std::size_t>(joint)] = fit_kinematic_error(log.motor_angle.col(joint).segment(skip, keep),
                                                                  log.joint_angle.col(joint).segment(skip, keep), ratio, o.fit);
    if (o.progress) o.progress(joint + 1);
  }
  return models;
}

std::function<std::array<double, 3>(const std::array<double, 3>&)> kinematic_compensation(
    const std::array<KinematicErrorModel, 3>& models) {
  return [models](const std::array<double, 3>& v) {
    return std::array<double, 3>{-models[0](v[0]), -models[1](v[1]), -models[2](v[2])};
  };
}

}  // namespace fdtune::models
