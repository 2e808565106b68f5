#include "fdtune/engine/discretize.h"

#include <Eigen/LU>

#include <cmath>
#include <numbers>

namespace fdtune {
namespace {

/// Diagonal similarity D^{-1} A D with power-of-two entries (so exact) that roughly equalises row
/// and column norms (Parlett–Reinsch, as LAPACK dgebal without permutations). Returns D's diagonal.
VectorXd balance(MatrixXd& a) {
  const Eigen::Index n = a.rows();
  VectorXd d = VectorXd::Ones(n);
  constexpr double radix = 2.0, radix2 = radix * radix;
  for (bool converged = false; !converged;) {
    converged = true;
    for (Eigen::Index i = 0; i < n; ++i) {
      double c = a.col(i).cwiseAbs().sum() - std::abs(a(i, i));
      double r = a.row(i).cwiseAbs().sum() - std::abs(a(i, i));
      if (c == 0.0 || r == 0.0) continue;
      const double s = c + r;
      double f = 1.0;
      while (c < r / radix) {
        f *= radix;
        c *= radix2;
      }
      while (c >= r * radix) {
        f /= radix;
        c /= radix2;
      }
      if ((c + r) / f < 0.95 * s) {
        converged = false;
        d[i] *= f;
        a.row(i) /= f;
        a.col(i) *= f;
      }
    }
  }
  return d;
}

/// exp(M) - I by scaling and squaring in the form (I + X)² = I + (2X + X²), with a Taylor series
/// for the scaled matrix (‖M/2^s‖₁ ≤ 1/4). Keeping X instead of I + X through the squarings keeps
/// the small deviation from I accurate: with ts ≪ 1/‖A‖ an integrator's eigenvalue stays at 1 to
/// ~eps·‖A ts‖, whereas squaring I + X (as Eigen's MatrixBase::exp does) loses ~eps per step.
MatrixXd expm1(const MatrixXd& m) {
  const double norm = m.cwiseAbs().colwise().sum().maxCoeff();
  const int squarings = norm > 0.25 ? static_cast<int>(std::ceil(std::log2(norm / 0.25))) : 0;
  const MatrixXd scaled = m / std::ldexp(1.0, squarings);
  MatrixXd term = scaled;
  MatrixXd x = scaled;
  for (int k = 2; k <= 40; ++k) {
    term = (term * scaled / static_cast<double>(k)).eval();
    x += term;
    if (term.cwiseAbs().sum() <= 1e-18 * x.cwiseAbs().sum()) break;
  }
  for (int i = 0; i < squarings; ++i) x = (2.0 * x + x * x).eval();
  return x;
}

StateSpace zero_order_hold(const StateSpace& sys, double ts) {
  const Eigen::Index n = sys.states(), m = sys.inputs();
  // exp([[A, B], [0, 0]]·ts) = [[Ad, Bd], [0, I]] with Ad = e^{A ts}, Bd = ∫_0^ts e^{A τ} dτ B.
  // Stiff models (joint stiffness ~1e4 next to O(1) entries) are balanced first: with
  // Â = D^{-1} A D the exponential of the augmented matrix is diag(D^{-1}, I)·exp(·)·diag(D, I),
  // and the smaller norm means fewer squarings.
  MatrixXd ab = sys.A;
  const VectorXd d = balance(ab);
  MatrixXd aug = MatrixXd::Zero(n + m, n + m);
  aug.topLeftCorner(n, n) = ab * ts;
  aug.topRightCorner(n, m) = d.cwiseInverse().asDiagonal() * sys.B * ts;
  const MatrixXd x = expm1(aug);
  MatrixXd ad = d.asDiagonal() * x.topLeftCorner(n, n) * d.cwiseInverse().asDiagonal();
  ad.diagonal().array() += 1.0;
  MatrixXd bd = d.asDiagonal() * x.topRightCorner(n, m);
  return StateSpace(std::move(ad), std::move(bd), sys.C, sys.D, ts);
}

StateSpace tustin(const StateSpace& sys, double ts, double c) {
  const Eigen::Index n = sys.states();
  // s = c (z-1)/(z+1). With M = (cI - A)^{-1} (Octave/SLICOT AB04MD realisation):
  // Ad = M (cI + A), Bd = √(2c) M B, Cd = √(2c) C M, Dd = D + C M B.
  MatrixXd shifted = -sys.A;
  shifted.diagonal().array() += c;
  const Eigen::PartialPivLU<MatrixXd> lu(shifted);
  const double rc = n == 0 ? 1.0 : lu.rcond();
  if (!(rc > 1e-13))
    throw_invalid("sys.A", "has an eigenvalue at the Tustin singular point s = " + format_number(c) +
                               " (cI - A is singular, reciprocal condition " + format_number(rc) + ")");
  MatrixXd plus = sys.A;
  plus.diagonal().array() += c;
  const MatrixXd mb = lu.solve(sys.B);
  const MatrixXd ct = sys.C.transpose();
  const MatrixXd cm_t = lu.transpose().solve(ct);  // (C M)^T = (cI - A)^{-T} C^T
  const double root = std::sqrt(2.0 * c);
  MatrixXd ad = lu.solve(plus);
  MatrixXd bd = root * mb;
  MatrixXd cd_ = root * cm_t.transpose();
  MatrixXd dd = sys.D + sys.C * mb;
  return StateSpace(std::move(ad), std::move(bd), std::move(cd_), std::move(dd), ts);
}

}  // namespace

StateSpace discretize(const StateSpace& sys, double ts, const DiscretizationOptions& options) {
  sys.validate("sys");
  if (sys.sample_time != 0.0)
    throw_invalid("sys.sample_time", "must be 0 (continuous) to discretize, got " + format_number(sys.sample_time));
  if (!std::isfinite(ts) || ts <= 0.0) throw_invalid("ts", "must be finite and > 0, got " + format_number(ts));
  const double w0 = options.prewarp_rad_s;
  if (!std::isfinite(w0) || w0 < 0.0)
    throw_invalid("options.prewarp_rad_s", "must be finite and ≥ 0 (0 = no prewarping), got " + format_number(w0));

  switch (options.method) {
    case DiscretizationMethod::ZeroOrderHold:
      if (w0 != 0.0)
        throw_invalid("options.prewarp_rad_s", "applies to Tustin only, got " + format_number(w0) + " with zero-order hold");
      return zero_order_hold(sys, ts);
    case DiscretizationMethod::Tustin: {
      const double nyquist = std::numbers::pi / ts;
      if (w0 != 0.0 && !(w0 < nyquist))
        throw_invalid("options.prewarp_rad_s", "must be < π/ts = " + format_number(nyquist) + " rad/s for ts " +
                                           format_number(ts) + " s, got " + format_number(w0));
      const double c = w0 == 0.0 ? 2.0 / ts : w0 / std::tan(0.5 * w0 * ts);
      return tustin(sys, ts, c);
    }
  }
  throw_invalid("options.method", "unknown discretization method " + std::to_string(static_cast<int>(options.method)));
}

}  // namespace fdtune
