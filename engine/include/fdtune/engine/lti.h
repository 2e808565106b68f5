#pragma once
// Linear time-invariant systems: state space and transfer functions, and their frequency response.

#include "fdtune/engine/frequency_response.h"
#include "fdtune/engine/types.h"

#include <vector>

namespace fdtune {

/// x' = A x + B u, y = C x + D u (continuous, sample_time = 0) or
/// x[k+1] = A x[k] + B u[k], y[k] = C x[k] + D u[k] (discrete, sample_time > 0 in s).
///
/// | matrix | size  |
/// |--------|-------|
/// | A      | nx×nx |
/// | B      | nx×nu |
/// | C      | ny×nx |
/// | D      | ny×nu |
struct StateSpace {
  static constexpr const char* kSchema = "fdtune.ss/1";

  MatrixXd A, B, C, D;
  double sample_time = 0.0;

  StateSpace() = default;
  /// Validates dimensions and finiteness (throws std::invalid_argument naming the matrix).
  StateSpace(MatrixXd a, MatrixXd b, MatrixXd c, MatrixXd d, double ts = 0.0);
  /// A static gain D (nx = 0).
  static StateSpace gain(const MatrixXd& d, double ts = 0.0);

  Eigen::Index states() const { return A.rows(); }
  Eigen::Index inputs() const { return D.cols(); }
  Eigen::Index outputs() const { return D.rows(); }
  bool is_discrete() const { return sample_time > 0.0; }

  void validate(const std::string& field = "state_space") const;
  /// Eigenvalues of A.
  VectorXcd poles() const;
  /// Asymptotic stability: Re λ < 0 (continuous) or |λ| < 1 (discrete), with margin `tol`.
  bool is_stable(double tol = 0.0) const;
};

/// Number of poles strictly in the unstable region (Re λ > tol or |λ| > 1 + tol) and the number
/// on the stability boundary at s = 0 / z = 1 (integrators, |λ - boundary point| ≤ tol).
struct PoleCount {
  int unstable = 0;
  int integrators = 0;
  int other_boundary = 0;  ///< on the boundary elsewhere (imaginary axis / unit circle, not s=0/z=1)
};
/// `tol` is absolute on |λ| scales of order one (defective eigenvalues such as a double
/// integrator are only accurate to about sqrt(eps), hence the loose default).
PoleCount count_poles(const StateSpace& sys, double tol = 1e-6);

/// Evaluation point of frequency ω (rad/s): jω or exp(jω·Ts).
cd frequency_point(double omega, double sample_time);

/// Frequency response on a grid (rad/s). Reduces A once to Hessenberg form and solves one
/// Hessenberg system per frequency (O(nx²·nu) each). Throws if the grid is invalid.
FrequencyResponse frequency_response(const StateSpace& sys, const VectorXd& frequencies);
/// Frequency response at one complex point s (or z): C (sI - A)^{-1} B + D.
MatrixXcd evaluate(const StateSpace& sys, cd point);

/// Reusable evaluator of C (pI - A)^{-1} B + D at many points p.
///
/// When A is diagonalisable with a well-conditioned eigenvector matrix V (κ(V) ≤
/// `kModalConditionLimit`), the modal form C V (pI - Λ)^{-1} V^{-1} B + D costs O(nx·ny·nu) per
/// point (κ(V) is bounded by ‖V‖_F‖V⁻¹‖_F). Its rounding error is bounded at every point by
/// eps·Σ_i |term_i|·(κ(V) + nx + κ_i·‖A‖_F·|p - λ_i|⁻¹), κ_i the condition number of eigenvalue λ_i
/// (the last part covers eigenvalue errors near lightly damped poles); where that bound exceeds
/// `kModalRelativeAccuracy` of the result (the terms cancel), and always when V is ill-conditioned,
/// the point is evaluated from the Hessenberg form of A (orthogonal reduction done once, one
/// O(nx²·nu) Hessenberg solve per point; the reduction is done on the first such point).
/// Not thread-safe (internal workspace): use one evaluator per thread.
class FrequencyEvaluator {
 public:
  static constexpr double kModalConditionLimit = 1e5;
  static constexpr double kModalRelativeAccuracy = 1e-10;

  explicit FrequencyEvaluator(const StateSpace& sys);
  /// Response at complex point s (continuous) or z (discrete) into `out` (ny×nu; resized only if
  /// its size differs). At a pole the result is not finite.
  void evaluate(cd point, MatrixXcd& out) const;
  /// Responses at many points at once (out resized to points.size(); in the modal form one
  /// matrix product over all points). Same values and accuracy as the single-point call.
  void evaluate(const VectorXcd& points, std::vector<MatrixXcd>& out) const;
  const StateSpace& system() const { return sys_; }
  /// True if the modal (diagonal) form is used.
  bool modal() const { return modal_; }
  /// Points evaluated so far in Hessenberg form although the modal form is available.
  long long fallbacks() const { return fallbacks_; }

 private:
  void evaluate_hessenberg(cd point, MatrixXcd& out) const;
  void prepare_hessenberg() const;

  StateSpace sys_;
  bool modal_ = false;
  double modal_error_factor_ = 0.0;  ///< eps·(κ(V) + nx)
  VectorXd eigen_error_factor_;      ///< eps·κ_i·‖A‖_F per eigenvalue
  VectorXcd eigenvalues_;  ///< Λ (modal form)
  MatrixXcd residues_;     ///< (ny·nu) × nx: column i = vec(C V e_i e_iᵀ V⁻¹ B)
  VectorXd residue_sum_;   ///< Σ over entries of |residues_| per column
  MatrixXcd d_;            ///< D
  mutable bool hessenberg_ready_ = false;
  mutable MatrixXcd minus_h_;  ///< -Qᵀ A Q (upper Hessenberg)
  mutable MatrixXcd qtb_;      ///< Qᵀ B
  mutable MatrixXcd cq_;       ///< C Q
  mutable MatrixXcd work_;
  mutable MatrixXcd rhs_;
  mutable long long fallbacks_ = 0;
};

/// Matrix of SISO rational functions num[i][j](s)/den[i][j](s); coefficients in descending powers
/// of s (continuous) or z (discrete, sample_time > 0).
struct TransferFunction {
  std::vector<std::vector<VectorXd>> num;  ///< ny × nu polynomials
  std::vector<std::vector<VectorXd>> den;  ///< ny × nu polynomials (leading coefficient ≠ 0)
  double sample_time = 0.0;

  TransferFunction() = default;
  /// SISO constructor.
  TransferFunction(VectorXd numerator, VectorXd denominator, double ts = 0.0);

  Eigen::Index outputs() const { return static_cast<Eigen::Index>(num.size()); }
  Eigen::Index inputs() const { return num.empty() ? 0 : static_cast<Eigen::Index>(num.front().size()); }
  void validate(const std::string& field = "transfer_function") const;
  /// Response at a complex point.
  MatrixXcd evaluate(cd point) const;
};

/// Frequency response of a transfer function on a grid (rad/s).
FrequencyResponse frequency_response(const TransferFunction& tf, const VectorXd& frequencies);

/// Realisation of a transfer function (each entry in controllable canonical form, stacked, then
/// made minimal). Requires proper entries (deg num ≤ deg den).
StateSpace to_state_space(const TransferFunction& tf);
/// Transfer function of a state-space model (entry-wise, from poles and transmission zeros).
TransferFunction to_transfer_function(const StateSpace& sys);

/// Polynomial helpers (descending powers).
VectorXd poly_from_roots(const VectorXcd& roots);
VectorXd poly_multiply(const VectorXd& a, const VectorXd& b);
cd poly_evaluate(const VectorXd& p, cd x);

}  // namespace fdtune
