// The fixed-basis LPV parametrisation of eq. 26-28 (see parametrization.h).
#include "parametrization.h"

#include "fdtune/engine/types.h"

#include <cmath>

namespace fdtune::synthesis::detail {

Parametrization Parametrization::build(int nout, int nin, int degree, const ParametrizationSpec& spec, const VectorXd& omega,
                                       double ts) {
  Parametrization p;
  p.nout = nout;
  p.nin = nin;
  p.degree = degree;
  const int n = spec.order_per_output;
  MatrixXd A = MatrixXd::Zero(n, n);
  for (int i = 0; i < n; ++i) {
    const double alpha = !spec.poles.empty() ? spec.poles[i] : (n == 1 ? 0.5 : 0.1 + 0.8 * i / (n - 1));
    A(i, i) = alpha;
    if (i + 1 < n) A(i, i + 1) = 2 * alpha;  // eq. 28
  }
  int off = 0;
  for (int b = 0; b < nin; ++b) {
    p.A.push_back(A);
    p.offset.push_back(off);
    off += p.rows() * p.d(b);
  }
  p.num_params = off;
  // Orthonormalise [φ; 1] over the design grid (real Gram matrix; R upper triangular keeps the
  // first n functions in span φ, so the σ-lift of eq. 26 is unchanged).
  for (int b = 0; b < nin; ++b) {
    const int e = p.e(b);
    MatrixXd gram = MatrixXd::Zero(e, e);
    for (Eigen::Index k = 0; k < omega.size(); ++k) {
      const VectorXcd v = p.beta_raw(b, std::exp(cd(0, omega(k) * ts)));
      gram += (v.conjugate() * v.transpose()).real();
    }
    gram /= static_cast<double>(std::max<Eigen::Index>(1, omega.size()));
    gram += 1e-14 * gram.trace() * MatrixXd::Identity(e, e);
    const Eigen::LLT<MatrixXd> llt(gram);
    if (llt.info() != Eigen::Success) throw_invalid("controller.poles", "the basis is degenerate on the design grid");
    p.R.push_back(llt.matrixU());
    p.Rinv.push_back(p.R.back().inverse());
  }
  return p;
}

VectorXcd Parametrization::beta_raw(int b, cd z) const {
  const int n = chain(b);
  VectorXcd v(n + 1);
  // (zI − A) upper bidiagonal: back substitution.
  for (int i = n - 1; i >= 0; --i) {
    cd rhs = 1.0;
    if (i + 1 < n) rhs -= -A[b](i, i + 1) * v(i + 1);
    v(i) = rhs / (z - A[b](i, i));
  }
  v(n) = 1.0;
  return v;
}

VectorXcd Parametrization::basis(int b, cd z) const { return Rinv[b].transpose().cast<cd>() * beta_raw(b, z); }

MatrixXd Parametrization::lift(int b, double sigma) const {
  const int n = chain(b), e = n + 1;
  MatrixXd L = MatrixXd::Zero(d(b), e);
  L.topLeftCorner(e, e).setIdentity();
  double s = 1;
  for (int i = 1; i <= degree; ++i) {
    s *= sigma;
    L.block(e + (i - 1) * n, 0, n, n) = s * MatrixXd::Identity(n, n);
  }
  return L;
}

MatrixXcd Parametrization::factors(const VectorXd& x, cd z, double sigma) const {
  std::vector<VectorXcd> a;
  for (int b = 0; b < nin; ++b) a.push_back(coordinates(b, z, sigma));
  return factors(x, a);
}

void Parametrization::equalities(bool integral, MatrixXd& A_eq, VectorXd& b_eq) const {
  std::vector<VectorXd> rows_a;
  std::vector<double> rows_b;
  if (unit_static_gain && nout != nin)
    throw_invalid("feedforward.static_gain_identity", "needs as many plant inputs as outputs, got " + std::to_string(nout) + " and " + std::to_string(nin));
  for (int b = 0; b < nin; ++b) {
    const int n = chain(b), e = n + 1;
    // Column b at z = 1 and σ^power: Θ_b v (the coordinates of that power of the σ-lift).
    const VectorXd beta1 = basis(b, cd(1, 0)).real();
    for (int power = 0; power <= degree && (integral || unit_static_gain); ++power) {
      VectorXd v = VectorXd::Zero(d(b));
      if (power == 0) v.head(e) = beta1;
      else v.segment(e + (power - 1) * n, n) = beta1.head(n);
      if (integral) {
        for (int i = 0; i < nin; ++i) {
          VectorXd row = VectorXd::Zero(num_params);
          for (int c = 0; c < d(b); ++c) row(index(b, nout + i, c)) = v(c);
          rows_a.push_back(row);
          rows_b.push_back(0);
        }
      }
      if (unit_static_gain) {
        for (int i = 0; i < nout; ++i) {
          VectorXd row = VectorXd::Zero(num_params);
          for (int c = 0; c < d(b); ++c) {
            row(index(b, i, c)) = v(c);
            row(index(b, nout + i, c)) = -v(c);
          }
          rows_a.push_back(row);
          rows_b.push_back(0);
        }
      }
    }
    // D2 = I: the constant coefficient of Y's column b is e_b; M_0 = Θ_0 R^{-T}, column n of R^{-T}
    // is Rinv(n, n) e_n.
    for (int i = 0; i < nin; ++i) {
      VectorXd row = VectorXd::Zero(num_params);
      row(index(b, nout + i, n)) = Rinv[b](n, n);
      rows_a.push_back(row);
      rows_b.push_back(i == b ? 1.0 : 0.0);
    }
  }
  A_eq.resize(static_cast<Eigen::Index>(rows_a.size()), num_params);
  b_eq.resize(static_cast<Eigen::Index>(rows_b.size()));
  for (size_t r = 0; r < rows_a.size(); ++r) {
    A_eq.row(static_cast<Eigen::Index>(r)) = rows_a[r].transpose();
    b_eq(static_cast<Eigen::Index>(r)) = rows_b[r];
  }
}

VectorXd Parametrization::identity_denominator() const {
  VectorXd x = VectorXd::Zero(num_params);
  for (int b = 0; b < nin; ++b) {
    const int n = chain(b);
    // Raw coefficients t = e_n (the constant) → Θ row = (R t)^T = R(:, n)^T.
    for (int c = 0; c <= n; ++c) x(index(b, nout + b, c)) = R[b](c, n);
  }
  return x;
}

LpvFactors Parametrization::to_factors(const VectorXd& x, double ts, const SchedulingMap& map) const {
  LpvFactors f;
  f.sample_time = ts;
  f.scheduling = map;
  int ntot = 0;
  for (int b = 0; b < nin; ++b) ntot += chain(b);
  f.A = MatrixXd::Zero(ntot, ntot);
  f.B = MatrixXd::Zero(ntot, nin);
  f.CX.assign(degree + 1, MatrixXd::Zero(nout, ntot));
  f.CY.assign(degree + 1, MatrixXd::Zero(nin, ntot));
  f.D1 = MatrixXd::Zero(nout, nin);
  f.D2 = MatrixXd::Zero(nin, nin);
  int s = 0;
  for (int b = 0; b < nin; ++b) {
    const int n = chain(b), e = n + 1;
    f.A.block(s, s, n, n) = A[b];
    f.B.block(s, b, n, 1).setOnes();
    const Eigen::Map<const MatrixXd> theta(x.data() + offset[b], rows(), d(b));
    const MatrixXd RinvT = Rinv[b].transpose();
    const MatrixXd M0 = theta.leftCols(e) * RinvT;  // raw coefficients of [φ; 1]
    f.CX[0].block(0, s, nout, n) = M0.topLeftCorner(nout, n);
    f.CY[0].block(0, s, nin, n) = M0.bottomLeftCorner(nin, n);
    f.D1.col(b) = M0.topRightCorner(nout, 1);
    f.D2.col(b) = M0.bottomRightCorner(nin, 1);
    for (int i = 1; i <= degree; ++i) {
      const MatrixXd Mi = theta.middleCols(e + (i - 1) * n, n) * RinvT.topRows(n);
      f.CX[i].block(0, s, nout, n) = Mi.topLeftCorner(nout, n);
      f.CY[i].block(0, s, nin, n) = Mi.bottomLeftCorner(nin, n);
    }
    s += n;
  }
  return f;
}

sdp::FrequencyLmiProblem Parametrization::skeleton(const std::vector<cd>& z, const std::vector<double>& sigma) const {
  sdp::FrequencyLmiProblem prob;
  prob.nu = nout;
  prob.ny = nin;
  for (int b = 0; b < nin; ++b) prob.column_params.push_back(d(b));
  for (double sg : sigma) {
    sdp::FrequencyLmiProblem::Point pt;
    for (int b = 0; b < nin; ++b) {
      MatrixXcd B(static_cast<Eigen::Index>(z.size()), e(b));
      for (size_t k = 0; k < z.size(); ++k) B.row(static_cast<Eigen::Index>(k)) = basis(b, z[k]).transpose();
      pt.basis.push_back(B);
      pt.lift.push_back(lift(b, sg));
    }
    prob.points.push_back(std::move(pt));
  }
  return prob;
}

}  // namespace fdtune::synthesis::detail
