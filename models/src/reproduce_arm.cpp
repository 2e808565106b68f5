#include "fdtune/models/reproduce_arm.h"

#include "fdtune/engine/types.h"
#include "fdtune/models/kinematic_compensation.h"

namespace fdtune::models {

CylindricalRigOptions arm_rig_options(const CylindricalArmParameters& parameters) {
  CylindricalRigOptions o;
  o.gains = default_driver_gains(parameters);
  o.simulation.fixed_step = o.outer_sample_time / o.driver_ticks_per_sample;
  o.simulation.dynamics = CylindricalArmSimulation::Dynamics::Compiled;
  return o;
}

MultisineExperimentOptions arm_multisine(std::uint32_t seed) {
  MultisineExperimentOptions ms;
  ms.period_samples = 1000;
  ms.max_bin = 0;
  ms.transient_periods = 1;
  ms.periods = 2;
  ms.realisations = 2;
  ms.peak = Eigen::Vector3d(1e-4, 2e-4, 1e-4);
  ms.seed = seed;
  return ms;
}

std::array<KinematicErrorModel, 3> calibrate_and_compensate(CylindricalRig& rig) {
  const std::array<KinematicErrorModel, 3> fit = calibrate_kinematic_error(rig);
  rig.set_compensation(kinematic_compensation(fit));
  return fit;
}

Eigen::Index scheduling_index(const std::string& variable, const std::string& field) {
  if (variable == "r") return 0;
  if (variable == "theta") return 1;
  if (variable == "h") return 2;
  throw_invalid(field, "expected \"r\", \"theta\" or \"h\" (a measured output), got \"" + variable + "\"");
}

std::unique_ptr<ScheduledController> lpv_controller(const synthesis::LpvFactors& feedback,
                                                    const std::optional<synthesis::LpvFactors>& feedforward, int preview_horizon) {
  const bool scheduled = feedback.degree() > 0 || (feedforward && feedforward->degree() > 0);
  const Eigen::Index index = scheduled ? scheduling_index(feedback.scheduling.variable, "feedback.scheduling.variable") : 0;
  const auto schedule = [index, scheduled](const synthesis::LpvFactors& f) {
    return [f, index, scheduled](const Eigen::Vector3d& y) { return scheduled ? f.at_value(y[index]) : f.quotient(0.0); };
  };
  std::optional<ScheduledController::Schedule> ff;
  if (feedforward) ff = schedule(*feedforward);
  return std::make_unique<ScheduledController>(schedule(feedback), ff, feedback.sample_time, preview_horizon);
}

}  // namespace fdtune::models
