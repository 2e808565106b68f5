#pragma once
// Dense linear-algebra kernels for model reduction: Lyapunov and Sylvester equations by
// Bartels–Stewart on the complex Schur form, ordered real Schur decomposition, and gramian
// factors. All routines are O(n³) and use orthogonal (unitary) transformations only.

#include "fdtune/engine/types.h"

#include <functional>

namespace fdtune::linalg {

/// Solves the continuous Lyapunov equation A X + X Aᵀ + Q = 0 for X.
/// A and Q are n×n (n ≥ 0); requires λi(A) + λj(A) ≠ 0 for all i, j (e.g. A Hurwitz).
/// X is symmetric (symmetrised) when Q is symmetric. Throws std::invalid_argument naming
/// `A`/`Q` on bad sizes, non-finite entries or a (numerically) singular equation.
MatrixXd lyapunov_continuous(const MatrixXd& A, const MatrixXd& Q);

/// Solves the discrete Lyapunov (Stein) equation A X Aᵀ − X + Q = 0 for X.
/// A and Q are n×n; requires λi(A)·λj(A) ≠ 1 for all i, j (e.g. A Schur stable, |λ| < 1).
MatrixXd lyapunov_discrete(const MatrixXd& A, const MatrixXd& Q);

/// Solves the Sylvester equation A X + X B = C for X.
/// A is n×n, B is m×m, C is n×m; requires λi(A) + λj(B) ≠ 0 for all i, j.
MatrixXd sylvester(const MatrixXd& A, const MatrixXd& B, const MatrixXd& C);

/// Real Schur decomposition A = Q T Qᵀ with a chosen eigenvalue set first.
struct OrderedSchur {
  MatrixXd Q;                  ///< n×n orthogonal
  MatrixXd T;                  ///< n×n, Qᵀ A Q = [T11 T12; 0 T22], T11 and T22 quasi-upper-triangular
  Eigen::Index selected = 0;   ///< size of T11, which holds exactly the selected eigenvalues
};

/// Reorders the Schur form of A so that the eigenvalues λ with select(λ) == true come first.
/// The selected set must be closed under complex conjugation (it is if `select` is, e.g.
/// "Re λ ≥ −margin"); otherwise throws std::invalid_argument. The complex Schur form is reordered
/// by adjacent swaps (unitary Givens rotations), then a real orthonormal basis of the invariant
/// subspace is extracted and each diagonal block is brought to real Schur form.
OrderedSchur ordered_schur(const MatrixXd& A, const std::function<bool(cd)>& select);

/// Factor L (n×r, r ≤ n) with X ≈ L Lᵀ of a symmetric positive semi-definite X, from its
/// symmetric eigendecomposition; eigenvalues below zero (rounding) are clipped to zero and the
/// corresponding columns dropped. Throws if X is not square or has an eigenvalue below
/// −1e-8·‖X‖₂ (clearly indefinite).
MatrixXd psd_factor(const MatrixXd& X, const std::string& field = "X");

/// Controllability gramian P: A P + P Aᵀ + B Bᵀ = 0 (continuous) or A P Aᵀ − P + B Bᵀ = 0
/// (discrete). A n×n stable, B n×m. Returns the symmetric P (n×n).
MatrixXd controllability_gramian(const MatrixXd& A, const MatrixXd& B, bool discrete);
/// Observability gramian Q: Aᵀ Q + Q A + Cᵀ C = 0 or Aᵀ Q A − Q + Cᵀ C = 0. C is p×n.
MatrixXd observability_gramian(const MatrixXd& A, const MatrixXd& C, bool discrete);

/// Square-root (factor) gramians: Lc with P = Lc Lcᵀ and Lo with Q = Lo Loᵀ (see psd_factor).
MatrixXd controllability_gramian_factor(const MatrixXd& A, const MatrixXd& B, bool discrete);
MatrixXd observability_gramian_factor(const MatrixXd& A, const MatrixXd& C, bool discrete);

}  // namespace fdtune::linalg
