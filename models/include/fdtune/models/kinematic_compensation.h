#pragma once
// Kinematic-error compensation of the cylindrical arm's strain-wave gears (robotic-arm paper,
// Section 3): a slow one-way sweep per joint, the eq.-5/7 fit of engine/kinematic_error.h, and
// the motor-reference offset that cancels it. (The paper writes the offset as φ = R·ε̂ with its own
// sign convention; with eq. 5 as R·q = v + ε(v), the offset that makes R·q follow R·q_ref is
// φ(v) = −ε̂(v), motor rad.)

#include "fdtune/engine/kinematic_error.h"
#include "fdtune/models/cylindrical_rig.h"

#include <Eigen/Core>

#include <array>
#include <atomic>
#include <functional>

namespace fdtune::models {

/// A joint-space run of the rig at its outer rate: reference and measured angles per sample.
struct JointRunLog {
  Eigen::VectorXd time;              ///< s, T
  Eigen::MatrixXd joint_reference;   ///< T × 3, rad
  Eigen::MatrixXd joint_angle;       ///< T × 3, measured (joint encoders), rad
  Eigen::MatrixXd motor_angle;       ///< T × 3, measured (motor encoders), rad
};

/// Runs the rig (already reset) through joint references q_ref(t), one row per outer sample.
/// `cancel` (polled every 100 samples) stops it early: the log then holds the samples run so far.
JointRunLog run_joint_reference(CylindricalRig& rig, const Eigen::MatrixXd& q_ref, const std::atomic<bool>* cancel = nullptr);

/// Constant-speed ramp of joint `joint` from q_start(joint) to `q_end` (others held), preceded and
/// followed by `dwell` seconds at rest; `link_speed` rad/s > 0. Rows at the rig's outer period.
Eigen::MatrixXd joint_ramp(const Eigen::Vector3d& q_start, int joint, double q_end, double link_speed, double dwell,
                           double sample_time);

struct KinematicCalibrationOptions {
  Eigen::Vector3d tool{0.35, 0.0, 0.30}; ///< tool position [r; θ; h] the sweeps are centred on
  Eigen::Vector3d span{0.6, 0.5, 0.5};   ///< swept link range per joint (rad), > 0
  double link_speed = 0.05;              ///< rad/s: slow, far below the gear resonances
  double dwell = 0.3;                    ///< s at rest before the ramp (discarded)
  KinematicErrorFitOptions fit;
  /// When set (polled every 100 samples) the sweeps stop; the joints not fitted keep a default
  /// model (bins_used = 0, ε̂ = 0).
  const std::atomic<bool>* cancel = nullptr;
  /// Called after each joint's sweep and fit with the number of joints done (1..3).
  std::function<void(int)> progress;
};

/// Sweeps each joint in turn over `span` centred on IK(tool) (rig reset at the start of each) and fits ε̂ per joint. The rig
/// runs without compensation during the sweeps (any previous one is removed).
std::array<KinematicErrorModel, 3> calibrate_kinematic_error(CylindricalRig& rig, const KinematicCalibrationOptions& options = {});

/// φ(v) = −ε̂_i(v_i) for CylindricalRig::set_compensation.
std::function<std::array<double, 3>(const std::array<double, 3>&)> kinematic_compensation(
    const std::array<KinematicErrorModel, 3>& models);

}  // namespace fdtune::models
