#include "fdtune/engine/identification/elastic_joint.h"

#include "fdtune/engine/discretize.h"
#include "levenberg_marquardt.h"

#include <cmath>

namespace fdtune::identification {
namespace {

std::string str(Eigen::Index i) { return std::to_string(i); }

void check_matrix(const MatrixXd& m, Eigen::Index n, const std::string& field) {
  if (m.rows() != n || m.cols() != n)
    throw_invalid(field, "must be " + str(n) + "×" + str(n) + ", got " + str(m.rows()) + "×" + str(m.cols()));
  if (!m.allFinite()) throw_invalid(field, "has a non-finite entry");
}

void check_positive(const VectorXd& v, Eigen::Index n, const std::string& field) {
  if (v.size() != n) throw_invalid(field, "must have " + str(n) + " entries, got " + str(v.size()));
  for (Eigen::Index i = 0; i < n; ++i)
    if (!(std::isfinite(v[i]) && v[i] > 0.0))
      throw_invalid(field + "[" + str(i) + "]", "must be finite and > 0, got " + format_number(v[i]));
}

// x = [log K; log F_v; log F_vm].
VectorXd to_log(const FlexibleParameters& p) {
  const Eigen::Index n = p.stiffness.size();
  VectorXd x(3 * n);
  x << p.stiffness.array().log().matrix(), p.joint_friction.array().log().matrix(), p.motor_friction.array().log().matrix();
  return x;
}

FlexibleParameters from_log(const VectorXd& x) {
  const Eigen::Index n = x.size() / 3;
  return {x.head(n).array().exp().matrix(), x.segment(n, n).array().exp().matrix(), x.tail(n).array().exp().matrix()};
}

// One term of eq. 16: entry (i, j) at frequency k of data set d, with weight sqrt(W).
struct Term {
  std::size_t data = 0;
  Eigen::Index frequency = 0, row = 0, col = 0;
  double log_measured = 0.0;
  double sqrt_weight = 0.0;
};

std::vector<Term> terms(const std::vector<GrayBoxData>& data, const GrayBoxFitOptions& o) {
  std::vector<Term> out;
  for (std::size_t d = 0; d < data.size(); ++d) {
    const GrayBoxData& g = data[d];
    const Eigen::Index n = g.model.joints();
    const bool weighted = !g.variance.empty() && o.weighting != GrayBoxWeighting::Uniform;
    for (Eigen::Index k = 0; k < g.frequencies.size(); ++k)
      for (Eigen::Index i = 0; i < n; ++i)
        for (Eigen::Index j = 0; j < n; ++j) {
          if (!o.off_diagonal && i != j) continue;
          const double magnitude = std::abs(g.response[static_cast<std::size_t>(k)](i, j));
          if (!(magnitude > 0.0)) continue;
          double w = 1.0;
          if (weighted) {
            const double var = g.variance[static_cast<std::size_t>(k)](i, j);
            if (!(var > 0.0)) continue;
            w = o.weighting == GrayBoxWeighting::InverseStandardDeviation ? 1.0 / std::sqrt(var) : magnitude * magnitude / var;
          }
          out.push_back({d, k, i, j, std::log(magnitude), std::sqrt(w)});
        }
  }
  return out;
}

void validate_data(const std::vector<GrayBoxData>& data) {
  if (data.empty()) throw_invalid("data", "no FRF to fit");
  const Eigen::Index n = data.front().model.joints();
  for (std::size_t d = 0; d < data.size(); ++d) {
    const std::string field = "data[" + std::to_string(d) + "]";
    const GrayBoxData& g = data[d];
    try {
      g.model.validate();
    } catch (const std::invalid_argument& e) {
      throw_invalid(field + ".model", e.what());
    }
    if (g.model.joints() != n) throw_invalid(field + ".model", "has " + str(g.model.joints()) + " joints, data[0] has " + str(n));
    validate_frequency_grid(g.frequencies, g.model.sample_time, field + ".frequencies");
    if (g.response.size() != static_cast<std::size_t>(g.frequencies.size()))
      throw_invalid(field + ".response", "must have one matrix per frequency (" + str(g.frequencies.size()) + "), got " +
                                             std::to_string(g.response.size()));
    if (!g.variance.empty() && g.variance.size() != g.response.size())
      throw_invalid(field + ".variance", "must be empty or have one matrix per frequency");
    for (std::size_t k = 0; k < g.response.size(); ++k) {
      if (g.response[k].rows() != n || g.response[k].cols() != n || !g.response[k].allFinite())
        throw_invalid(field + ".response[" + std::to_string(k) + "]", "must be a finite " + str(n) + "×" + str(n) + " matrix");
      if (!g.variance.empty() && (g.variance[k].rows() != n || g.variance[k].cols() != n || !g.variance[k].allFinite() ||
                                  (g.variance[k].array() < 0.0).any()))
        throw_invalid(field + ".variance[" + std::to_string(k) + "]", "must be a finite, non-negative " + str(n) + "×" + str(n) + " matrix");
    }
  }
}

}  // namespace

void ElasticJointLinearModel::validate() const {
  const Eigen::Index n = joints();
  if (n < 1) throw_invalid("motor_inertia", "must have at least one joint");
  check_positive(motor_inertia, n, "motor_inertia");
  check_matrix(link_inertia, n, "link_inertia");
  check_matrix(gravity_stiffness, n, "gravity_stiffness");
  check_matrix(command_gain, n, "command_gain");
  check_matrix(inner_stiffness, n, "inner_stiffness");
  if (!(std::isfinite(sample_time) && sample_time > 0.0))
    throw_invalid("sample_time", "must be finite and > 0 s, got " + format_number(sample_time));
  const Eigen::LLT<MatrixXd> llt(0.5 * (link_inertia + link_inertia.transpose()));
  if (llt.info() != Eigen::Success || (link_inertia - link_inertia.transpose()).norm() > 1e-9 * link_inertia.norm())
    throw_invalid("link_inertia", "must be symmetric positive definite");
}

void FlexibleParameters::validate(Eigen::Index joints, const std::string& field) const {
  check_positive(stiffness, joints, field + ".stiffness");
  check_positive(joint_friction, joints, field + ".joint_friction");
  check_positive(motor_friction, joints, field + ".motor_friction");
}

StateSpace elastic_joint_system(const ElasticJointLinearModel& m, const FlexibleParameters& p) {
  m.validate();
  const Eigen::Index n = m.joints();
  p.validate(n);
  const MatrixXd mli = m.link_inertia.inverse();
  const MatrixXd k = p.stiffness.asDiagonal();
  const MatrixXd ji = m.motor_inertia.cwiseInverse().asDiagonal();
  MatrixXd a = MatrixXd::Zero(4 * n, 4 * n);
  a.block(0, 2 * n, 2 * n, 2 * n).setIdentity();
  a.block(2 * n, 0, n, n) = -mli * (m.gravity_stiffness + k);
  a.block(2 * n, n, n, n) = mli * k;
  a.block(2 * n, 2 * n, n, n) = -mli * p.joint_friction.asDiagonal();
  a.block(3 * n, 0, n, n) = ji * k;
  a.block(3 * n, n, n, n) = -ji * k;
  a.block(3 * n, 3 * n, n, n) = -ji * p.motor_friction.asDiagonal();
  MatrixXd b_tau = MatrixXd::Zero(4 * n, n);
  b_tau.bottomRows(n) = ji;
  MatrixXd c = MatrixXd::Zero(n, 4 * n);
  c.block(0, n, n, n).setIdentity();
  const MatrixXd inner = m.inner_stiffness * c;  // δτ = K_θ δθ + M̂ δu
  const MatrixXd d = MatrixXd::Zero(n, n);
  if (m.inner_loop == InnerLoopSampling::Continuous)
    return discretize(StateSpace(a + b_tau * inner, b_tau * m.command_gain, c, d), m.sample_time);
  const StateSpace open = discretize(StateSpace(a, b_tau, c, d), m.sample_time);
  return StateSpace(open.A + open.B * inner, open.B * m.command_gain, c, d, m.sample_time);
}

std::vector<MatrixXcd> elastic_joint_response(const ElasticJointLinearModel& model, const FlexibleParameters& parameters,
                                              const VectorXd& frequencies) {
  return frequency_response(elastic_joint_system(model, parameters), frequencies).data;
}

GrayBoxFitResult fit_flexible_parameters(const std::vector<GrayBoxData>& data, const FlexibleParameters& initial,
                                         const GrayBoxFitOptions& o) {
  validate_data(data);
  initial.validate(data.front().model.joints(), "initial");
  if (o.max_iterations < 1) throw_invalid("max_iterations", "must be ≥ 1, got " + std::to_string(o.max_iterations));
  if (!(o.step_tolerance > 0.0)) throw_invalid("step_tolerance", "must be > 0, got " + format_number(o.step_tolerance));
  const std::vector<Term> t = terms(data, o);
  if (t.size() < 3 * static_cast<std::size_t>(data.front().model.joints()))
    throw_invalid("data", "fewer usable magnitudes (" + std::to_string(t.size()) + ") than parameters");
  const detail::Residual residual = [&](const VectorXd& x) {
    const FlexibleParameters p = from_log(x);
    std::vector<std::vector<MatrixXcd>> g(data.size());
    for (std::size_t d = 0; d < data.size(); ++d) g[d] = elastic_joint_response(data[d].model, p, data[d].frequencies);
    VectorXd r(static_cast<Eigen::Index>(t.size()));
    for (std::size_t i = 0; i < t.size(); ++i) {
      const Term& e = t[i];
      r[static_cast<Eigen::Index>(i)] =
          e.sqrt_weight * (std::log(std::abs(g[e.data][static_cast<std::size_t>(e.frequency)](e.row, e.col))) - e.log_measured);
    }
    return r;
  };
  detail::LeastSquaresOptions lo;
  lo.max_iterations = o.max_iterations;
  lo.step_tolerance = o.step_tolerance;
  const detail::LeastSquaresResult lm = detail::levenberg_marquardt(residual, to_log(initial), lo);
  GrayBoxFitResult out;
  out.parameters = from_log(lm.x);
  out.status = lm.converged ? GrayBoxFitStatus::Converged : lm.stalled ? GrayBoxFitStatus::Stalled : GrayBoxFitStatus::MaxIterations;
  out.initial_cost = 2.0 * lm.initial_cost;  // V_cost = Σ W r², LM minimises ½ of it
  out.cost = 2.0 * lm.cost;
  out.iterations = lm.iterations;
  out.residuals = t.size();
  return out;
}

std::string to_string(GrayBoxFitStatus status) {
  switch (status) {
    case GrayBoxFitStatus::Converged: return "converged";
    case GrayBoxFitStatus::MaxIterations: return "max_iterations";
    case GrayBoxFitStatus::Stalled: return "stalled";
  }
  return "unknown";
}

}  // namespace fdtune::identification
