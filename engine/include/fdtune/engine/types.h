#pragma once
// Common numeric aliases and small helpers shared by every engine module.

#include <Eigen/Dense>

#include <complex>
#include <string>
#include <vector>

namespace fdtune {

using cd = std::complex<double>;
using Eigen::MatrixXcd;
using Eigen::MatrixXd;
using Eigen::VectorXcd;
using Eigen::VectorXd;

/// Unit of a frequency vector as stored in files. Engine computations use rad/s.
enum class FrequencyUnit { RadPerSecond, Hertz };

/// "rad/s" or "Hz" (the strings of the JSON contract).
std::string to_string(FrequencyUnit unit);
/// Parses "rad/s" or "Hz"; throws std::invalid_argument naming `field` otherwise.
FrequencyUnit parse_frequency_unit(const std::string& text, const std::string& field = "frequency_unit");
/// Multiplier that turns a value in `unit` into rad/s (1 or 2π).
double to_rad_per_second(FrequencyUnit unit);

/// Throws std::invalid_argument("<field>: <message>") — the one way engine code reports bad input.
[[noreturn]] void throw_invalid(const std::string& field, const std::string& message);

/// Formats a double with 10 significant digits (for error messages).
std::string format_number(double value);

}  // namespace fdtune
