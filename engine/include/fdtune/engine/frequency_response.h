#pragma once
// Frequency-response data: one system on a grid (FrequencyResponse) and the file-level set of
// responses measured at several operating points (FrequencyResponseSet, the fdtune.frf/1 contract).

#include "fdtune/engine/types.h"

#include <map>
#include <string>
#include <vector>

namespace fdtune {

/// Response of one ny×nu system on a frequency grid.
///
/// | member        | size            | meaning                                          |
/// |---------------|-----------------|--------------------------------------------------|
/// | frequencies   | nf              | rad/s, strictly increasing, > 0, finite           |
/// | sample_time   | scalar          | s; 0 = continuous time (evaluated at s = jω)      |
/// | data[k]       | ny×nu           | complex response at frequencies[k]                |
///
/// For sample_time > 0 the response is at z = exp(jω·sample_time) and ω ≤ π/sample_time.
struct FrequencyResponse {
  VectorXd frequencies;
  double sample_time = 0.0;
  std::vector<MatrixXcd> data;

  Eigen::Index size() const { return frequencies.size(); }
  Eigen::Index outputs() const { return data.empty() ? 0 : data.front().rows(); }
  Eigen::Index inputs() const { return data.empty() ? 0 : data.front().cols(); }

  /// Checks sizes, finiteness, grid monotonicity and the Nyquist limit; throws
  /// std::invalid_argument naming `field` and the offending index otherwise.
  void validate(const std::string& field = "response") const;
};

/// Validates a frequency grid in rad/s (strictly increasing, positive, finite, ≤ π/Ts if Ts > 0).
/// `field` names the grid in the error message.
void validate_frequency_grid(const VectorXd& frequencies_rad_s, double sample_time, const std::string& field);

/// An operating point p: its name and scheduling values (e.g. {"r": 0.35, "h": 0.1}).
struct OperatingPoint {
  std::string name;
  std::map<std::string, double> scheduling;
};

/// Measured response at one operating point.
struct OperatingPointResponse {
  OperatingPoint point;
  std::vector<MatrixXcd> response;  ///< nf entries, each ny×nu
  std::vector<MatrixXd> variance;   ///< empty, or nf entries each ny×nu (variance of each entry)
};

/// The fdtune.frf/1 data set: one frequency grid shared by all operating points.
/// Frequencies are kept in `frequency_unit` exactly as read so that files round-trip bit for bit.
struct FrequencyResponseSet {
  static constexpr const char* kSchema = "fdtune.frf/1";

  double sample_time = 0.0;  ///< s; 0 = continuous
  FrequencyUnit frequency_unit = FrequencyUnit::RadPerSecond;
  std::vector<double> frequencies;  ///< nf, in frequency_unit
  std::vector<std::string> inputs;  ///< nu names
  std::vector<std::string> outputs; ///< ny names
  std::vector<OperatingPointResponse> operating_points;

  Eigen::Index nf() const { return static_cast<Eigen::Index>(frequencies.size()); }
  Eigen::Index nu() const { return static_cast<Eigen::Index>(inputs.size()); }
  Eigen::Index ny() const { return static_cast<Eigen::Index>(outputs.size()); }

  /// Frequencies converted to rad/s.
  VectorXd frequencies_rad_s() const;
  /// Response at operating point `index` as a FrequencyResponse (rad/s grid).
  FrequencyResponse response(std::size_t index) const;
  /// Index of the operating point called `name`; throws std::invalid_argument if absent.
  std::size_t find(const std::string& name) const;

  /// Rejects NaN/Inf, non-increasing or duplicate frequencies, frequencies above Nyquist for
  /// sampled data, ragged dimensions, negative variances, empty or duplicate names.
  /// The message names the field, e.g. "operating_points[2].response[14]: ...".
  void validate() const;
};

}  // namespace fdtune
