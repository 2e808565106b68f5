#include "levenberg_marquardt.h"

#include <algorithm>
#include <cmath>

namespace fdtune::identification::detail {
namespace {

MatrixXd jacobian(const Residual& residual, const VectorXd& x, Eigen::Index rows, double h) {
  MatrixXd j(rows, x.size());
  VectorXd xp = x, xm = x;
  for (Eigen::Index c = 0; c < x.size(); ++c) {
    xp[c] = x[c] + h;
    xm[c] = x[c] - h;
    j.col(c) = (residual(xp) - residual(xm)) / (2.0 * h);
    xp[c] = xm[c] = x[c];
  }
  return j;
}

}  // namespace

LeastSquaresResult levenberg_marquardt(const Residual& residual, const VectorXd& x0, const LeastSquaresOptions& o) {
  LeastSquaresResult out;
  out.x = x0;
  VectorXd r = residual(out.x);
  out.cost = out.initial_cost = 0.5 * r.squaredNorm();
  double lambda = 1e-3;
  for (out.iterations = 0; out.iterations < o.max_iterations;) {
    const MatrixXd j = jacobian(residual, out.x, r.size(), o.difference_step);
    const MatrixXd jtj = j.transpose() * j;
    const VectorXd g = j.transpose() * r;
    ++out.iterations;
    bool accepted = false;
    VectorXd step;
    for (int attempt = 0; attempt < 40 && !accepted; ++attempt) {
      MatrixXd a = jtj;
      for (Eigen::Index i = 0; i < a.rows(); ++i) a(i, i) += lambda * std::max(jtj(i, i), 1e-12);
      step = -a.ldlt().solve(g);
      const VectorXd x_new = out.x + step;
      const VectorXd r_new = residual(x_new);
      const double cost_new = 0.5 * r_new.squaredNorm();
      if (std::isfinite(cost_new) && cost_new <= out.cost) {
        out.x = x_new;
        r = r_new;
        out.cost = cost_new;
        lambda = std::max(lambda / 3.0, 1e-12);
        accepted = true;
      } else {
        lambda *= 4.0;
      }
    }
    if (!accepted) {
      out.stalled = true;
      return out;
    }
    if (step.lpNorm<Eigen::Infinity>() < o.step_tolerance) {
      out.converged = true;
      return out;
    }
  }
  return out;
}

}  // namespace fdtune::identification::detail
