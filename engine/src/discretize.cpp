#include "fdtune/engine/discretize.h"

#include <Eigen/LU>
#include <unsupported/Eigen/MatrixFunctions>

#include <cmath>
#include <numbers>

namespace fdtune {
namespace {

StateSpace zero_order_hold(const StateSpace& sys, double ts) {
  const Eigen::Index n = sys.states(), m = sys.inputs();
  // exp([[A, B], [0, 0]]·ts) = [[Ad, Bd], [0, I]] with Ad = e^{A ts}, Bd = ∫_0^ts e^{A τ} dτ B.
  MatrixXd aug = MatrixXd::Zero(n + m, n + m);
  aug.topLeftCorner(n, n) = sys.A * ts;
  aug.topRightCorner(n, m) = sys.B * ts;
  const MatrixXd e = aug.exp();
  return StateSpace(e.topLeftCorner(n, n), e.topRightCorner(n, m), sys.C, sys.D, ts);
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
