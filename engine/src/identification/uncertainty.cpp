#include "fdtune/engine/identification/uncertainty.h"

#include "levenberg_marquardt.h"

#include <algorithm>
#include <cmath>

namespace fdtune::identification {
namespace {

// Parameters: per second-order section (numerator and denominator each) the natural frequency
// and the damping ratio, per first-order section the root a of (s + a); then log g. Frequencies
// and damping ratios are bounded through a logistic map on their logarithms, so every root stays
// strictly in the left half plane: ω, a ∈ [ω_min/10, 10·ω_max], ζ ∈ [0.02, 20].
// Layout: [num sections..., den sections..., g].
struct Layout {
  int pairs = 0;     // second-order sections per polynomial
  bool single = false;
  double log_w_lo = 0.0, log_w_hi = 0.0;
  Eigen::Index per_polynomial() const { return 2 * pairs + (single ? 1 : 0); }
  Eigen::Index size() const { return 2 * per_polynomial() + 1; }
};

constexpr double kLogZetaLo = -3.912023005428146;  // log 0.02
constexpr double kLogZetaHi = 2.995732273553991;   // log 20

double bounded(double x, double lo, double hi) { return std::exp(lo + (hi - lo) / (1.0 + std::exp(-x))); }
// Inverse of bounded() for a value strictly inside (exp lo, exp hi).
double unbounded(double value, double lo, double hi) {
  const double t = (std::log(value) - lo) / (hi - lo);
  return std::log(t / (1.0 - t));
}

// Polynomial (descending powers) of one side from its parameters starting at `offset`.
VectorXd polynomial(const VectorXd& x, Eigen::Index offset, const Layout& l) {
  VectorXd p = VectorXd::Ones(1);
  for (int s = 0; s < l.pairs; ++s) {
    const double w = bounded(x[offset + 2 * s], l.log_w_lo, l.log_w_hi);
    const double z = bounded(x[offset + 2 * s + 1], kLogZetaLo, kLogZetaHi);
    p = poly_multiply(p, (VectorXd(3) << 1.0, 2.0 * z * w, w * w).finished());
  }
  if (l.single) p = poly_multiply(p, (VectorXd(2) << 1.0, bounded(x[offset + 2 * l.pairs], l.log_w_lo, l.log_w_hi)).finished());
  return p;
}

VectorXd log_magnitude(const VectorXd& x, const Layout& l, const VectorXd& w) {
  const VectorXd num = polynomial(x, 0, l), den = polynomial(x, l.per_polynomial(), l);
  const double g = std::exp(x[l.size() - 1]);
  VectorXd out(w.size());
  for (Eigen::Index k = 0; k < w.size(); ++k) {
    const cd s(0.0, w[k]);
    out[k] = std::log(g * std::abs(poly_evaluate(num, s)) / std::abs(poly_evaluate(den, s)));
  }
  return out;
}

VectorXcd roots(const VectorXd& p) {
  const Eigen::Index n = p.size() - 1;
  if (n < 1) return {};
  MatrixXd companion = MatrixXd::Zero(n, n);
  for (Eigen::Index j = 0; j < n; ++j) companion(0, j) = -p[j + 1] / p[0];
  for (Eigen::Index i = 1; i < n; ++i) companion(i, i - 1) = 1.0;
  return Eigen::EigenSolver<MatrixXd>(companion).eigenvalues();
}

}  // namespace

VectorXd AdditiveUncertainty::entry(Eigen::Index row, Eigen::Index col) const {
  VectorXd v(static_cast<Eigen::Index>(bound.size()));
  for (std::size_t k = 0; k < bound.size(); ++k) {
    if (row < 0 || col < 0 || row >= bound[k].rows() || col >= bound[k].cols())
      throw_invalid("entry", "(" + std::to_string(row) + ", " + std::to_string(col) + ") is outside the " +
                                 std::to_string(bound[k].rows()) + "×" + std::to_string(bound[k].cols()) + " bound");
    v[static_cast<Eigen::Index>(k)] = bound[k](row, col);
  }
  return v;
}

namespace {

AdditiveUncertainty bound_over(const FrequencyResponseSet& set, const std::vector<MatrixXcd>& g0, const std::string& label,
                               const std::vector<std::size_t>& points) {
  AdditiveUncertainty out;
  out.frequencies = set.frequencies_rad_s();
  out.nominal = label;
  out.bound.assign(g0.size(), MatrixXd::Zero(set.ny(), set.nu()));
  for (std::size_t i : points) {
    out.others.push_back(set.operating_points[i].point.name);
    const std::vector<MatrixXcd>& gi = set.operating_points[i].response;
    for (std::size_t k = 0; k < g0.size(); ++k) out.bound[k] = out.bound[k].cwiseMax((g0[k] - gi[k]).cwiseAbs());
  }
  return out;
}

}  // namespace

AdditiveUncertainty additive_uncertainty(const FrequencyResponseSet& set, const std::string& nominal,
                                         const std::vector<std::string>& others) {
  set.validate();
  if (set.operating_points.size() < 2) throw_invalid("set.operating_points", "needs the nominal point and at least one other");
  const std::size_t i0 = set.find(nominal);
  std::vector<std::size_t> idx;
  if (others.empty()) {
    for (std::size_t i = 0; i < set.operating_points.size(); ++i)
      if (i != i0) idx.push_back(i);
  } else {
    for (const std::string& name : others) {
      const std::size_t i = set.find(name);
      if (i == i0) throw_invalid("others", "contains the nominal point \"" + nominal + "\"");
      idx.push_back(i);
    }
  }
  return bound_over(set, set.operating_points[i0].response, nominal, idx);
}

AdditiveUncertainty additive_uncertainty(const FrequencyResponseSet& set, const std::vector<MatrixXcd>& nominal,
                                         const std::string& label, const std::vector<std::string>& points) {
  set.validate();
  if (set.operating_points.empty()) throw_invalid("set.operating_points", "is empty");
  if (nominal.size() != static_cast<std::size_t>(set.nf()))
    throw_invalid("nominal", "must have one matrix per frequency (" + std::to_string(set.nf()) + "), got " + std::to_string(nominal.size()));
  for (std::size_t k = 0; k < nominal.size(); ++k)
    if (nominal[k].rows() != set.ny() || nominal[k].cols() != set.nu() || !nominal[k].allFinite())
      throw_invalid("nominal[" + std::to_string(k) + "]", "must be a finite " + std::to_string(set.ny()) + "×" + std::to_string(set.nu()) + " matrix");
  std::vector<std::size_t> idx;
  if (points.empty()) {
    for (std::size_t i = 0; i < set.operating_points.size(); ++i) idx.push_back(i);
  } else {
    for (const std::string& name : points) idx.push_back(set.find(name));
  }
  return bound_over(set, nominal, label, idx);
}

UncertaintyWeight fit_uncertainty_weight(const VectorXd& w, const VectorXd& bound, const UncertaintyWeightOptions& o) {
  validate_frequency_grid(w, 0.0, "frequencies");
  if (bound.size() != w.size())
    throw_invalid("bound", "must have one value per frequency (" + std::to_string(w.size()) + "), got " + std::to_string(bound.size()));
  if (o.order < 1) throw_invalid("order", "must be ≥ 1, got " + std::to_string(o.order));
  if (!(o.underbound_penalty > 0.0)) throw_invalid("underbound_penalty", "must be > 0, got " + format_number(o.underbound_penalty));
  if (o.max_iterations < 1) throw_invalid("max_iterations", "must be ≥ 1, got " + std::to_string(o.max_iterations));
  std::vector<Eigen::Index> used;
  for (Eigen::Index k = 0; k < bound.size(); ++k) {
    if (!(std::isfinite(bound[k]) && bound[k] >= 0.0))
      throw_invalid("bound[" + std::to_string(k) + "]", "must be finite and ≥ 0, got " + format_number(bound[k]));
    if (bound[k] > 0.0) used.push_back(k);
  }
  if (used.empty()) throw_invalid("bound", "is zero everywhere");
  const Eigen::Index nu = static_cast<Eigen::Index>(used.size());
  VectorXd wu(nu), log_bound(nu);
  for (Eigen::Index i = 0; i < nu; ++i) {
    wu[i] = w[used[static_cast<std::size_t>(i)]];
    log_bound[i] = std::log(bound[used[static_cast<std::size_t>(i)]]);
  }

  Layout l{o.order / 2, o.order % 2 == 1, std::log(wu[0] / 10.0), std::log(wu[nu - 1] * 10.0)};
  // Starts: (0) poles and zeros nearly cancelling, spread log-uniformly over the band (W about
  // flat); (1) the poles in the band's lower and the zeros in its upper part (W falling);
  // (2) the reverse (W rising). Each at the bound's mean level; the best fit is kept.
  const double lo = std::log(wu[0]), hi = std::log(wu[nu - 1]);
  const Eigen::Index roots_per_side = l.per_polynomial();
  const auto start = [&](int kind) {
    VectorXd x(l.size());
    for (Eigen::Index side = 0; side < 2; ++side) {  // 0: numerator (zeros), 1: denominator (poles)
      const Eigen::Index offset = side * l.per_polynomial();
      const bool low = kind == 1 ? side == 1 : side == 0;
      const auto place = [&](double t) {
        const double u = kind == 0 ? t + (side == 0 ? -0.02 : 0.02) : (low ? 0.5 * t : 0.5 + 0.5 * t);
        return unbounded(std::exp(lo + u * (hi - lo)), l.log_w_lo, l.log_w_hi);
      };
      for (int s = 0; s < l.pairs; ++s) {
        x[offset + 2 * s] = place((s + 1.0) / (roots_per_side + 1.0));
        x[offset + 2 * s + 1] = unbounded(0.7, kLogZetaLo, kLogZetaHi);
      }
      if (l.single) x[offset + 2 * l.pairs] = place(roots_per_side / (roots_per_side + 1.0));
    }
    x[l.size() - 1] = log_bound.mean();
    return x;
  };

  const double penalty = o.underbound_penalty;
  const detail::Residual residual = [&](const VectorXd& p) {
    VectorXd r = log_magnitude(p, l, wu) - log_bound;
    for (Eigen::Index k = 0; k < r.size(); ++k)
      if (r[k] < 0.0) r[k] *= penalty;
    return r;
  };
  detail::LeastSquaresOptions lso;
  lso.max_iterations = o.max_iterations;
  lso.step_tolerance = 1e-9;
  detail::LeastSquaresResult lm;
  int iterations = 0;
  for (int kind = 0; kind < 3; ++kind) {
    const detail::LeastSquaresResult trial = detail::levenberg_marquardt(residual, start(kind), lso);
    iterations += trial.iterations;
    if (kind == 0 || trial.cost < lm.cost) lm = trial;
  }
  VectorXd p = lm.x;
  // Raise the gain so that every sample is overbounded (with a rounding margin).
  VectorXd gap = log_magnitude(p, l, wu) - log_bound;
  p[l.size() - 1] -= gap.minCoeff() - 1e-9;
  gap = log_magnitude(p, l, wu) - log_bound;

  UncertaintyWeight out;
  const VectorXd num = polynomial(p, 0, l), den = polynomial(p, l.per_polynomial(), l);
  out.weight = TransferFunction(std::exp(p[l.size() - 1]) * num, den, 0.0);
  out.zeros = roots(num);
  out.poles = roots(den);
  out.min_ratio = std::exp(gap.minCoeff());
  out.max_ratio = std::exp(gap.maxCoeff());
  out.log_rms = std::sqrt(gap.squaredNorm() / static_cast<double>(nu));
  out.iterations = iterations;
  return out;
}

}  // namespace fdtune::identification
