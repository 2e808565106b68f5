#pragma once
// Internal: the per-block matrix operations of the interior-point core's block-by-block path
// (Cholesky, inverse, the direction's products, the step-length tests).

#include "ipm_core.h"

#include <Eigen/Dense>
#include <Eigen/Eigenvalues>

#include <cmath>
#include <limits>

namespace fdtune::sdp::detail {

/// Re tr(a b).
inline double real_trace_product(const Eigen::MatrixXd& a, const Eigen::MatrixXd& b) {
  return (a.array() * b.transpose().array()).sum();
}
inline double real_trace_product(const Eigen::MatrixXcd& a, const Eigen::MatrixXcd& b) {
  return (a.array() * b.transpose().array()).sum().real();
}

/// a ← (a + a^H) / 2 in place (square a).
template <typename Scalar>
void hermitian_part(Mat<Scalar>& a) {
  const Eigen::Index n = a.rows();
  for (Eigen::Index c = 0; c < n; ++c) {
    a(c, c) = Eigen::numext::real(a(c, c));
    for (Eigen::Index r = c + 1; r < n; ++r) {
      const Scalar v = (a(r, c) + Eigen::numext::conj(a(c, r))) * 0.5;
      a(r, c) = v;
      a(c, r) = Eigen::numext::conj(v);
    }
  }
}

/// The per-block matrix work of an iteration with the block size N known at compile time
/// (N = Eigen::Dynamic for other sizes): fixed-size products and factorisations on the stack,
/// several times faster than dynamic-size Eigen at 2×2 … 6×6. Inputs are copied out of the
/// workspace matrices and results written back through Maps (they are sized once, before the
/// iterations).
template <typename Scalar, int N>
struct BlockOps {
  using F = Eigen::Matrix<Scalar, N, N>;
  using CMap = Eigen::Map<const F>;
  using MMap = Eigen::Map<F>;
  /// A fixed-size copy (Eigen's products of fixed-size Maps run ~8x slower than of owned
  /// fixed-size matrices); a Map for Dynamic.
  static auto in(const Mat<Scalar>& a) {
    if constexpr (N == Eigen::Dynamic) {
      return CMap(a.data(), a.rows(), a.cols());
    } else {
      return F(CMap(a.data(), a.rows(), a.cols()));
    }
  }
  static MMap out(Mat<Scalar>& a) { return MMap(a.data(), a.rows(), a.cols()); }

  /// A = L L^H from A's lower triangle (A Hermitian); false unless positive definite (or if
  /// A holds NaN). Real diagonal, so no complex division and no norms (Eigen's LLT spends
  /// most of a 6×6 factorisation in hypot for its l1-norm).
  template <typename AT>
  static bool cholesky(const AT& A, F& L) {
    const Eigen::Index n = A.rows();
    L.setZero(n, n);
    for (Eigen::Index j = 0; j < n; ++j) {
      double d = Eigen::numext::real(A(j, j));
      for (Eigen::Index k = 0; k < j; ++k) d -= Eigen::numext::abs2(L(j, k));
      if (!(d > 0)) return false;
      const double ljj = std::sqrt(d), inv = 1.0 / ljj;
      L(j, j) = ljj;
      for (Eigen::Index i = j + 1; i < n; ++i) {
        Scalar v = A(i, j);
        for (Eigen::Index k = 0; k < j; ++k) v -= L(i, k) * Eigen::numext::conj(L(j, k));
        L(i, j) = v * inv;
      }
    }
    return true;
  }
  /// L^-1 of a lower-triangular L with a real positive diagonal.
  static F lower_inverse(const F& L) {
    const Eigen::Index n = L.rows();
    F X = F::Zero(n, n);
    for (Eigen::Index j = 0; j < n; ++j) {
      X(j, j) = 1.0 / Eigen::numext::real(L(j, j));
      for (Eigen::Index i = j + 1; i < n; ++i) {
        Scalar v(0);
        for (Eigen::Index k = j; k < i; ++k) v += L(i, k) * X(k, j);
        X(i, j) = -v / Eigen::numext::real(L(i, i));
      }
    }
    return X;
  }
  /// S^-1 = X^H X with X = chol(S)^-1; false if S or Z is not positive definite.
  template <typename PB>
  static bool factor(PB& b) {
    F Ls, Lz;
    if (!cholesky(in(b.S), Ls) || !cholesky(in(b.Z), Lz)) return false;
    const F Xs = lower_inverse(Ls);
    out(b.Sinv).noalias() = Xs.adjoint() * Xs;
    hermitian_part(b.Sinv);
    return true;
  }
  /// dst = target S^-1 - Z - S^-1 A Z [- S^-1 dSa dZa] (W, with A = Rp).
  template <typename PB>
  static void target_minus(PB& b, const Mat<Scalar>& A, double target, bool predictor, Mat<Scalar>& dst) {
    const auto Sinv = in(b.Sinv);
    const auto Z = in(b.Z);
    F d = Sinv * target - Z;
    F t = Sinv * in(A);
    d.noalias() -= t * Z;
    if (!predictor) {
      t.noalias() = Sinv * in(b.dSa);
      d.noalias() -= t * in(b.dZa);
    }
    out(dst) = d;
  }
  /// dst = W - S^-1 A Z (the dual direction from W = T - S^-1 Rp Z and A = dS - Rp).
  template <typename PB>
  static void w_minus(PB& b, const Mat<Scalar>& A, Mat<Scalar>& dst) {
    const F t = in(b.Sinv) * in(A);
    F d = in(b.W);
    d.noalias() -= t * in(b.Z);
    out(dst) = d;
  }
  /// Whether A + alpha D is positive definite (Cholesky test).
  static bool definite_at(const Mat<Scalar>& A, const Mat<Scalar>& D, double alpha) {
    const F t = in(A) + alpha * in(D);
    F L;
    return cholesky(t, L);
  }
  /// Largest α ≤ ∞ with A + α D ⪰ 0 (A ≻ 0) from the smallest eigenvalue of X D X^H, X = chol(A)^-1
  /// (recomputed here: only the few blocks that fail the Cholesky test need it).
  static double max_step(const Mat<Scalar>& A, const Mat<Scalar>& D) {
    F L;
    if (!cholesky(in(A), L)) return 0.0;
    const F X = lower_inverse(L);
    const F t = X * in(D);
    F h;
    h.noalias() = t * X.adjoint();
    const F hh = (h + h.adjoint()) * 0.5;
    const Eigen::SelfAdjointEigenSolver<F> eig(hh, Eigen::EigenvaluesOnly);
    const double lmin = eig.eigenvalues().minCoeff();
    if (!std::isfinite(lmin)) return 0.0;
    return lmin < 0 ? -1.0 / lmin : std::numeric_limits<double>::infinity();
  }
};

/// Calls fn(BlockOps<Scalar, N>{}) with N = n for the common small sizes, else Dynamic.
template <typename Scalar, typename Fn>
void with_block_ops(Eigen::Index n, Fn&& fn) {
  switch (n) {
    case 2: fn(BlockOps<Scalar, 2>{}); return;
    case 3: fn(BlockOps<Scalar, 3>{}); return;
    case 4: fn(BlockOps<Scalar, 4>{}); return;
    case 6: fn(BlockOps<Scalar, 6>{}); return;
    default: fn(BlockOps<Scalar, Eigen::Dynamic>{}); return;
  }
}

/// y ← H_ll^-1 y from the block's Cholesky factor.
template <typename PB, typename M>
void solve_hll(const PB& b, M& y) {
  b.HllL.template triangularView<Eigen::Lower>().solveInPlace(y);
  b.HllL.transpose().template triangularView<Eigen::Upper>().solveInPlace(y);
}

}  // namespace fdtune::sdp::detail
