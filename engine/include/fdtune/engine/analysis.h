#pragma once
// Analysis of open and closed loops on frequency-response data and on state-space models.

#include "fdtune/engine/frequency_response.h"
#include "fdtune/engine/lti.h"

#include <limits>
#include <vector>

namespace fdtune {

/// Singular values per frequency: result(i, k) = σ_i(G(jω_k)), descending in i. min(ny,nu)×nf.
MatrixXd singular_values(const FrequencyResponse& g);

/// Peak of the largest singular value over the grid.
struct PeakGain {
  double value = 0.0;        ///< max_k σ̄(G(jω_k)) (absolute, not dB)
  double frequency = 0.0;    ///< rad/s where it occurs
  Eigen::Index index = 0;    ///< grid index
};
PeakGain hinf_peak(const FrequencyResponse& g);
/// H∞ norm of a stable state-space model (bisection on the Hamiltonian / symplectic pencil),
/// relative accuracy `tol`.
PeakGain hinf_norm(const StateSpace& sys, double tol = 1e-10);

/// Sampled H2 norm squared by the trapezoid rule over the grid (no extrapolation beyond it):
/// ||T||² ≈ Ts/(2π) ∫ tr(T* T) dω over ω ∈ [-π/Ts, π/Ts] (2× the one-sided integral) for sampled
/// data, 1/(2π) ∫ for continuous data — the usual H2 norm squared (Σ_k ||h[k]||²_F, resp. ∫||h||²).
/// The robotic-arm eq. (20) as extracted reads 1/(2π·Ts) ∫ dω, which is Ts⁻² times this with ω in
/// rad/s (a constant factor: the same minimiser); fdtune uses the scaling that equals the time-domain norm.
double h2_squared_sampled(const FrequencyResponse& g);

/// Classical SISO margins. Infinite margins are +inf; absent crossovers are NaN.
/// Conventions of Octave's `margin`: phase crossovers are ω > 0 where L is real negative (for sampled loops
/// including ω = π/Ts); GM = 1/|L| there, the smallest one ≥ 1 if any, else the largest one < 1. Gain
/// crossovers are ω > 0 with |L| = 1; PM = 180° + ∠L with ∠L in (-180°, 180°] (so PM ∈ (0°, 360°]), the
/// smallest one. Without a gain crossover PM = +inf (Octave reports 180). The delay margin is the smallest
/// delay that makes the loop marginal: min over gain crossovers of PM_i(rad)/ω_i.
struct Margins {
  double gain_margin = std::numeric_limits<double>::infinity();   ///< absolute (not dB)
  double gain_margin_db = std::numeric_limits<double>::infinity();
  double phase_crossover_rad_s = std::numeric_limits<double>::quiet_NaN();  ///< where ∠L = -180°
  double phase_margin_deg = std::numeric_limits<double>::infinity();
  double crossover_rad_s = std::numeric_limits<double>::quiet_NaN();        ///< where |L| = 1
  double delay_margin_s = std::numeric_limits<double>::infinity();
  double delay_margin_samples = std::numeric_limits<double>::infinity();    ///< for Ts > 0
};
/// Margins of a SISO loop L from FRF data (crossings located by interpolation between grid points:
/// log-magnitude and unwrapped phase linear in log ω). Smallest margins over all crossings, as
/// MATLAB/Octave `margin` report them.
Margins margins(const FrequencyResponse& loop);
/// Margins of a SISO state-space loop, crossings located exactly (root refinement to 1e-12).
Margins margins(const StateSpace& loop);

/// Loop-at-a-time margins of a square MIMO loop L = P K: for channel i, the loop broken at input i
/// with all other loops closed. One entry per channel.
std::vector<Margins> loop_at_a_time_margins(const FrequencyResponse& plant, const FrequencyResponse& controller);

/// Sensitivity peaks of the output loop: max_k σ̄((I + P K)^{-1}) and max_k σ̄(P K (I + P K)^{-1}) in dB.
struct SensitivityPeaks {
  double max_sensitivity_db = 0.0;
  double max_sensitivity_rad_s = 0.0;
  double max_complementary_db = 0.0;
  double max_complementary_rad_s = 0.0;
};
SensitivityPeaks sensitivity_peaks(const FrequencyResponse& plant, const FrequencyResponse& controller);

/// Closed-loop stability of the negative-feedback loop (I + L) from FRF data by the generalized
/// Nyquist criterion: the winding of det(I + L) around 0 along the Nyquist contour (both signs of ω,
/// indented around the `integrators` open-loop poles at s = 0 / z = 1) must equal
/// -`open_loop_unstable` (counter-clockwise encirclements = unstable open-loop poles).
struct NyquistResult {
  bool stable = false;
  int encirclements = 0;          ///< counter-clockwise encirclements of the origin by det(I+L)
  int closed_loop_unstable = 0;   ///< inferred: open_loop_unstable - encirclements
  double min_distance = 0.0;      ///< min_k |det(I + L(jω_k))| (how close to the critical point)
  double max_phase_step_deg = 0.0;///< largest phase step between grid points (grid resolution check)
};
/// Assumptions on the grid: it starts below the loop dynamics (det(I+L) ≈ c/(jω)^q there, c real,
/// q = `integrators`; with one integrator per channel, q = n, the grid is extended below ω_1 as
/// L(ω_1)·ω_1/ω, so it only has to start below the plant's dynamics, not below the crossover), ends where det(I+L) has settled on the real axis (continuous: |L| small or L ≈ D;
/// sampled: the grid reaches π/Ts), and resolves the phase (check `max_phase_step_deg`, e.g. < 10-20°).
/// The indentation around the q poles at s = 0 (z = 1) contributes -qπ to the phase of det(I+L).
/// If det(I+L) vanishes at a grid point the result is `stable = false`, `closed_loop_unstable = -1`.
NyquistResult nyquist_stability(const FrequencyResponse& loop, int open_loop_unstable, int integrators = 0);

/// Closed-loop stability by eigenvalues: poles of feedback(P·K, I) for the state-space models.
struct EigenStabilityResult {
  bool stable = false;
  VectorXcd poles;
  double spectral_abscissa = 0.0;  ///< max Re λ (continuous) or max |λ| (discrete)
};
EigenStabilityResult closed_loop_stability(const StateSpace& plant, const StateSpace& controller);

}  // namespace fdtune
