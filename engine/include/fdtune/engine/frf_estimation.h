#pragma once
// Nonparametric MIMO frequency-response estimation from periodic experiments: per excited DFT bin
// G = Y·U⁻¹ (robotic-arm eq. 9, elastic-joint eq. 12-13), averaged over periods and realisations,
// with the sample variance of the mean (elastic-joint eq. 14).

#include "fdtune/engine/frequency_response.h"
#include "fdtune/engine/types.h"

#include <string>
#include <vector>

namespace fdtune {

/// The sampled record of one experiment: row n is sample n (time n·Ts), one column per channel.
struct ExperimentRecord {
  MatrixXd input;   ///< samples × nu (plant inputs u, including constant operating-point values)
  MatrixXd output;  ///< samples × ny (measured outputs y)
};

/// One realisation of the excitation: nu experiments (typically experiment e excites input e
/// while the others stay constant) whose stacked input spectra U(ω) ∈ C^{nu×nu} are invertible
/// at every estimated bin.
using Realisation = std::vector<ExperimentRecord>;

struct FrfEstimationOptions {
  double sample_time = 0.0;           ///< Ts > 0, s
  Eigen::Index period_samples = 0;    ///< N, samples per excitation period
  Eigen::Index transient_periods = 1; ///< whole periods discarded at the start of every record
  std::vector<Eigen::Index> bins;     ///< DFT bins to estimate (1 ≤ l ≤ N/2, strictly increasing)
  /// A bin whose U(ω) has a reciprocal 2-norm condition number below this in any realisation is
  /// rejected (the input is not rich there).
  double min_reciprocal_condition = 1e-10;
};

/// Estimate on the bins' frequencies ω_l = 2π·l/(N·Ts) (rad/s); the response is that of the
/// sampled system, i.e. at z = exp(jω·Ts).
///
/// Per realisation m the DFTs of the kept periods are averaged (Ū^{[m]}, Ȳ^{[m]}) and
/// Ĝ^{[m]} = Ȳ^{[m]}·(Ū^{[m]})⁻¹. With M ≥ 2 realisations Ĝ = mean_m Ĝ^{[m]} and
/// σ̂² = Σ_m |Ĝ^{[m]} − Ĝ|²/(M(M−1)) entry-wise (eq. 13-14; it contains noise and nonlinear
/// distortions). With one realisation and P ≥ 2 kept periods the same formulas run over the
/// per-period estimates (noise only). With one realisation and one period the variance is empty.
struct FrfEstimate {
  VectorXd frequencies;             ///< rad/s, one per bin
  std::vector<MatrixXcd> response;  ///< ny×nu per bin
  std::vector<MatrixXd> variance;   ///< ny×nu per bin (variance of the mean), or empty
  Eigen::Index realisations = 0;    ///< M
  Eigen::Index periods = 0;         ///< kept periods per experiment (the minimum over records)
};

/// Estimates the FRF from `realisations` (each of nu records with equal nu and ny throughout).
/// Records may differ in length; every complete period after the transient is used.
/// Throws std::invalid_argument naming the record ("realisations[m][e].output") or the bin.
FrfEstimate estimate_frf(const std::vector<Realisation>& realisations, const FrfEstimationOptions& options);

/// The DFT bins at which a multisine period of `period_samples` samples has a component larger
/// than `relative_threshold` times its largest one (1 ≤ l ≤ N/2); for choosing options.bins from
/// measured data.
std::vector<Eigen::Index> excited_bins(const VectorXd& period, double relative_threshold = 1e-6);

/// Assembles the fdtune.frf/1 set from estimates at several operating points sharing one bin grid.
/// Frequencies are stored in rad/s; sample_time is the estimates' Ts.
FrequencyResponseSet make_frf_set(const std::vector<OperatingPoint>& points, const std::vector<FrfEstimate>& estimates,
                                  const std::vector<std::string>& inputs, const std::vector<std::string>& outputs,
                                  double sample_time);

}  // namespace fdtune
