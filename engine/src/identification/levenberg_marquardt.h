#pragma once
// Levenberg-Marquardt on a small dense nonlinear least-squares problem min ½‖r(x)‖², with the
// Jacobian by central differences. Shared by the gray-box fit and the uncertainty-weight fit.

#include "fdtune/engine/types.h"

#include <functional>

namespace fdtune::identification::detail {

struct LeastSquaresOptions {
  int max_iterations = 200;
  double step_tolerance = 1e-12;  ///< stop when ‖δx‖∞ < this
  double difference_step = 1e-6;  ///< central-difference step on x
};

struct LeastSquaresResult {
  VectorXd x;
  double initial_cost = 0.0;  ///< ½‖r(x0)‖²
  double cost = 0.0;          ///< ½‖r(x)‖²
  int iterations = 0;
  bool converged = false;     ///< the step fell below step_tolerance
  bool stalled = false;       ///< no damping made a step decrease the cost
};

using Residual = std::function<VectorXd(const VectorXd&)>;

LeastSquaresResult levenberg_marquardt(const Residual& residual, const VectorXd& x0, const LeastSquaresOptions& options);

}  // namespace fdtune::identification::detail
