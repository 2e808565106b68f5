#include "fdtune/engine/frequency_response.h"

#include <cmath>
#include <numbers>
#include <set>

namespace fdtune {
namespace {

std::string indexed(const std::string& field, std::size_t i) { return field + "[" + std::to_string(i) + "]"; }

bool is_finite(double v) { return std::isfinite(v); }
// Checks both parts: std::abs of a finite complex number can overflow to inf.
bool is_finite(cd v) { return std::isfinite(v.real()) && std::isfinite(v.imag()); }

template <typename Matrix>
void check_finite(const Matrix& m, const std::string& field) {
  for (Eigen::Index i = 0; i < m.rows(); ++i)
    for (Eigen::Index j = 0; j < m.cols(); ++j)
      if (!is_finite(m(i, j)))
        throw_invalid(field, "entry (" + std::to_string(i) + "," + std::to_string(j) + ") is not finite");
}

void check_grid(const double* f, std::size_t n, double scale, double sample_time, const std::string& field) {
  if (n == 0) throw_invalid(field, "frequency grid is empty");
  if (!std::isfinite(sample_time) || sample_time < 0.0)
    throw_invalid("sample_time", "must be finite and ≥ 0 (0 = continuous), got " + format_number(sample_time));
  const double nyquist = sample_time > 0.0 ? std::numbers::pi / sample_time : INFINITY;
  for (std::size_t k = 0; k < n; ++k) {
    if (!std::isfinite(f[k])) throw_invalid(indexed(field, k), "frequency is not finite");
    if (f[k] <= 0.0) throw_invalid(indexed(field, k), "frequency must be positive, got " + format_number(f[k]));
    if (k > 0 && f[k] == f[k - 1])
      throw_invalid(indexed(field, k), "duplicate frequency " + format_number(f[k]));
    if (k > 0 && f[k] < f[k - 1])
      throw_invalid(indexed(field, k), "frequencies must be strictly increasing: " + format_number(f[k]) + " after " +
                                           format_number(f[k - 1]));
    // Relative slack so that a grid ending exactly at π/Ts (in Hz: 1/(2Ts)) is accepted.
    if (f[k] * scale > nyquist * (1.0 + 1e-12))
      throw_invalid(indexed(field, k), "frequency " + format_number(f[k]) + " is above the Nyquist frequency " +
                                           format_number(nyquist / scale) + " for sample_time " +
                                           format_number(sample_time));
  }
}

}  // namespace

void validate_frequency_grid(const VectorXd& frequencies_rad_s, double sample_time, const std::string& field) {
  check_grid(frequencies_rad_s.data(), static_cast<std::size_t>(frequencies_rad_s.size()), 1.0, sample_time, field);
}

void FrequencyResponse::validate(const std::string& field) const {
  validate_frequency_grid(frequencies, sample_time, field + ".frequencies");
  if (static_cast<Eigen::Index>(data.size()) != frequencies.size())
    throw_invalid(field + ".data", "has " + std::to_string(data.size()) + " matrices for " +
                                       std::to_string(frequencies.size()) + " frequencies");
  for (std::size_t k = 0; k < data.size(); ++k) {
    if (data[k].rows() != outputs() || data[k].cols() != inputs())
      throw_invalid(indexed(field + ".data", k), "is " + std::to_string(data[k].rows()) + "x" +
                                                    std::to_string(data[k].cols()) + ", expected " +
                                                    std::to_string(outputs()) + "x" + std::to_string(inputs()));
    check_finite(data[k], indexed(field + ".data", k));
  }
}

VectorXd FrequencyResponseSet::frequencies_rad_s() const {
  VectorXd w(nf());
  const double scale = to_rad_per_second(frequency_unit);
  for (Eigen::Index k = 0; k < nf(); ++k) w[k] = frequencies[static_cast<std::size_t>(k)] * scale;
  return w;
}

FrequencyResponse FrequencyResponseSet::response(std::size_t index) const {
  if (index >= operating_points.size())
    throw_invalid("operating_points", "index " + std::to_string(index) + " out of range (" +
                                          std::to_string(operating_points.size()) + " points)");
  FrequencyResponse r;
  r.frequencies = frequencies_rad_s();
  r.sample_time = sample_time;
  r.data = operating_points[index].response;
  return r;
}

std::size_t FrequencyResponseSet::find(const std::string& name) const {
  for (std::size_t i = 0; i < operating_points.size(); ++i)
    if (operating_points[i].point.name == name) return i;
  throw_invalid("operating_points", "no operating point named \"" + name + "\"");
}

void FrequencyResponseSet::validate() const {
  check_grid(frequencies.data(), frequencies.size(), to_rad_per_second(frequency_unit), sample_time, "frequencies");
  if (inputs.empty()) throw_invalid("inputs", "at least one input name is required");
  if (outputs.empty()) throw_invalid("outputs", "at least one output name is required");
  for (const auto* names : {&inputs, &outputs}) {
    const std::string field = names == &inputs ? "inputs" : "outputs";
    std::set<std::string> seen;
    for (std::size_t i = 0; i < names->size(); ++i) {
      if ((*names)[i].empty()) throw_invalid(indexed(field, i), "name is empty");
      if (!seen.insert((*names)[i]).second) throw_invalid(indexed(field, i), "duplicate name \"" + (*names)[i] + "\"");
    }
  }
  if (operating_points.empty()) throw_invalid("operating_points", "at least one operating point is required");
  std::set<std::string> names;
  for (std::size_t p = 0; p < operating_points.size(); ++p) {
    const auto& op = operating_points[p];
    const std::string base = indexed("operating_points", p);
    if (op.point.name.empty()) throw_invalid(base + ".name", "is empty");
    if (!names.insert(op.point.name).second) throw_invalid(base + ".name", "duplicate name \"" + op.point.name + "\"");
    for (const auto& [key, value] : op.point.scheduling) {
      if (key.empty()) throw_invalid(base + ".scheduling", "has an empty name");
      if (!std::isfinite(value)) throw_invalid(base + ".scheduling." + key, "is not finite");
    }
    if (op.response.size() != frequencies.size())
      throw_invalid(base + ".response", "has " + std::to_string(op.response.size()) + " frequencies, expected " +
                                            std::to_string(frequencies.size()));
    for (std::size_t k = 0; k < op.response.size(); ++k) {
      const std::string f = indexed(base + ".response", k);
      if (op.response[k].rows() != ny() || op.response[k].cols() != nu())
        throw_invalid(f, "is " + std::to_string(op.response[k].rows()) + "x" + std::to_string(op.response[k].cols()) +
                             ", expected " + std::to_string(ny()) + "x" + std::to_string(nu()) +
                             " (outputs x inputs)");
      check_finite(op.response[k], f);
    }
    if (!op.variance.empty()) {
      if (op.variance.size() != frequencies.size())
        throw_invalid(base + ".variance", "has " + std::to_string(op.variance.size()) + " frequencies, expected " +
                                              std::to_string(frequencies.size()));
      for (std::size_t k = 0; k < op.variance.size(); ++k) {
        const std::string f = indexed(base + ".variance", k);
        if (op.variance[k].rows() != ny() || op.variance[k].cols() != nu())
          throw_invalid(f, "is " + std::to_string(op.variance[k].rows()) + "x" +
                               std::to_string(op.variance[k].cols()) + ", expected " + std::to_string(ny()) + "x" +
                               std::to_string(nu()));
        check_finite(op.variance[k], f);
        if ((op.variance[k].array() < 0.0).any()) throw_invalid(f, "variance must be ≥ 0");
      }
    }
  }
}

}  // namespace fdtune
