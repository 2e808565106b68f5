#pragma once
// Internal: the fixed-basis LPV parametrisation of eq. 26-28 in the solver's parameter layout.
#include "fdtune/engine/sdp/frequency_lmi.h"
#include "fdtune/engine/synthesis/design.h"

#include <vector>

namespace fdtune::synthesis::detail {

/// U = [X; Y] (r = nout + nin rows, nin columns). Column b of U at (z, σ) = Θ_b lift(σ) β'_b(z),
/// β'_b = R_b^{-T} [φ_b(z); 1], φ_b = (zI − A_b)⁻¹ 1, R_b the Cholesky factor of the basis Gram
/// matrix over the design grid (orthonormalisation). x stacks vec(Θ_b) column-major.
struct Parametrization {
  int nout = 0, nin = 0, degree = 0;
  std::vector<MatrixXd> A;     ///< per column chain
  std::vector<MatrixXd> R, Rinv;
  std::vector<int> offset;     ///< start of Θ_b in x
  int num_params = 0;
  /// A feedforward pair U = [N; D] with F(1) = N(1) D(1)⁻¹ = I for every σ (nout == nin): the
  /// equalities then also hold N(1) = D(1).
  bool unit_static_gain = false;
  int rows() const { return nout + nin; }
  int chain(int b) const { return static_cast<int>(A[b].rows()); }
  int e(int b) const { return chain(b) + 1; }
  int d(int b) const { return e(b) + degree * chain(b); }
  int index(int b, int row, int c) const { return offset[b] + row + rows() * c; }

  static Parametrization build(int nout, int nin, int degree, const ParametrizationSpec& spec, const VectorXd& omega, double ts);
  VectorXcd beta_raw(int b, cd z) const;            ///< [φ_b(z); 1]
  VectorXcd basis(int b, cd z) const;               ///< β'_b(z)
  MatrixXd lift(int b, double sigma) const;         ///< d × e
  VectorXcd coordinates(int b, cd z, double sigma) const { return lift(b, sigma) * basis(b, z); }
  MatrixXcd factors(const VectorXd& x, cd z, double sigma) const;  ///< U (r × nin)
  /// U from given coordinates a[b] = coordinates(b, z, σ) of each column (precomputed).
  MatrixXcd factors(const VectorXd& x, const std::vector<VectorXcd>& a) const {
    MatrixXcd U;
    factors_into(x, a, U);
    return U;
  }
  /// The same into any complex matrix type (the design's per-sample loops use stack matrices):
  /// U(i, b) = Σ_c Θ_b(i, c) a[b](c), real Θ times complex a without a complex copy of Θ.
  template <class M>
  void factors_into(const VectorXd& x, const std::vector<VectorXcd>& a, M& U) const {
    U.resize(rows(), nin);
    for (int b = 0; b < nin; ++b) {
      const double* theta = x.data() + offset[b];  // rows() × d(b), column-major
      const VectorXcd& ab = a[static_cast<size_t>(b)];
      for (int i = 0; i < rows(); ++i) {
        double re = 0, im = 0;
        for (int c = 0; c < d(b); ++c) {
          const double t = theta[i + rows() * c];
          re += t * ab(c).real();
          im += t * ab(c).imag();
        }
        U(i, b) = cd(re, im);
      }
    }
  }
  /// Equalities: Y(1) = 0 for every σ (if integral), X(1) = Y(1) for every σ (if unit_static_gain)
  /// and D2 = I.
  void equalities(bool integral, MatrixXd& A_eq, VectorXd& b_eq) const;
  /// Parameters of D2 = I, everything else 0 (F = 0 for a feedforward pair).
  VectorXd identity_denominator() const;
  LpvFactors to_factors(const VectorXd& x, double ts, const SchedulingMap& map) const;
  /// Solver problem skeleton (basis and lifts of every point; no samples).
  sdp::FrequencyLmiProblem skeleton(const std::vector<cd>& z, const std::vector<double>& sigma) const;
};

}  // namespace fdtune::synthesis::detail
