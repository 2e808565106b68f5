#pragma once
// The robotic-arm paper end to end on the simulated cylindrical arm, and the building blocks every
// arm workflow shares: the rig and multisine settings of the campaign, the kinematic calibration
// with its compensation, and a designed K(σ), F(σ) as the loop's controller.

#include "fdtune/engine/kinematic_error.h"
#include "fdtune/engine/synthesis/design.h"
#include "fdtune/models/control_loop.h"
#include "fdtune/models/cylindrical_arm.h"
#include "fdtune/models/cylindrical_rig.h"
#include "fdtune/models/experiment.h"

#include <array>
#include <cstdint>
#include <memory>
#include <optional>

namespace fdtune::models {

/// The simulated rig of the arm experiments: default driver gains, compiled dynamics (Simbody-
/// validated), one RK4 step per driver tick.
CylindricalRigOptions arm_rig_options(const CylindricalArmParameters& parameters);

/// The campaign's multisine: period 1000 samples (bins every 2π rad/s) on bins 1..N/2 − 1 (up to
/// next to Nyquist), one transient and two measured periods, two realisations, peaks
/// [1e-4 m, 2e-4 rad, 1e-4 m], the given seed.
MultisineExperimentOptions arm_multisine(std::uint32_t seed = 1);

/// Calibrates the kinematic error (slow sweeps, eq. 5-7) and puts φ(v) = −ε̂(v) in place on `rig`.
std::array<KinematicErrorModel, 3> calibrate_and_compensate(CylindricalRig& rig);

/// Index of a scheduling variable in y = [r; θ; h]; throws std::invalid_argument naming `field`.
Eigen::Index scheduling_index(const std::string& variable, const std::string& field);

/// K(σ) = feedback, F(σ) = feedforward (absent: F = I) as the loop's controller, σ from the
/// measured y named by the factors' scheduling variable (a fixed pair: σ = 0 always).
std::unique_ptr<ScheduledController> lpv_controller(const synthesis::LpvFactors& feedback,
                                                    const std::optional<synthesis::LpvFactors>& feedforward, int preview_horizon);

}  // namespace fdtune::models
