#pragma once
// Weighting filters from a JSON spec, evaluated on a frequency grid.
//
// Spec forms (all accept "sample_time" for discrete filters; z-domain kinds need it > 0):
//   {"type": "constant", "gain": k}
//   {"type": "integrator"}                       z/(z-1)          (discrete; step disturbance W_o)
//   {"type": "double_integrator"}                1/(z-1)^2        (discrete; ramp W_F)
//   {"type": "lowpass1", "cutoff_rad_s": wc, "gain": k, "inverse": bool}        k·wc/(s+wc)
//   {"type": "lowpass2", "cutoff_rad_s": wc, "damping": zeta, "gain": k, "inverse": bool}
//   {"type": "notch", "omega_min_rad_s": w1, "omega_max_rad_s": w2, "eps_bar": e, "eps_max": em}
//        W_notch of the elastic-joint paper eq. (24)-(25)
//   {"type": "product", "factors": [spec, ...]}
//   {"type": "tf", "num": [...], "den": [...], "sample_time": Ts}
// Continuous kinds are discretised by Tustin (prewarped at their characteristic frequency) when
// "sample_time" > 0 is given.

#include "fdtune/engine/lti.h"

#include <nlohmann/json_fwd.hpp>

namespace fdtune {

/// Builds the SISO weight; throws std::invalid_argument naming the JSON field (e.g.
/// "weights.T.factors[1].cutoff_rad_s: must be positive").
TransferFunction make_weight(const nlohmann::json& spec, const std::string& field = "weight");
/// Response of the weight on a grid (rad/s).
VectorXcd evaluate_weight(const TransferFunction& weight, const VectorXd& frequencies);

}  // namespace fdtune
