#pragma once
// Minimal realisation, stable/unstable decomposition and balanced truncation.

#include "fdtune/engine/lti.h"

namespace fdtune {

/// Removes uncontrollable and unobservable states (orthogonal staircase reduction, controllability
/// then observability); the transfer function is unchanged. A rank is decided by the singular
/// values above tol·max(‖A‖_F, ‖B‖_F) (or ‖C‖_F for observability); tol ∈ [0, 1).
StateSpace minimal_realization(const StateSpace& sys, double tol = 1e-9);

/// G = G_stable + G_unstable, where G_unstable holds every pole with Re λ ≥ -margin (continuous)
/// or |λ| ≥ 1 - margin (discrete), integrators included. D stays in the stable part.
/// Computed by an ordered real Schur form and a Sylvester solve (both parts are real, in Schur
/// coordinates). Throws if margin < 0 (or ≥ 1 for a discrete system).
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
/// integrating part is kept unchanged and added back. Throws if order < the unstable order or
/// order > states(). Stable states whose Hankel singular value is numerically zero
/// (≤ max(n, 10)·eps·σ₁: uncontrollable or unobservable) are dropped even within `order`, so
/// reduced.states() can be below `order`; error_bound still sums every discarded value.
BalancedTruncationResult balanced_truncation(const StateSpace& sys, Eigen::Index order, double margin = 1e-8);

}  // namespace fdtune
