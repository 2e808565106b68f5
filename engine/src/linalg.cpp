#include "fdtune/engine/linalg.h"

#include <Eigen/Eigenvalues>
#include <Eigen/SVD>

#include <cmath>
#include <limits>
#include <string>
#include <vector>

namespace fdtune::linalg {
namespace {

constexpr double kEps = std::numeric_limits<double>::epsilon();

std::string dims(const MatrixXd& m) { return std::to_string(m.rows()) + "x" + std::to_string(m.cols()); }

void check_finite(const MatrixXd& m, const std::string& field) {
  for (Eigen::Index j = 0; j < m.cols(); ++j)
    for (Eigen::Index i = 0; i < m.rows(); ++i)
      if (!std::isfinite(m(i, j)))
        throw_invalid(field, "entry (" + std::to_string(i) + "," + std::to_string(j) + ") is not finite");
}

void check_square(const MatrixXd& m, const std::string& field) {
  if (m.rows() != m.cols()) throw_invalid(field, "must be square, got " + dims(m));
  check_finite(m, field);
}

void check_same_size(const MatrixXd& q, Eigen::Index n, const std::string& field) {
  if (q.rows() != n || q.cols() != n)
    throw_invalid(field, "must be " + std::to_string(n) + "x" + std::to_string(n) + " like A, got " + dims(q));
  check_finite(q, field);
}

std::string format_complex(cd z) { return "(" + format_number(z.real()) + (z.imag() < 0 ? "" : "+") + format_number(z.imag()) + "j)"; }

struct ComplexSchurForm {
  MatrixXcd U;  ///< unitary
  MatrixXcd T;  ///< upper triangular, A = U T Uᴴ
};

ComplexSchurForm complex_schur(const MatrixXd& A) {
  ComplexSchurForm f;
  if (A.rows() == 0) {
    f.U.resize(0, 0);
    f.T.resize(0, 0);
    return f;
  }
  Eigen::ComplexSchur<MatrixXcd> schur(A.rows());
  schur.compute(A.cast<cd>(), true);
  if (schur.info() != Eigen::Success) throw_invalid("A", "complex Schur decomposition did not converge");
  f.U = schur.matrixU();
  f.T = schur.matrixT();
  f.T.triangularView<Eigen::StrictlyLower>().setZero();
  return f;
}

bool is_symmetric(const MatrixXd& q) {
  const double scale = q.cwiseAbs().maxCoeff();
  return (q - q.transpose()).cwiseAbs().maxCoeff() <= 1e-12 * scale;
}

}  // namespace

MatrixXd lyapunov_continuous(const MatrixXd& A, const MatrixXd& Q) {
  check_square(A, "A");
  const Eigen::Index n = A.rows();
  check_same_size(Q, n, "Q");
  if (n == 0) return MatrixXd(0, 0);

  const ComplexSchurForm s = complex_schur(A);
  const VectorXcd lambda = s.T.diagonal();
  const double thresh = 100.0 * static_cast<double>(n) * kEps * std::max(A.norm(), std::numeric_limits<double>::min());
  for (Eigen::Index i = 0; i < n; ++i)
    for (Eigen::Index j = 0; j < n; ++j)
      if (std::abs(lambda(i) + std::conj(lambda(j))) <= thresh)
        throw_invalid("A", "Lyapunov equation A X + X A^T + Q = 0 is singular: eigenvalues " +
                               format_complex(lambda(i)) + " and " + format_complex(lambda(j)) +
                               " satisfy λi + conj(λj) ≈ 0 (A must have no eigenvalues symmetric about the "
                               "imaginary axis, e.g. be Hurwitz)");

  // T Y + Y Tᴴ + Qt = 0 with Y = Uᴴ X U; Tᴴ is lower triangular, so column j depends on k > j.
  const MatrixXcd qt = s.U.adjoint() * Q.cast<cd>() * s.U;
  MatrixXcd y = MatrixXcd::Zero(n, n);
  MatrixXcd m(n, n);
  for (Eigen::Index j = n - 1; j >= 0; --j) {
    VectorXcd rhs = -qt.col(j);
    const Eigen::Index tail = n - j - 1;
    if (tail > 0) rhs.noalias() -= y.rightCols(tail) * s.T.row(j).tail(tail).adjoint();
    m = s.T;
    m.diagonal().array() += std::conj(s.T(j, j));
    y.col(j) = m.triangularView<Eigen::Upper>().solve(rhs);
  }
  MatrixXd x = (s.U * y * s.U.adjoint()).real();
  if (is_symmetric(Q)) x = (0.5 * (x + x.transpose())).eval();
  return x;
}

MatrixXd lyapunov_discrete(const MatrixXd& A, const MatrixXd& Q) {
  check_square(A, "A");
  const Eigen::Index n = A.rows();
  check_same_size(Q, n, "Q");
  if (n == 0) return MatrixXd(0, 0);

  const ComplexSchurForm s = complex_schur(A);
  const VectorXcd lambda = s.T.diagonal();
  const double anorm = A.norm();
  const double thresh = 100.0 * static_cast<double>(n) * kEps * std::max(1.0, anorm * anorm);
  for (Eigen::Index i = 0; i < n; ++i)
    for (Eigen::Index j = 0; j < n; ++j)
      if (std::abs(lambda(i) * std::conj(lambda(j)) - 1.0) <= thresh)
        throw_invalid("A", "discrete Lyapunov equation A X A^T - X + Q = 0 is singular: eigenvalues " +
                               format_complex(lambda(i)) + " and " + format_complex(lambda(j)) +
                               " satisfy λi·conj(λj) ≈ 1 (A must have no eigenvalues on or mirrored about the "
                               "unit circle, e.g. |λ| < 1)");

  // T Y Tᴴ − Y + Qt = 0: (conj(t_jj) T − I) y_j = −q_j − T Σ_{k>j} conj(t_jk) y_k.
  const MatrixXcd qt = s.U.adjoint() * Q.cast<cd>() * s.U;
  MatrixXcd y = MatrixXcd::Zero(n, n);
  MatrixXcd m(n, n);
  VectorXcd w(n);
  for (Eigen::Index j = n - 1; j >= 0; --j) {
    VectorXcd rhs = -qt.col(j);
    const Eigen::Index tail = n - j - 1;
    if (tail > 0) {
      w.noalias() = y.rightCols(tail) * s.T.row(j).tail(tail).adjoint();
      rhs.noalias() -= s.T.triangularView<Eigen::Upper>() * w;
    }
    m = std::conj(s.T(j, j)) * s.T;
    m.diagonal().array() -= 1.0;
    y.col(j) = m.triangularView<Eigen::Upper>().solve(rhs);
  }
  MatrixXd x = (s.U * y * s.U.adjoint()).real();
  if (is_symmetric(Q)) x = (0.5 * (x + x.transpose())).eval();
  return x;
}

MatrixXd sylvester(const MatrixXd& A, const MatrixXd& B, const MatrixXd& C) {
  check_square(A, "A");
  check_square(B, "B");
  if (C.rows() != A.rows() || C.cols() != B.rows())
    throw_invalid("C", "must be " + std::to_string(A.rows()) + "x" + std::to_string(B.rows()) +
                           " (rows of A x rows of B), got " + dims(C));
  check_finite(C, "C");
  const Eigen::Index n = A.rows(), m = B.rows();
  if (n == 0 || m == 0) return MatrixXd::Zero(n, m);

  const ComplexSchurForm sa = complex_schur(A);
  const ComplexSchurForm sb = complex_schur(B);
  const double thresh = 100.0 * static_cast<double>(std::max(n, m)) * kEps *
                        std::max(A.norm() + B.norm(), std::numeric_limits<double>::min());
  for (Eigen::Index i = 0; i < n; ++i)
    for (Eigen::Index j = 0; j < m; ++j)
      if (std::abs(sa.T(i, i) + sb.T(j, j)) <= thresh)
        throw_invalid("A", "Sylvester equation A X + X B = C is singular: eigenvalue " + format_complex(sa.T(i, i)) +
                               " of A and " + format_complex(sb.T(j, j)) + " of B sum to ≈ 0");

  // Ta Y + Y Tb = Ct with Y = Uᴴ X V; Tb upper triangular, so column j depends on k < j.
  const MatrixXcd ct = sa.U.adjoint() * C.cast<cd>() * sb.U;
  MatrixXcd y = MatrixXcd::Zero(n, m);
  MatrixXcd mat(n, n);
  for (Eigen::Index j = 0; j < m; ++j) {
    VectorXcd rhs = ct.col(j);
    if (j > 0) rhs.noalias() -= y.leftCols(j) * sb.T.col(j).head(j);
    mat = sa.T;
    mat.diagonal().array() += sb.T(j, j);
    y.col(j) = mat.triangularView<Eigen::Upper>().solve(rhs);
  }
  return (sa.U * y * sb.U.adjoint()).real();
}

OrderedSchur ordered_schur(const MatrixXd& A, const std::function<bool(cd)>& select) {
  check_square(A, "A");
  const Eigen::Index n = A.rows();
  OrderedSchur out;
  if (n == 0) {
    out.Q.resize(0, 0);
    out.T.resize(0, 0);
    return out;
  }

  ComplexSchurForm s = complex_schur(A);
  MatrixXcd& t = s.T;
  MatrixXcd& u = s.U;
  std::vector<bool> flag(static_cast<std::size_t>(n));
  for (Eigen::Index i = 0; i < n; ++i) flag[static_cast<std::size_t>(i)] = select(t(i, i));

  // Swap the adjacent diagonal entries k, k+1: the unitary G has as first column the unit
  // eigenvector of [a t; 0 b] for b, so Gᴴ [a t; 0 b] G = [b t'; 0 a].
  auto swap = [&](Eigen::Index k) {
    const cd a = t(k, k), b = t(k + 1, k + 1);
    const cd v0 = t(k, k + 1), v1 = b - a;
    const double r = std::hypot(std::abs(v0), std::abs(v1));
    if (r == 0.0) return;  // equal eigenvalues, already "swapped"
    const cd c = v0 / r, sn = v1 / r;
    // G = [c, −conj(sn); sn, conj(c)]
    for (Eigen::Index col = k; col < n; ++col) {  // rows k, k+1 ← Gᴴ · rows
      const cd x = t(k, col), yv = t(k + 1, col);
      t(k, col) = std::conj(c) * x + std::conj(sn) * yv;
      t(k + 1, col) = -sn * x + c * yv;
    }
    for (Eigen::Index row = 0; row <= k + 1; ++row) {  // columns k, k+1 ← columns · G
      const cd x = t(row, k), yv = t(row, k + 1);
      t(row, k) = x * c + yv * sn;
      t(row, k + 1) = -x * std::conj(sn) + yv * std::conj(c);
    }
    for (Eigen::Index row = 0; row < n; ++row) {
      const cd x = u(row, k), yv = u(row, k + 1);
      u(row, k) = x * c + yv * sn;
      u(row, k + 1) = -x * std::conj(sn) + yv * std::conj(c);
    }
    t(k, k) = b;
    t(k + 1, k + 1) = a;
    t(k + 1, k) = 0.0;
  };

  Eigen::Index m = 0;
  for (Eigen::Index i = 0; i < n; ++i) {
    if (!flag[static_cast<std::size_t>(i)]) continue;
    for (Eigen::Index k = i - 1; k >= m; --k) {
      swap(k);
      const bool tmp = flag[static_cast<std::size_t>(k)];
      flag[static_cast<std::size_t>(k)] = flag[static_cast<std::size_t>(k + 1)];
      flag[static_cast<std::size_t>(k + 1)] = tmp;
    }
    ++m;
  }
  out.selected = m;

  // Real orthonormal basis of span(U1): for a conjugate-closed set span(U1) = span(conj U1), so
  // [Re U1, Im U1] has exactly m unit singular values and m zero ones.
  MatrixXd qfull;
  if (m == 0 || m == n) {
    qfull = MatrixXd::Identity(n, n);
  } else {
    MatrixXd basis(n, 2 * m);
    basis.leftCols(m) = u.leftCols(m).real();
    basis.rightCols(m) = u.leftCols(m).imag();
    Eigen::JacobiSVD<MatrixXd> svd(basis, Eigen::ComputeThinU);
    const VectorXd& sv = svd.singularValues();
    if (sv(m) > 1e-6 * sv(0))
      throw_invalid("select", "the selected eigenvalues (" + std::to_string(m) +
                                  ") are not closed under complex conjugation: the invariant subspace is not real "
                                  "(singular value " + format_number(sv(m)) + ")");
    const MatrixXd u1 = svd.matrixU().leftCols(m);
    Eigen::HouseholderQR<MatrixXd> qr(u1);
    qfull = qr.householderQ() * MatrixXd::Identity(n, n);
  }
  MatrixXd tr = qfull.transpose() * A * qfull;
  const Eigen::Index rest = n - m;
  if (m > 0 && rest > 0) tr.bottomLeftCorner(rest, m).setZero();

  // Bring each diagonal block to real Schur form: T = Zᵀ [T11 T12; 0 T22] Z, Z = diag(Z1, Z2).
  MatrixXd z = MatrixXd::Identity(n, n);
  out.T = MatrixXd::Zero(n, n);
  if (m > 0) {
    Eigen::RealSchur<MatrixXd> rs(tr.topLeftCorner(m, m));
    z.topLeftCorner(m, m) = rs.matrixU();
    out.T.topLeftCorner(m, m) = rs.matrixT();
  }
  if (rest > 0) {
    Eigen::RealSchur<MatrixXd> rs(tr.bottomRightCorner(rest, rest));
    z.bottomRightCorner(rest, rest) = rs.matrixU();
    out.T.bottomRightCorner(rest, rest) = rs.matrixT();
  }
  if (m > 0 && rest > 0)
    out.T.topRightCorner(m, rest) =
        z.topLeftCorner(m, m).transpose() * tr.topRightCorner(m, rest) * z.bottomRightCorner(rest, rest);
  out.Q = qfull * z;
  // Rounding below the quasi-triangular structure of each block.
  for (Eigen::Index j = 0; j < n; ++j)
    for (Eigen::Index i = j + 2; i < n; ++i) out.T(i, j) = 0.0;
  return out;
}

MatrixXd psd_factor(const MatrixXd& X, const std::string& field) {
  check_square(X, field);
  const Eigen::Index n = X.rows();
  if (n == 0) return MatrixXd(0, 0);
  const MatrixXd sym = 0.5 * (X + X.transpose());
  Eigen::SelfAdjointEigenSolver<MatrixXd> eig(sym);
  if (eig.info() != Eigen::Success) throw_invalid(field, "symmetric eigendecomposition did not converge");
  const VectorXd& lambda = eig.eigenvalues();  // ascending
  const double top = lambda.cwiseAbs().maxCoeff();
  if (lambda(0) < -1e-8 * top)
    throw_invalid(field, "is not positive semi-definite: eigenvalue " + format_number(lambda(0)) +
                             " (largest magnitude " + format_number(top) + ")");
  Eigen::Index keep = 0;
  while (keep < n && lambda(n - 1 - keep) > 0.0) ++keep;
  MatrixXd l(n, keep);
  for (Eigen::Index k = 0; k < keep; ++k) l.col(k) = eig.eigenvectors().col(n - 1 - k) * std::sqrt(lambda(n - 1 - k));
  return l;
}

MatrixXd controllability_gramian(const MatrixXd& A, const MatrixXd& B, bool discrete) {
  check_square(A, "A");
  if (B.rows() != A.rows()) throw_invalid("B", "must have " + std::to_string(A.rows()) + " rows like A, got " + dims(B));
  check_finite(B, "B");
  const MatrixXd q = B * B.transpose();
  MatrixXd p = discrete ? lyapunov_discrete(A, q) : lyapunov_continuous(A, q);
  return 0.5 * (p + p.transpose());
}

MatrixXd observability_gramian(const MatrixXd& A, const MatrixXd& C, bool discrete) {
  check_square(A, "A");
  if (C.cols() != A.rows())
    throw_invalid("C", "must have " + std::to_string(A.rows()) + " columns like A, got " + dims(C));
  check_finite(C, "C");
  const MatrixXd at = A.transpose();
  const MatrixXd q = C.transpose() * C;
  MatrixXd p = discrete ? lyapunov_discrete(at, q) : lyapunov_continuous(at, q);
  return 0.5 * (p + p.transpose());
}

MatrixXd controllability_gramian_factor(const MatrixXd& A, const MatrixXd& B, bool discrete) {
  return psd_factor(controllability_gramian(A, B, discrete), "controllability gramian");
}

MatrixXd observability_gramian_factor(const MatrixXd& A, const MatrixXd& C, bool discrete) {
  return psd_factor(observability_gramian(A, C, discrete), "observability gramian");
}

}  // namespace fdtune::linalg
