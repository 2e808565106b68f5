#pragma once
// Analysis of the negative-feedback loop L = P K of a measured plant P (FRF) and a controller K
// (state space), per operating point: the Nyquist verdict with the plant's and the controller's
// unstable poles and integrators, the margins and the sensitivity peaks. `fdtune analyze`, the
// design's per-point report and the PID tuner all judge a loop by this one analysis.

#include "fdtune/engine/analysis.h"
#include "fdtune/engine/frequency_response.h"
#include "fdtune/engine/lti.h"

#include <vector>

namespace fdtune {

/// Open-loop poles of the plant that its FRF cannot show; the Nyquist count needs them.
struct PlantPoles {
  int unstable = 0;     ///< poles with Re s > 0 (|z| > 1)
  int integrators = 0;  ///< poles at s = 0 (z = 1), around which the Nyquist contour is indented
};

struct LoopOptions {
  PlantPoles plant;
  /// Only the Nyquist verdict: `margins` stays empty and `peaks` zero (the check a tuner repeats).
  bool stability_only = false;
};

/// The loop L = P K at one operating point.
struct LoopReport {
  int open_loop_unstable = 0;  ///< the plant's plus the controller's unstable poles
  int integrators = 0;         ///< the plant's plus the controller's poles at s = 0 (z = 1)
  /// Controller poles on the stability boundary away from s = 0 (z = 1): the contour cannot be
  /// indented around them, so when > 0 the Nyquist test is not run (`nyquist.stable` false,
  /// `nyquist.closed_loop_unstable` −1).
  int controller_boundary_poles = 0;
  NyquistResult nyquist;         ///< generalized Nyquist test on det(I + L)
  std::vector<Margins> margins;  ///< per channel: the margins of L (SISO), loop-at-a-time (MIMO)
  SensitivityPeaks peaks;        ///< σ̄((I + L)⁻¹) and σ̄(L (I + L)⁻¹) of the full loop

  bool stable() const { return nyquist.stable; }
  /// Smallest phase margin over the channels (deg); +inf without channels or crossovers.
  double min_phase_margin_deg() const;
};

/// Analyses L = P K on the plant's grid; K (nu × ny, the plant's sample time) is evaluated there.
/// Throws std::invalid_argument for mismatched sizes or sample times and negative pole counts.
LoopReport analyze_loop(const FrequencyResponse& plant, const StateSpace& controller,
                        const LoopOptions& options = {});
/// The same controller at every operating point of `plant` (K evaluated and its poles counted
/// once); one report per operating point, in order.
std::vector<LoopReport> analyze_loop(const FrequencyResponseSet& plant, const StateSpace& controller,
                                     const LoopOptions& options = {});

}  // namespace fdtune
