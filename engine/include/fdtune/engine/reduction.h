#pragma once
// Minimal realisation, stable/unstable decomposition and balanced truncation.

#include "fdtune/engine/lti.h"

namespace fdtune {

/// Removes uncontrollable and unobservable states (orthogonal staircase reduction);
/// `tol` is relative to the norms of A and B (or C).
StateSpace minimal_realization(const StateSpace& sys, double tol = 1e-9);

/// G = G_stable + G_unstable, where G_unstable holds every pole with Re λ ≥ -margin (continuous)
/// or |λ| ≥ 1 - margin (discrete), integrators included. D stays in the stable part.
struct StableDecomposition {
  StateSpace stable;
  StateSpace unstable;
};
StableDecomposition stable_decomposition(const StateSpace& sys, double margin = 1e-8);

/// Hankel singular values of the stable part, descending.
VectorXd hankel_singular_values(const StateSpace& sys, double margin = 1e-8);

struct BalancedTruncationResult {
  StateSpace reduced;                 ///< order = stable order kept + unstable order
  VectorXd hankel_singular_values;    ///< of the stable part, descending
  double error_bound = 0.0;           ///< 2 Σ of the discarded Hankel singular values
  Eigen::Index unstable_states = 0;   ///< states kept apart (unstable, integrators)
};
/// Square-root balanced truncation of the stable part to `order` total states; the unstable and
/// integrating part is kept unchanged and added back. Throws if order < the unstable order.
BalancedTruncationResult balanced_truncation(const StateSpace& sys, Eigen::Index order, double margin = 1e-8);

}  // namespace fdtune
