#pragma once
// Continuous → discrete conversion.

#include "fdtune/engine/lti.h"

namespace fdtune {

enum class DiscretizationMethod { ZeroOrderHold, Tustin };

struct DiscretizationOptions {
  DiscretizationMethod method = DiscretizationMethod::ZeroOrderHold;
  /// Tustin only: frequency (rad/s) at which the continuous and discrete responses match
  /// exactly; 0 = no prewarping. Must be < π/Ts.
  double prewarp_rad_s = 0.0;
};

/// Discretises a continuous model with sample time `ts` (s). ZOH uses the matrix exponential of
/// [[A, B], [0, 0]]·ts; Tustin uses s = (2/ts)(z-1)/(z+1) (or the prewarped scale).
/// Tustin returns Octave's c2d realisation: with M = (cI - A)^{-1}, Ad = M(cI + A), Bd = √(2c)·M B,
/// Cd = √(2c)·C M, Dd = D + C M B. The state dimension is unchanged.
/// Throws std::invalid_argument for a discrete `sys`, ts ≤ 0 or non-finite, a prewarp frequency
/// outside (0, π/ts) or given with ZOH, or (Tustin) an eigenvalue of A at s = c.
StateSpace discretize(const StateSpace& sys, double ts, const DiscretizationOptions& options = {});

}  // namespace fdtune
