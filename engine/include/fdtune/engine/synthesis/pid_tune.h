#pragma once
// Per-axis discrete PID tuned from the FRF diagonal (the paper's pidtune step, Remark 4 / eq. 40).

#include "fdtune/engine/frequency_response.h"
#include "fdtune/engine/loop_analysis.h"
#include "fdtune/engine/lti.h"

#include <vector>

namespace fdtune::synthesis {

/// Gains of one axis: K(z) = kp + ki·Ts·z/(z−1) + kd·(1−a)/Ts·(z−1)/(z−a), a = exp(−10 ω_c Ts).
struct PidGains {
  double kp = 0, ki = 0, kd = 0;
  double filter_pole = 0;            ///< a
  double achieved_phase_margin_deg = 0;  ///< of the nominal axis loop at ω_c (by construction ≈ target unless clipped)
};

struct PidTuneResult {
  std::vector<PidGains> axes;        ///< one per output (after any detuning below)
  bool stable = false;               ///< the loop passes the generalized Nyquist test at every FRF point
  double kp_scale = 1.0;             ///< factor applied to every kp to reach stability (1: as tuned)
  double gain_scale = 1.0;           ///< factor applied to the whole controller after kp_scale reached 1/64
  StateSpace controller;             ///< diagonal K_c (eq. 40), ny inputs, nu = ny outputs, 2 states per axis
};

/// Matches |P_ii K_i| = 1 and ∠(P_ii K_i) = −180° + phase_margin at ω_c = bandwidth on the nominal
/// diagonal (geometric-mean magnitude, mean phase over the points, interpolated on the grid).
/// Controller phase θ needed: θ > −5° → PID with ki = kp·ω_c/5 (lead from the filtered derivative;
/// if out of reach, the PI at −5°); otherwise a PI (kd = 0) at max(θ, −85°) — when the plant lags so
/// little that θ < −85°, the margin ends up larger than asked (achieved_phase_margin_deg says so).
/// The MIMO loop is then checked on every operating point by `analyze_loop` (generalized Nyquist on
/// the FRF, counting the plant's `plant` poles, which the FRF cannot show, and the PID's
/// integrators); if it is unstable (lightly damped resonances above ω_c), kp is halved (toward a
/// pure integrator) and then the whole gain, until it is stable (`stable`, `kp_scale`,
/// `gain_scale` report it). Requires a square, sampled FRF set.
PidTuneResult tune_pid(const FrequencyResponseSet& frf, double bandwidth_rad_s, double phase_margin_deg,
                       const PlantPoles& plant = {});

}  // namespace fdtune::synthesis
