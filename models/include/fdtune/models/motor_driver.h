#pragma once
// Vendor-style joint motor driver (robotic-arm paper, Assumption 1): a sampled PID on the motor
// position with a filtered derivative on the measurement, an optional notch on the torque command
// and a torque limit with anti-windup. Gains can be changed at run time; the structure cannot.

namespace fdtune::models {

/// Tunable coefficients of the driver (motor side).
struct MotorDriverGains {
  double kp = 0.0;                 ///< N·m/rad, ≥ 0
  double ki = 0.0;                 ///< N·m/(rad·s), ≥ 0
  double kd = 0.0;                 ///< N·m·s/rad, ≥ 0
  double derivative_filter = 0.0;  ///< s, time constant of the first-order derivative filter, ≥ 0
  bool notch = false;              ///< notch (s² + 2ζ_z ω s + ω²)/(s² + 2ζ_p ω s + ω²) on the torque
  double notch_frequency = 0.0;    ///< ω, rad/s, 0 < ω < π/Ts when notch is on
  double notch_zero_damping = 0.0; ///< ζ_z ≥ 0 (depth: |N(jω)| = ζ_z/ζ_p)
  double notch_pole_damping = 0.5; ///< ζ_p > 0 (width)
};

/// Fixed properties of the driver hardware.
struct MotorDriverConfig {
  double sample_time = 2.5e-4;  ///< s, driver rate (faster than the 1 kHz outer loop), > 0
  double torque_limit = 1.0;    ///< N·m, > 0
};

/// Discretisation (Ts = sample_time): e_k = r_k − y_k,
///   I_k = I_{k−1} + ki·Ts·e_k (held while the output saturates in the direction of e_k),
///   D_k = (Tf·D_{k−1} − kd·(y_k − y_{k−1}))/(Tf + Ts)   (backward Euler, derivative on y),
///   u_k = N(z)[kp·e_k + I_k + D_k], N by Tustin prewarped at the notch frequency,
///   τ_k = clamp(u_k, ±torque_limit).
class MotorDriver {
 public:
  MotorDriver(const MotorDriverConfig& config, const MotorDriverGains& gains);

  /// Changes the coefficients (keeps the integrator and filter states). Throws
  /// std::invalid_argument naming the gain and its value.
  void set_gains(const MotorDriverGains& gains);
  const MotorDriverGains& gains() const { return gains_; }
  const MotorDriverConfig& config() const { return config_; }

  /// Clears the states; `measured` is the current motor angle (rad), so the first derivative is 0.
  /// `integral` (N·m) preloads the integrator, e.g. with the torque that holds a load at rest.
  void reset(double measured, double integral = 0.0);
  /// One driver tick: reference and measured motor angle (rad) → motor torque (N·m), limited.
  double update(double reference, double measured);

 private:
  MotorDriverConfig config_;
  MotorDriverGains gains_;
  double integral_ = 0.0, derivative_ = 0.0, last_measured_ = 0.0, last_output_ = 0.0;
  bool started_ = false;
  // Notch biquad (direct form II transposed): b0..b2, a1, a2 and its two states.
  double b0_ = 1.0, b1_ = 0.0, b2_ = 0.0, a1_ = 0.0, a2_ = 0.0, s1_ = 0.0, s2_ = 0.0;
};

/// An incremental encoder reading: angle rounded down to a whole count, counts per revolution.
double quantize_angle(double angle, double counts_per_revolution);

}  // namespace fdtune::models
