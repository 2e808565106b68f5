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
//
// Details:
//   - "gain" defaults to 1 (lowpass kinds: must be nonzero); "inverse" defaults to false and swaps num/den
//     (the inverse of a low-pass is improper in s, proper after Tustin).
//   - notch: α = (ω_max - ω_min)/ε̄ · sqrt((1 - ε̄²)/(1 - ε_max²)), W = (s² + αs + ω_min ω_max)/(s² + ε_max α s +
//     ω_min ω_max); |W(jω0)| = 1/ε_max at ω0 = sqrt(ω_min ω_max) (ω0 is the prewarp frequency); requires
//     0 < ω_min < ω_max, 0 < ε_max < ε̄ < 1.
//   - a factor of "product" inherits the product's "sample_time" unless it sets its own; all factors must end
//     up with the same one.
//   - "tf" takes an optional "domain": "z" (coefficients in z, causal; the default when a sample time applies)
//     or "s" (continuous coefficients, plain Tustin s = 2/Ts·(z-1)/(z+1) if a sample time applies).
//   - unknown keys are rejected (typo guard).

#include "fdtune/engine/lti.h"

#include <nlohmann/json_fwd.hpp>

namespace fdtune {

/// Builds the SISO weight; throws std::invalid_argument naming the JSON field (e.g.
/// "weights.T.factors[1].cutoff_rad_s: must be positive").
TransferFunction make_weight(const nlohmann::json& spec, const std::string& field = "weight");
/// Response of the weight on a grid (rad/s): W(jω), or W(e^{jωTs}) evaluated in δ = z - 1 for ωTs < 1 (accurate
/// next to the integrator poles at z = 1). Throws if the weight is not SISO or the grid is invalid.
VectorXcd evaluate_weight(const TransferFunction& weight, const VectorXd& frequencies);

}  // namespace fdtune
