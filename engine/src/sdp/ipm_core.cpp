// The interior-point core's entry point, its status names and the solver storage. The iteration
// is InteriorPoint (interior_point.h). See docs/SOLVER.md.
#include "ipm_core.h"

#include "interior_point.h"

#include <complex>
#include <memory>
#include <string>

namespace fdtune::sdp {

std::string to_string(Status status) {
  switch (status) {
    case Status::Optimal: return "optimal";
    case Status::Infeasible: return "infeasible";
    case Status::Unbounded: return "unbounded";
    case Status::IterationLimit: return "iteration_limit";
    case Status::TimeLimit: return "time_limit";
    case Status::Cancelled: return "cancelled";
    case Status::NumericalTrouble: return "numerical_trouble";
  }
  return "unknown";
}

Workspace::Workspace() : impl_(std::make_unique<Impl>()) {}
Workspace::~Workspace() = default;

namespace detail {

template <typename Scalar>
Result run_ipm(const CoreProblem<Scalar>& prob, const Options& opt, const WarmStart* warm, Workspace<Scalar>& ws) {
  validate(opt);
  InteriorPoint<Scalar> solver(prob, opt, warm, ws);
  return solver.run();
}

template Result run_ipm<double>(const CoreProblem<double>&, const Options&, const WarmStart*, Workspace<double>&);
template Result run_ipm<std::complex<double>>(const CoreProblem<std::complex<double>>&, const Options&,
                                               const WarmStart*, Workspace<std::complex<double>>&);

}  // namespace detail
}  // namespace fdtune::sdp
