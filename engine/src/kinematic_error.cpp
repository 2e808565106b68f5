#include "fdtune/engine/kinematic_error.h"

#include <Eigen/QR>

#include <algorithm>
#include <cmath>
#include <numbers>

namespace fdtune {

double KinematicErrorModel::operator()(double v) const {
  double e = offset;
  for (std::size_t k = 0; k < orders.size(); ++k) {
    const Eigen::Index i = static_cast<Eigen::Index>(k);
    e += sine(i) * std::sin(orders[k] * v) + cosine(i) * std::cos(orders[k] * v);
  }
  return e;
}

double KinematicErrorModel::amplitude(double order) const {
  for (std::size_t k = 0; k < orders.size(); ++k)
    if (orders[k] == order) return std::hypot(sine(static_cast<Eigen::Index>(k)), cosine(static_cast<Eigen::Index>(k)));
  return 0.0;
}

KinematicErrorModel fit_kinematic_error(const VectorXd& motor_angle, const VectorXd& joint_angle, double gear_ratio,
                                        const KinematicErrorFitOptions& options) {
  const Eigen::Index n = motor_angle.size();
  if (joint_angle.size() != n)
    throw_invalid("joint_angle", "expected " + std::to_string(n) + " samples (as motor_angle), got " + std::to_string(joint_angle.size()));
  if (!(gear_ratio > 0.0) || !std::isfinite(gear_ratio)) throw_invalid("gear_ratio", "must be finite and > 0, got " + format_number(gear_ratio));
  if (options.orders.empty()) throw_invalid("orders", "is empty");
  for (std::size_t k = 0; k < options.orders.size(); ++k)
    if (!(options.orders[k] > 0.0) || !std::isfinite(options.orders[k]))
      throw_invalid("orders[" + std::to_string(k) + "]", "must be finite and > 0, got " + format_number(options.orders[k]));
  if (options.bins_per_revolution < 16)
    throw_invalid("bins_per_revolution", "must be ≥ 16, got " + std::to_string(options.bins_per_revolution));
  for (Eigen::Index i = 0; i < n; ++i) {
    if (!std::isfinite(motor_angle(i))) throw_invalid("motor_angle[" + std::to_string(i) + "]", "is not finite");
    if (!std::isfinite(joint_angle(i))) throw_invalid("joint_angle[" + std::to_string(i) + "]", "is not finite");
  }
  const double two_pi = 2.0 * std::numbers::pi;
  if (n < 2) throw_invalid("motor_angle", "needs at least 2 samples");
  const double v_lo = motor_angle.minCoeff(), v_hi = motor_angle.maxCoeff();
  if (v_hi - v_lo < 2.0 * two_pi)
    throw_invalid("motor_angle", "the sweep covers " + format_number((v_hi - v_lo) / two_pi) + " motor revolutions; at least 2 are needed");
  // Monotone within a tolerance of 1e-3 of a bin: a dwelling drive may repeat encoder values.
  const double bin = two_pi / options.bins_per_revolution;
  const double direction = motor_angle(n - 1) >= motor_angle(0) ? 1.0 : -1.0;
  double extreme = motor_angle(0);
  for (Eigen::Index i = 1; i < n; ++i) {
    const double step = direction * (motor_angle(i) - extreme);
    if (step < -0.25 * bin)
      throw_invalid("motor_angle[" + std::to_string(i) + "]",
                    "the sweep turns back by " + format_number(-step) + " rad; a one-way sweep is needed");
    if (step > 0) extreme = motor_angle(i);
  }

  // Bin-average ε = R q − v on a uniform motor-angle grid.
  const int nb = static_cast<int>(std::floor((v_hi - v_lo) / bin));
  VectorXd sum = VectorXd::Zero(nb), count = VectorXd::Zero(nb);
  for (Eigen::Index i = 0; i < n; ++i) {
    const int b = std::min(nb - 1, static_cast<int>((motor_angle(i) - v_lo) / bin));
    sum(b) += gear_ratio * joint_angle(i) - motor_angle(i);
    count(b) += 1.0;
  }
  VectorXd centre(nb), eps(nb);
  std::vector<int> filled;
  for (int b = 0; b < nb; ++b) {
    centre(b) = v_lo + (b + 0.5) * bin;
    if (count(b) > 0) filled.push_back(b);
  }
  if (filled.size() < static_cast<std::size_t>(nb) / 2)
    throw_invalid("motor_angle", "fewer than half of the motor-angle bins hold a sample; sample faster or sweep slower");
  // Linear interpolation across empty bins.
  for (std::size_t f = 0; f < filled.size(); ++f) {
    const int b = filled[f];
    eps(b) = sum(b) / count(b);
    if (f + 1 < filled.size()) {
      const int c = filled[f + 1];
      const double ec = sum(c) / count(c);
      for (int m = b + 1; m < c; ++m) eps(m) = eps(b) + (ec - eps(b)) * (m - b) / double(c - b);
    }
  }
  const int first = filled.front(), last = filled.back();

  // High-pass: ε minus its centred moving average over one revolution (M bins; half-weight ends
  // make the window exactly 2π long so integer orders average to zero).
  const int m = options.bins_per_revolution;
  std::vector<int> rows;
  VectorXd target(nb);
  if (options.high_pass) {
    const int half = m / 2;
    for (int b = first + half; b <= last - half; ++b) {
      double avg = 0.5 * (eps(b - half) + eps(b + half));
      for (int k = b - half + 1; k < b + half; ++k) avg += eps(k);
      target(b) = eps(b) - avg / m;
      rows.push_back(b);
    }
  } else {
    for (int b = first; b <= last; ++b) {
      target(b) = eps(b);
      rows.push_back(b);
    }
  }
  const Eigen::Index no = static_cast<Eigen::Index>(options.orders.size());
  const Eigen::Index cols = 2 * no + (options.high_pass ? 0 : 1);
  if (static_cast<Eigen::Index>(rows.size()) < 2 * cols)
    throw_invalid("motor_angle", "the sweep is too short for " + std::to_string(cols) + " coefficients after filtering");
  MatrixXd a(static_cast<Eigen::Index>(rows.size()), cols);
  VectorXd y(static_cast<Eigen::Index>(rows.size()));
  for (std::size_t r = 0; r < rows.size(); ++r) {
    const Eigen::Index i = static_cast<Eigen::Index>(r);
    const double v = centre(rows[r]);
    for (Eigen::Index k = 0; k < no; ++k) {
      a(i, 2 * k) = std::sin(options.orders[static_cast<std::size_t>(k)] * v);
      a(i, 2 * k + 1) = std::cos(options.orders[static_cast<std::size_t>(k)] * v);
    }
    if (!options.high_pass) a(i, cols - 1) = 1.0;
    y(i) = target(rows[r]);
  }
  const Eigen::ColPivHouseholderQR<MatrixXd> qr(a);
  if (qr.rank() < cols) throw_invalid("orders", "the orders are not distinguishable over this sweep (rank " + std::to_string(qr.rank()) + " < " + std::to_string(cols) + ")");
  const VectorXd x = qr.solve(y);
  KinematicErrorModel model;
  model.orders = options.orders;
  model.sine.resize(no);
  model.cosine.resize(no);
  for (Eigen::Index k = 0; k < no; ++k) {
    model.sine(k) = x(2 * k);
    model.cosine(k) = x(2 * k + 1);
  }
  if (!options.high_pass) model.offset = x(cols - 1);
  const double count_rows = static_cast<double>(rows.size());
  model.residual_rms = std::sqrt((y - a * x).squaredNorm() / count_rows);
  model.filtered_rms = std::sqrt(y.squaredNorm() / count_rows);
  model.bins_used = static_cast<int>(rows.size());
  return model;
}

}  // namespace fdtune
