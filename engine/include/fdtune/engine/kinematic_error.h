#pragma once
// Pure kinematic error of a strain-wave gear (robotic-arm paper, Section 3, eq. 5-7): estimated
// from a slow one-way sweep of one joint as ε = R·q − v (eq. 5, motor rad), high-pass filtered in
// the motor-angle domain (the outer loop rejects the low-frequency trend), and fitted by least
// squares with a Fourier series in the motor angle (eq. 7, orders chosen by the caller).
// Works on logged data: v from the motor encoder, q from the joint encoder.

#include "fdtune/engine/types.h"

#include <vector>

namespace fdtune {

struct KinematicErrorFitOptions {
  /// Harmonic orders (cycles per motor revolution, > 0). The paper's eq. 7 uses 2k, k = 1..N;
  /// the default also covers the odd orders a real gear shows (e.g. once per revolution).
  std::vector<double> orders = {1, 2, 3, 4, 5, 6, 7, 8};
  /// Resampling bins per motor revolution for the high-pass filter (≥ 16).
  int bins_per_revolution = 256;
  /// true: subtract the centred moving average over one motor revolution before the fit (it
  /// removes trends and passes integer orders unchanged); false: fit ε as measured, with a
  /// constant term.
  bool high_pass = true;
};

/// ε̂(v) = Σ_k a_k sin(order_k v) + b_k cos(order_k v) (+ offset when not high-passed), motor rad.
struct KinematicErrorModel {
  std::vector<double> orders;
  VectorXd sine, cosine;       ///< a_k, b_k (motor rad), one per order
  double offset = 0.0;         ///< motor rad (0 when high-passed)
  double residual_rms = 0.0;   ///< RMS of (filtered ε − ε̂) over the fitted bins, motor rad
  double filtered_rms = 0.0;   ///< RMS of the filtered ε over the fitted bins, motor rad
  int bins_used = 0;

  /// ε̂ at motor angle v (rad).
  double operator()(double v) const;
  /// Amplitude √(a_k² + b_k²) of order `order` (0 if not in the model).
  double amplitude(double order) const;
};

/// Fits ε̂ from a one-way sweep. motor_angle, joint_angle: the same length (≥ 2 revolutions of
/// motor travel, finite); the sweep may run either way but must be monotone within one encoder
/// count (a slow drive may dwell). gear_ratio R > 0. Throws std::invalid_argument naming the field.
KinematicErrorModel fit_kinematic_error(const VectorXd& motor_angle, const VectorXd& joint_angle, double gear_ratio,
                                        const KinematicErrorFitOptions& options = {});

}  // namespace fdtune
