#pragma once
// Argument checks shared by the loop analyses on FRF data and on state-space models.

#include "fdtune/engine/lti.h"

namespace fdtune::detail {

/// Validates `controller` and checks that it closes the loop with a plant of `plant_outputs` ×
/// `plant_inputs` and sample time `plant_sample_time` (K is nu × ny, same sample time); throws
/// std::invalid_argument naming "controller..." otherwise.
void check_controller_closes_loop(const StateSpace& controller, Eigen::Index plant_outputs, Eigen::Index plant_inputs,
                                  double plant_sample_time);

}  // namespace fdtune::detail
