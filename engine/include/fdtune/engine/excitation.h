#pragma once
// Periodic excitation signals for frequency-response measurements: the random-phase multisine of
// the robotic-arm paper (eq. 8), the (odd) random-phase multisine with a prescribed amplitude
// spectrum of the elastic-joint paper (eq. 7-8), and the closed-loop reference spectrum (eq. 10).
//
// All signals are sampled: sample n of a period of N samples is at time n·Ts, and DFT bin l is
// the frequency ω_l = 2π·l/(N·Ts) rad/s.

#include "fdtune/engine/frequency_response.h"
#include "fdtune/engine/types.h"

#include <functional>
#include <random>
#include <vector>

namespace fdtune {

/// One period of a multisine u[n] = offset + Σ_k A_k cos(2π·l_k·n/N + φ_k), n = 0..N-1.
/// Its DFT U[l] = Σ_n u[n] e^{-j2πln/N} is N·A_k/2·e^{jφ_k} at l = l_k, zero at other bins
/// 0 < l < N/2, and N·offset at l = 0.
struct Multisine {
  double sample_time = 0.0;          ///< Ts, s
  Eigen::Index period_samples = 0;   ///< N
  double offset = 0.0;               ///< u0, signal units
  std::vector<Eigen::Index> bins;    ///< excited DFT bins l_k, strictly increasing, 1 ≤ l_k < N/2
  VectorXd amplitudes;               ///< A_k ≥ 0, signal units
  VectorXd phases;                   ///< φ_k in [0, 2π), rad
  std::vector<Eigen::Index> delays;  ///< eq. 8 only: the integer delays a_k ∈ {1..N-1}; else empty
  VectorXd samples;                  ///< the N samples of one period

  /// ω_k = 2π·l_k/(N·Ts), rad/s, one per excited bin.
  VectorXd frequencies_rad_s() const;
  /// `periods` consecutive periods (N·periods samples); periods ≥ 1.
  VectorXd repeat(Eigen::Index periods) const;
  /// max_n |u[n] - offset| (signal units).
  double peak() const;
  /// Multiplies the amplitudes and the varying part of the samples by `factor` ≥ 0.
  void scale(double factor);
  /// Scales so that peak() equals `limit` > 0 (e.g. to stay within a torque or stroke limit).
  void scale_to_peak(double limit);
};

/// Options of the robotic-arm multisine u(t) = u0 + Σ_{k=1}^{N/2} (β/k)^γ sin(2πk(t − a_k)/N) (eq. 8).
struct ArmMultisineOptions {
  Eigen::Index period_samples = 0;  ///< N, even, ≥ 4
  double sample_time = 0.0;         ///< Ts > 0, s
  double offset = 0.0;              ///< u0 (the operating point), signal units
  double beta = 1.0;                ///< β > 0, signal units^(1/γ)
  double gamma = 1.0;               ///< γ ≥ 0 (0 = flat amplitude spectrum)
  /// Highest bin k included; 0 = N/2 − 1. (The k = N/2 term of eq. 8 is sin(π(t − a_k)), which is
  /// zero at every integer sample, so it is never included.)
  Eigen::Index max_bin = 0;
};

/// Random-phase multisine of eq. 8 with delays a_k drawn uniformly from {1..N-1} by `rng`.
/// In the cos form of Multisine: A_k = (β/k)^γ, φ_k = −2πk·a_k/N − π/2 (mod 2π).
Multisine arm_multisine(const ArmMultisineOptions& options, std::mt19937& rng);

/// Random-phase multisine with a prescribed power spectrum on given bins (eq. 7-8):
/// A_k = 2·sqrt(Φ_u(ω_k)/N), φ_k uniform on [0, 2π) from `rng`, so that |U[l_k]|²/N = Φ_u(ω_k).
/// `spectrum` holds Φ_u ≥ 0 (signal units² per bin) at each of `bins` (1 ≤ l < N/2, increasing).
Multisine multisine_from_spectrum(Eigen::Index period_samples, double sample_time,
                                  const std::vector<Eigen::Index>& bins, const VectorXd& spectrum,
                                  std::mt19937& rng, double offset = 0.0);

/// Options of an odd random-phase multisine (eq. 7-8 on the odd harmonics only).
struct OddMultisineOptions {
  Eigen::Index period_samples = 0;  ///< N_p, even, ≥ 4
  double sample_time = 0.0;         ///< Ts > 0, s
  double min_frequency = 0.0;       ///< rad/s, lowest excited frequency (inclusive)
  double max_frequency = 0.0;       ///< rad/s, highest excited frequency (inclusive), < π/Ts
  double offset = 0.0;              ///< signal units
};

/// The odd bins l (1, 3, 5, ...) with min_frequency ≤ ω_l ≤ max_frequency and l < N/2.
/// Throws if there is none.
std::vector<Eigen::Index> odd_bins(const OddMultisineOptions& options);

/// Odd random-phase multisine whose power spectrum at each excited odd bin is spectrum(ω_l)
/// (ω in rad/s, Φ_u ≥ 0); all even bins and the bins outside the band carry no energy.
Multisine odd_random_phase_multisine(const OddMultisineOptions& options,
                                     const std::function<double(double)>& spectrum, std::mt19937& rng);

/// Closed-loop reference spectrum Φ_r = Φ_u/|S_G|² = Φ_u·|1 + F·G|² (eq. 10) that gives the plant
/// input the spectrum Φ_u under feedback u = r − F·y. `plant` (G) and `controller` (F) are 1×1
/// responses on the same grid as `input_spectrum` (one value Φ_u ≥ 0 per frequency).
VectorXd closed_loop_reference_spectrum(const VectorXd& input_spectrum, const FrequencyResponse& plant,
                                        const FrequencyResponse& controller);

}  // namespace fdtune
