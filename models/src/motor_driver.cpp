#include "fdtune/models/motor_driver.h"

#include "fdtune/engine/types.h"

#include <algorithm>
#include <cmath>
#include <numbers>

namespace fdtune::models {
namespace {

void require(bool ok, const std::string& field, const std::string& rule, double value) {
  if (!ok || !std::isfinite(value)) throw_invalid(field, "must be " + rule + ", got " + format_number(value));
}

}  // namespace

MotorDriver::MotorDriver(const MotorDriverConfig& config, const MotorDriverGains& gains) : config_(config) {
  require(config.sample_time > 0.0, "sample_time", "finite and > 0 s", config.sample_time);
  require(config.torque_limit > 0.0, "torque_limit", "finite and > 0 N·m", config.torque_limit);
  set_gains(gains);
}

void MotorDriver::set_gains(const MotorDriverGains& g) {
  require(g.kp >= 0.0, "kp", "finite and ≥ 0", g.kp);
  require(g.ki >= 0.0, "ki", "finite and ≥ 0", g.ki);
  require(g.kd >= 0.0, "kd", "finite and ≥ 0", g.kd);
  require(g.derivative_filter >= 0.0, "derivative_filter", "finite and ≥ 0 s", g.derivative_filter);
  double b0 = 1.0, b1 = 0.0, b2 = 0.0, a1 = 0.0, a2 = 0.0;
  if (g.notch) {
    const double nyquist = std::numbers::pi / config_.sample_time;
    require(g.notch_frequency > 0.0 && g.notch_frequency < nyquist, "notch_frequency",
            "in (0, π/Ts = " + format_number(nyquist) + ") rad/s", g.notch_frequency);
    require(g.notch_zero_damping >= 0.0, "notch_zero_damping", "finite and ≥ 0", g.notch_zero_damping);
    require(g.notch_pole_damping > 0.0, "notch_pole_damping", "finite and > 0", g.notch_pole_damping);
    const double w = g.notch_frequency;
    const double c = w / std::tan(0.5 * w * config_.sample_time);  // Tustin prewarped at ω
    const double n2 = c * c + 2.0 * g.notch_zero_damping * w * c + w * w;
    const double n1 = 2.0 * (w * w - c * c);
    const double n0 = c * c - 2.0 * g.notch_zero_damping * w * c + w * w;
    const double d2 = c * c + 2.0 * g.notch_pole_damping * w * c + w * w;
    const double d0 = c * c - 2.0 * g.notch_pole_damping * w * c + w * w;
    b0 = n2 / d2;
    b1 = n1 / d2;
    b2 = n0 / d2;
    a1 = n1 / d2;  // the z¹ coefficients of numerator and denominator coincide: 2(ω² − c²)
    a2 = d0 / d2;
  }
  b0_ = b0;
  b1_ = b1;
  b2_ = b2;
  a1_ = a1;
  a2_ = a2;
  gains_ = g;
}

void MotorDriver::reset(double measured, double integral) {
  derivative_ = last_output_ = s1_ = s2_ = 0.0;
  integral_ = integral;
  // Notch at DC has gain 1: start its states at the steady state of a constant input `integral`.
  s2_ = (b2_ - a2_) * integral;
  s1_ = (b1_ - a1_) * integral + s2_;
  last_measured_ = measured;
  started_ = true;
}

double MotorDriver::update(double reference, double measured) {
  if (!std::isfinite(reference) || !std::isfinite(measured))
    throw_invalid("update", "reference " + format_number(reference) + " and measured " + format_number(measured) +
                                " must be finite");
  if (!started_) reset(measured);
  const double ts = config_.sample_time;
  const double e = reference - measured;
  derivative_ = (gains_.derivative_filter * derivative_ - gains_.kd * (measured - last_measured_)) /
                (gains_.derivative_filter + ts);
  last_measured_ = measured;
  const double integral_candidate = integral_ + gains_.ki * ts * e;
  double pid = gains_.kp * e + integral_candidate + derivative_;
  const double candidate = b0_ * pid + s1_;
  if (std::abs(candidate) > config_.torque_limit && candidate * e > 0.0) {
    pid = gains_.kp * e + integral_ + derivative_;  // conditional integration (anti-windup)
  } else {
    integral_ = integral_candidate;
  }
  const double out = b0_ * pid + s1_;
  s1_ = b1_ * pid - a1_ * out + s2_;
  s2_ = b2_ * pid - a2_ * out;
  last_output_ = std::clamp(out, -config_.torque_limit, config_.torque_limit);
  return last_output_;
}

double quantize_angle(double angle, double counts_per_revolution) {
  if (!(counts_per_revolution > 0.0) || !std::isfinite(counts_per_revolution))
    throw_invalid("counts_per_revolution", "must be finite and > 0, got " + format_number(counts_per_revolution));
  const double step = 2.0 * std::numbers::pi / counts_per_revolution;
  return std::floor(angle / step) * step;
}

}  // namespace fdtune::models
