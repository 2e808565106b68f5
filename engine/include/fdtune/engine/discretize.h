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
StateSpace discretize(const StateSpace& sys, double ts, const DiscretizationOptions& options = {});

}  // namespace fdtune
