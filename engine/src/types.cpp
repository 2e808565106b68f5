#include "fdtune/engine/types.h"

#include <cmath>
#include <numbers>
#include <sstream>
#include <stdexcept>

namespace fdtune {

std::string to_string(FrequencyUnit unit) { return unit == FrequencyUnit::Hertz ? "Hz" : "rad/s"; }

FrequencyUnit parse_frequency_unit(const std::string& text, const std::string& field) {
  if (text == "rad/s") return FrequencyUnit::RadPerSecond;
  if (text == "Hz") return FrequencyUnit::Hertz;
  throw_invalid(field, "unknown frequency unit \"" + text + "\" (expected \"rad/s\" or \"Hz\")");
}

double to_rad_per_second(FrequencyUnit unit) { return unit == FrequencyUnit::Hertz ? 2.0 * std::numbers::pi : 1.0; }

void throw_invalid(const std::string& field, const std::string& message) {
  throw std::invalid_argument(field.empty() ? message : field + ": " + message);
}

std::string format_number(double value) {
  std::ostringstream os;
  os.precision(10);
  os << value;
  return os.str();
}

}  // namespace fdtune
