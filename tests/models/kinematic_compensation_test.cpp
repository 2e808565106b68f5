// Kinematic compensation lowers the low-speed joint tracking error RMS by at
// least 3× (robotic-arm paper, Fig. 3: joint 1 moved back and forth in open loop).
#include "fdtune/models/kinematic_compensation.h"

#include "test_utilities.h"

#include <gtest/gtest.h>

#include <cmath>
#include <iostream>
#include <string>

namespace fdtune::models {
namespace {

const std::string kModelPath = std::string(FDTUNE_SOURCE_DIR) + "/models/cylindrical_arm.json";

CylindricalRigOptions rig_options(const CylindricalArmParameters& p) {
  CylindricalRigOptions o;
  o.gains = default_driver_gains(p);
  o.quantize = true;                  // real encoders: the calibration sees quantised angles
  o.simulation.fixed_step = 2.5e-4;
  o.simulation.dynamics = CylindricalArmSimulation::Dynamics::Compiled;  // Simbody-validated (cylindrical_arm_compiled_test)
  return o;
}

// Back and forth over ±a around the pose at `speed`, then the RMS of q − q_ref of `joint` after
// the first 0.3 s.
double back_and_forth_rms(CylindricalRig& rig, const Eigen::Vector3d& pose, int joint, double a, double speed) {
  Eigen::Vector3d start = pose;
  start[joint] -= a;
  const double ts = rig.outer_sample_time();
  const Eigen::MatrixXd up = joint_ramp(start, joint, pose[joint] + a, speed, 0.3, ts);
  Eigen::Vector3d top = start;
  top[joint] = pose[joint] + a;
  const Eigen::MatrixXd down = joint_ramp(top, joint, start[joint], speed, 0.0, ts);
  Eigen::MatrixXd q(up.rows() + down.rows(), 3);
  q << up, down;
  rig.reset_joints(start);
  const JointRunLog log = run_joint_reference(rig, q);
  const Eigen::Index skip = static_cast<Eigen::Index>(0.3 / ts);
  const Eigen::VectorXd e = (log.joint_angle.col(joint) - log.joint_reference.col(joint)).tail(q.rows() - skip);
  return std::sqrt(e.squaredNorm() / static_cast<double>(e.size()));
}

TEST(KinematicCompensation, LowersLowSpeedTrackingErrorThreefold) {
  const CylindricalArmParameters p = load_cylindrical_arm(kModelPath);
  CylindricalRig rig(p, rig_options(p));
  KinematicCalibrationOptions cal;
  const std::array<KinematicErrorModel, 3> models = calibrate_kinematic_error(rig, cal);
  // The fit sees the gear's true harmonics (models/cylindrical_arm.json: order 2 is the largest).
  for (std::size_t i = 0; i < 3; ++i) {
    double truth = 0.0;
    for (const KinematicErrorHarmonic& h : p.joints[i].kinematic_error)
      if (h.order == 2.0) truth = h.amplitude;
    std::cout << "joint " << i + 1 << ": fitted order-2 amplitude " << models[i].amplitude(2) << " motor rad (model "
              << truth << "), residual rms " << models[i].residual_rms << " of " << models[i].filtered_rms << "\n";
    EXPECT_NEAR(models[i].amplitude(2), truth, 0.05 * truth) << "joint " << i + 1;
  }

  // Joint 1 (the paper's Fig. 3) back and forth at 0.02 rad/s: slow enough that the drivers' lag
  // behind the 1 kHz staircase reference (~1 ms × speed) stays small against ε/R.
  const Eigen::Vector3d pose = inverse_kinematics(rig.geometry(), cal.tool);
  rig.set_compensation({});
  const double before = back_and_forth_rms(rig, pose, 0, 0.1, 0.02);
  rig.set_compensation(kinematic_compensation(models));
  const double after = back_and_forth_rms(rig, pose, 0, 0.1, 0.02);
  std::cout << "joint 1 tracking error RMS at 0.02 rad/s: " << before << " rad without, " << after << " rad with compensation ("
            << before / after << "x)\n";
  EXPECT_GE(before / after, 3.0) << "before " << before << ", after " << after;
}

}  // namespace
}  // namespace fdtune::models
