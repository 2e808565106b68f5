#pragma once
// Additive model uncertainty from FRFs measured at several configurations and a stable,
// minimum-phase weight that overbounds it (elastic-joint paper, Section III-D).

#include "fdtune/engine/frequency_response.h"
#include "fdtune/engine/lti.h"
#include "fdtune/engine/types.h"

#include <string>
#include <vector>

namespace fdtune::identification {

/// Δ_G(ω_k) = max_i |G0(ω_k) − Ĝ_i(ω_k)| entry-wise over operating points i.
struct AdditiveUncertainty {
  VectorXd frequencies;            ///< rad/s, nf (the set's grid)
  std::vector<MatrixXd> bound;     ///< nf entries ny×nu, ≥ 0 (in the response's units)
  std::string nominal;             ///< what G0 is: the nominal operating point's name, or the given label
  std::vector<std::string> others; ///< names of the points the maximum runs over

  /// Entry (i, j) over frequency (nf), e.g. the diagonal element of one joint.
  VectorXd entry(Eigen::Index row, Eigen::Index col) const;
};

/// Δ_G of `set` around its operating point `nominal` (e.g. q1 = q2 = 0). With `others` empty the
/// maximum runs over every other point; otherwise over the points named there. Throws
/// std::invalid_argument for an unknown name or a set with fewer than two points.
AdditiveUncertainty additive_uncertainty(const FrequencyResponseSet& set, const std::string& nominal,
                                         const std::vector<std::string>& others = {});

/// Δ_G around a given nominal response G0 (nf matrices ny×nu on the set's grid), e.g. the fitted
/// parametric model at the nominal configuration as in the paper; the maximum runs over the
/// points named in `points`, or over every point of the set (the nominal one included) when it
/// is empty. `label` names G0 in the result. Throws std::invalid_argument for a size mismatch or
/// an unknown name.
AdditiveUncertainty additive_uncertainty(const FrequencyResponseSet& set, const std::vector<MatrixXcd>& nominal,
                                         const std::string& label, const std::vector<std::string>& points = {});

struct UncertaintyWeightOptions {
  /// Number of poles = number of zeros of W_Δ (biproper), ≥ 1. Realised as ⌊order/2⌋ second-order
  /// sections (complex or real root pairs) and one first-order section if the order is odd.
  int order = 2;
  /// Weight of log-magnitude residuals where W_Δ is below the data during the fit (the final
  /// gain shift makes W_Δ ≥ Δ everywhere regardless); > 0.
  double underbound_penalty = 10.0;
  int max_iterations = 300;  ///< Levenberg-Marquardt iterations, ≥ 1
};

/// A continuous W_Δ(s) = g·∏ n_i(s)/d_i(s) with every root of every section in the open left half
/// plane (stable and minimum phase), g > 0, and |W_Δ(jω_k)| ≥ Δ(ω_k) at every given sample.
/// (Tustin discretisation keeps both properties: it maps the left half plane into the unit disc.)
struct UncertaintyWeight {
  TransferFunction weight;       ///< 1×1, sample_time 0
  VectorXcd poles, zeros;        ///< `order` each, Re < 0
  double min_ratio = 0.0;        ///< min_k |W_Δ(jω_k)|/Δ(ω_k) over samples with Δ > 0, ≥ 1
  double max_ratio = 0.0;        ///< max_k of the same ratio (the overbound's conservatism)
  double log_rms = 0.0;          ///< RMS of log(|W_Δ|/Δ) over those samples (natural log)
  int iterations = 0;            ///< Levenberg-Marquardt iterations over all starts
};

/// Fits W_Δ of `options.order` to `bound` (≥ 0, nf) on `frequencies` (rad/s, increasing, > 0):
/// Levenberg-Marquardt on the sections' log natural frequencies and log damping ratios and the
/// log gain from three starts (flat, falling, rising), minimising the squared log-magnitude error
/// with underbounding penalised; the best fit is kept and its
/// gain raised so that W_Δ ≥ Δ on every sample. Samples with Δ = 0 impose nothing; at least
/// one must be > 0. Throws std::invalid_argument naming the field.
UncertaintyWeight fit_uncertainty_weight(const VectorXd& frequencies, const VectorXd& bound,
                                         const UncertaintyWeightOptions& options = {});

}  // namespace fdtune::identification
