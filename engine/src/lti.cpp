#include "fdtune/engine/lti.h"

#include "fdtune/engine/reduction.h"

#include <Eigen/Eigenvalues>

#include <cmath>
#include <limits>
#include <string>

namespace fdtune {
namespace {

std::string size_text(const MatrixXd& m) { return std::to_string(m.rows()) + "x" + std::to_string(m.cols()); }

void check_finite(const MatrixXd& m, const std::string& field) {
  for (Eigen::Index i = 0; i < m.rows(); ++i)
    for (Eigen::Index j = 0; j < m.cols(); ++j)
      if (!std::isfinite(m(i, j)))
        throw_invalid(field, "entry (" + std::to_string(i) + "," + std::to_string(j) + ") is not finite");
}

void check_sample_time(double ts, const std::string& field) {
  if (!std::isfinite(ts) || ts < 0.0)
    throw_invalid(field + ".sample_time", "must be finite and ≥ 0 (0 = continuous), got " + format_number(ts));
}

// Strips leading (highest-power) zero coefficients; keeps at least one coefficient.
VectorXd strip_leading_zeros(const VectorXd& p) {
  Eigen::Index first = 0;
  while (first + 1 < p.size() && p[first] == 0.0) ++first;
  return p.tail(p.size() - first);
}

// Controllable canonical realisation of a proper SISO num/den.
StateSpace siso_realization(const VectorXd& num_in, const VectorXd& den_in, double ts, const std::string& field) {
  const VectorXd den = strip_leading_zeros(den_in);
  const VectorXd num = strip_leading_zeros(num_in);
  const Eigen::Index n = den.size() - 1;
  if (num.size() - 1 > n)
    throw_invalid(field, "improper entry: numerator degree " + std::to_string(num.size() - 1) +
                             " exceeds denominator degree " + std::to_string(n));
  const VectorXd a = den / den[0];
  VectorXd b = VectorXd::Zero(n + 1);
  b.tail(num.size()) = num / den[0];
  const double d0 = b[0];
  MatrixXd A = MatrixXd::Zero(n, n), B = MatrixXd::Zero(n, 1), C(1, n), D(1, 1);
  for (Eigen::Index k = 0; k < n; ++k) {
    A(0, k) = -a[k + 1];
    C(0, k) = b[k + 1] - d0 * a[k + 1];
  }
  for (Eigen::Index k = 1; k < n; ++k) A(k, k - 1) = 1.0;
  if (n > 0) B(0, 0) = 1.0;
  D(0, 0) = d0;
  return StateSpace(A, B, C, D, ts);
}

// Characteristic polynomial from eigenvalues (real coefficients, monic, descending powers).
VectorXd characteristic_polynomial(const MatrixXd& a) {
  if (a.rows() == 0) return VectorXd::Ones(1);
  Eigen::EigenSolver<MatrixXd> es(a, false);
  return poly_from_roots(es.eigenvalues());
}

}  // namespace

StateSpace::StateSpace(MatrixXd a, MatrixXd b, MatrixXd c, MatrixXd d, double ts)
    : A(std::move(a)), B(std::move(b)), C(std::move(c)), D(std::move(d)), sample_time(ts) {
  validate();
}

StateSpace StateSpace::gain(const MatrixXd& d, double ts) {
  return StateSpace(MatrixXd(0, 0), MatrixXd(0, d.cols()), MatrixXd(d.rows(), 0), d, ts);
}

void StateSpace::validate(const std::string& field) const {
  check_sample_time(sample_time, field);
  if (A.rows() != A.cols()) throw_invalid(field + ".A", "must be square, got " + size_text(A));
  const Eigen::Index n = A.rows();
  if (B.rows() != n) throw_invalid(field + ".B", "has " + std::to_string(B.rows()) + " rows, A has " + std::to_string(n));
  if (C.cols() != n)
    throw_invalid(field + ".C", "has " + std::to_string(C.cols()) + " columns, A has " + std::to_string(n));
  if (D.rows() != C.rows())
    throw_invalid(field + ".D", "has " + std::to_string(D.rows()) + " rows, C has " + std::to_string(C.rows()));
  if (D.cols() != B.cols())
    throw_invalid(field + ".D", "has " + std::to_string(D.cols()) + " columns, B has " + std::to_string(B.cols()));
  check_finite(A, field + ".A");
  check_finite(B, field + ".B");
  check_finite(C, field + ".C");
  check_finite(D, field + ".D");
}

VectorXcd StateSpace::poles() const {
  if (A.rows() == 0) return VectorXcd(0);
  Eigen::EigenSolver<MatrixXd> es(A, false);
  return es.eigenvalues();
}

bool StateSpace::is_stable(double tol) const {
  const VectorXcd p = poles();
  for (Eigen::Index i = 0; i < p.size(); ++i) {
    if (is_discrete() ? std::abs(p[i]) >= 1.0 - tol : p[i].real() >= -tol) return false;
  }
  return true;
}

PoleCount count_poles(const StateSpace& sys, double tol) {
  PoleCount count;
  const VectorXcd p = sys.poles();
  for (Eigen::Index i = 0; i < p.size(); ++i) {
    if (sys.is_discrete()) {
      const double r = std::abs(p[i]);
      if (std::abs(p[i] - 1.0) <= tol) {
        ++count.integrators;
      } else if (std::abs(r - 1.0) <= tol) {
        ++count.other_boundary;
      } else if (r > 1.0) {
        ++count.unstable;
      }
    } else {
      if (std::abs(p[i]) <= tol) {
        ++count.integrators;
      } else if (std::abs(p[i].real()) <= tol) {
        ++count.other_boundary;
      } else if (p[i].real() > 0.0) {
        ++count.unstable;
      }
    }
  }
  return count;
}

cd frequency_point(double omega, double sample_time) {
  return sample_time > 0.0 ? std::polar(1.0, omega * sample_time) : cd(0.0, omega);
}

FrequencyEvaluator::FrequencyEvaluator(const StateSpace& sys) : sys_(sys) {
  sys_.validate();
  const Eigen::Index n = sys_.states();
  if (n == 0) return;
  Eigen::HessenbergDecomposition<MatrixXd> hd(sys_.A);
  hessenberg_ = hd.matrixH();
  const MatrixXd q = hd.matrixQ();
  qtb_ = q.transpose() * sys_.B;
  cq_ = sys_.C * q;
  work_.resize(n, n);
  rhs_.resize(n, sys_.inputs());

  Eigen::EigenSolver<MatrixXd> es(sys_.A, true);
  if (es.info() != Eigen::Success) return;
  const MatrixXcd v = es.eigenvectors();
  Eigen::JacobiSVD<MatrixXcd> svd(v);
  const VectorXd sv = svd.singularValues();
  const double kappa = sv[sv.size() - 1] > 0.0 ? sv[0] / sv[sv.size() - 1] : INFINITY;
  if (!(kappa <= kModalConditionLimit)) return;
  const Eigen::PartialPivLU<MatrixXcd> lu(v);
  modal_ = true;
  norm_a_ = sys_.A.norm();
  modal_error_factor_ = std::numeric_limits<double>::epsilon() * (kappa + static_cast<double>(n));
  eigenvalues_ = es.eigenvalues();
  cv_ = sys_.C.cast<cd>() * v;
  vib_ = lu.solve(sys_.B.cast<cd>());
}

void FrequencyEvaluator::evaluate(cd point, MatrixXcd& out) const {
  if (!modal_) {
    evaluate_hessenberg(point, out);
    return;
  }
  out = sys_.D.cast<cd>();
  const Eigen::Index n = eigenvalues_.size(), ny = out.rows(), nu = out.cols();
  // Σ |terms| bounds the rounding error of the modal sum; where the terms cancel (e.g. far above
  // the poles of a high-relative-degree system) the point is redone in Hessenberg form.
  double magnitude = 0.0;
  for (Eigen::Index i = 0; i < n; ++i) {
    const cd d = 1.0 / (point - eigenvalues_[i]);
    // Eigenvalue error ~ eps·κ·‖A‖ perturbs 1/(p - λ) relatively by ‖A‖·|d| (matters near resonances).
    const double weight = 1.0 + norm_a_ * std::abs(d);
    for (Eigen::Index c = 0; c < nu; ++c) {
      const cd s = d * vib_(i, c);
      for (Eigen::Index r = 0; r < ny; ++r) {
        const cd term = cv_(r, i) * s;
        out(r, c) += term;
        magnitude += weight * (std::abs(term.real()) + std::abs(term.imag()));
      }
    }
  }
  const double result = out.cwiseAbs().sum();
  if (!(modal_error_factor_ * magnitude <= kModalRelativeAccuracy * result)) evaluate_hessenberg(point, out);
}

void FrequencyEvaluator::evaluate_hessenberg(cd point, MatrixXcd& out) const {
  const Eigen::Index n = hessenberg_.rows();
  out = sys_.D.cast<cd>();
  if (n == 0) return;
  // (point·I - H) X = Qᵀ B by Gaussian elimination with partial pivoting restricted to the single
  // subdiagonal: O(n²) per right-hand side, and the Hessenberg reduction is shared by every point.
  work_ = (-hessenberg_).cast<cd>();
  work_.diagonal().array() += point;
  rhs_ = qtb_.cast<cd>();
  for (Eigen::Index k = 0; k + 1 < n; ++k) {
    if (std::abs(work_(k + 1, k)) > std::abs(work_(k, k))) {
      work_.row(k).tail(n - k).swap(work_.row(k + 1).tail(n - k));
      rhs_.row(k).swap(rhs_.row(k + 1));
    }
    const cd pivot = work_(k, k);
    if (pivot == cd(0.0)) continue;  // singular: back-substitution yields non-finite values
    const cd l = work_(k + 1, k) / pivot;
    if (l != cd(0.0)) {
      work_.row(k + 1).tail(n - k - 1) -= l * work_.row(k).tail(n - k - 1);
      rhs_.row(k + 1) -= l * rhs_.row(k);
    }
  }
  for (Eigen::Index k = n - 1; k >= 0; --k) {
    for (Eigen::Index j = k + 1; j < n; ++j) rhs_.row(k) -= work_(k, j) * rhs_.row(j);
    rhs_.row(k) /= work_(k, k);
  }
  out.noalias() += cq_.cast<cd>() * rhs_;
}

FrequencyResponse frequency_response(const StateSpace& sys, const VectorXd& frequencies) {
  validate_frequency_grid(frequencies, sys.sample_time, "frequencies");
  FrequencyEvaluator eval(sys);
  FrequencyResponse r;
  r.frequencies = frequencies;
  r.sample_time = sys.sample_time;
  r.data.resize(static_cast<std::size_t>(frequencies.size()));
  for (Eigen::Index k = 0; k < frequencies.size(); ++k)
    eval.evaluate(frequency_point(frequencies[k], sys.sample_time), r.data[static_cast<std::size_t>(k)]);
  return r;
}

MatrixXcd evaluate(const StateSpace& sys, cd point) {
  MatrixXcd out;
  FrequencyEvaluator(sys).evaluate(point, out);
  return out;
}

TransferFunction::TransferFunction(VectorXd numerator, VectorXd denominator, double ts) : sample_time(ts) {
  num = {{std::move(numerator)}};
  den = {{std::move(denominator)}};
  validate();
}

void TransferFunction::validate(const std::string& field) const {
  check_sample_time(sample_time, field);
  if (num.empty()) throw_invalid(field + ".num", "is empty");
  if (den.size() != num.size())
    throw_invalid(field + ".den", "has " + std::to_string(den.size()) + " rows, num has " + std::to_string(num.size()));
  const std::size_t nu = num.front().size();
  if (nu == 0) throw_invalid(field + ".num[0]", "is empty");
  for (std::size_t i = 0; i < num.size(); ++i) {
    if (num[i].size() != nu || den[i].size() != nu)
      throw_invalid(field + ".num[" + std::to_string(i) + "]", "ragged: expected " + std::to_string(nu) + " columns");
    for (std::size_t j = 0; j < nu; ++j) {
      const std::string at = "[" + std::to_string(i) + "][" + std::to_string(j) + "]";
      if (num[i][j].size() == 0) throw_invalid(field + ".num" + at, "has no coefficients");
      if (den[i][j].size() == 0) throw_invalid(field + ".den" + at, "has no coefficients");
      check_finite(num[i][j], field + ".num" + at);
      check_finite(den[i][j], field + ".den" + at);
      if ((den[i][j].array() == 0.0).all()) throw_invalid(field + ".den" + at, "is the zero polynomial");
      const VectorXd d = strip_leading_zeros(den[i][j]);
      const VectorXd n = strip_leading_zeros(num[i][j]);
      if (n.size() > d.size())
        throw_invalid(field + ".num" + at, "improper: numerator degree " + std::to_string(n.size() - 1) +
                                                " exceeds denominator degree " + std::to_string(d.size() - 1));
    }
  }
}

MatrixXcd TransferFunction::evaluate(cd point) const {
  MatrixXcd out(outputs(), inputs());
  for (Eigen::Index i = 0; i < outputs(); ++i)
    for (Eigen::Index j = 0; j < inputs(); ++j) {
      const auto ii = static_cast<std::size_t>(i), jj = static_cast<std::size_t>(j);
      out(i, j) = poly_evaluate(num[ii][jj], point) / poly_evaluate(den[ii][jj], point);
    }
  return out;
}

FrequencyResponse frequency_response(const TransferFunction& tf, const VectorXd& frequencies) {
  tf.validate();
  validate_frequency_grid(frequencies, tf.sample_time, "frequencies");
  FrequencyResponse r;
  r.frequencies = frequencies;
  r.sample_time = tf.sample_time;
  r.data.reserve(static_cast<std::size_t>(frequencies.size()));
  for (Eigen::Index k = 0; k < frequencies.size(); ++k)
    r.data.push_back(tf.evaluate(frequency_point(frequencies[k], tf.sample_time)));
  return r;
}

StateSpace to_state_space(const TransferFunction& tf) {
  tf.validate();
  const Eigen::Index ny = tf.outputs(), nu = tf.inputs();
  std::vector<StateSpace> parts;
  Eigen::Index n = 0;
  for (Eigen::Index i = 0; i < ny; ++i)
    for (Eigen::Index j = 0; j < nu; ++j) {
      const auto ii = static_cast<std::size_t>(i), jj = static_cast<std::size_t>(j);
      parts.push_back(siso_realization(tf.num[ii][jj], tf.den[ii][jj], tf.sample_time,
                                       "transfer_function[" + std::to_string(i) + "][" + std::to_string(j) + "]"));
      n += parts.back().states();
    }
  if (ny == 1 && nu == 1) return parts.front();
  MatrixXd A = MatrixXd::Zero(n, n), B = MatrixXd::Zero(n, nu), C = MatrixXd::Zero(ny, n), D(ny, nu);
  Eigen::Index offset = 0;
  for (Eigen::Index i = 0; i < ny; ++i)
    for (Eigen::Index j = 0; j < nu; ++j) {
      const StateSpace& p = parts[static_cast<std::size_t>(i * nu + j)];
      const Eigen::Index k = p.states();
      A.block(offset, offset, k, k) = p.A;
      B.block(offset, j, k, 1) = p.B;
      C.block(i, offset, 1, k) = p.C;
      D(i, j) = p.D(0, 0);
      offset += k;
    }
  return minimal_realization(StateSpace(A, B, C, D, tf.sample_time));
}

TransferFunction to_transfer_function(const StateSpace& sys) {
  sys.validate();
  TransferFunction tf;
  tf.sample_time = sys.sample_time;
  const VectorXd den = characteristic_polynomial(sys.A);
  tf.num.assign(static_cast<std::size_t>(sys.outputs()), std::vector<VectorXd>(static_cast<std::size_t>(sys.inputs())));
  tf.den = tf.num;
  for (Eigen::Index i = 0; i < sys.outputs(); ++i)
    for (Eigen::Index j = 0; j < sys.inputs(); ++j) {
      // c (sI - A)^{-1} b = [det(sI - A + b c) - det(sI - A)] / det(sI - A)
      const MatrixXd abc = sys.A - sys.B.col(j) * sys.C.row(i);
      VectorXd num = characteristic_polynomial(abc) - den + sys.D(i, j) * den;
      const auto ii = static_cast<std::size_t>(i), jj = static_cast<std::size_t>(j);
      tf.num[ii][jj] = num;
      tf.den[ii][jj] = den;
    }
  return tf;
}

VectorXd poly_from_roots(const VectorXcd& roots) {
  Eigen::VectorXcd p = Eigen::VectorXcd::Zero(roots.size() + 1);
  p[0] = 1.0;
  for (Eigen::Index k = 0; k < roots.size(); ++k) {
    for (Eigen::Index j = k + 1; j >= 1; --j) p[j] -= roots[k] * p[j - 1];
  }
  return p.real();
}

VectorXd poly_multiply(const VectorXd& a, const VectorXd& b) {
  if (a.size() == 0 || b.size() == 0) return VectorXd(0);
  VectorXd c = VectorXd::Zero(a.size() + b.size() - 1);
  for (Eigen::Index i = 0; i < a.size(); ++i)
    for (Eigen::Index j = 0; j < b.size(); ++j) c[i + j] += a[i] * b[j];
  return c;
}

cd poly_evaluate(const VectorXd& p, cd x) {
  cd acc = 0.0;
  for (Eigen::Index k = 0; k < p.size(); ++k) acc = acc * x + p[k];
  return acc;
}

}  // namespace fdtune
