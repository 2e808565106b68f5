#pragma once
// The sampled 2DoF tracking loop of the robotic-arm paper (Section 6, steps 1-4) around any
// SampledPlant-like rig: y from the forward kinematics of the joint encoders, u from the 2DoF
// controller evaluated at the measured scheduling value, IK + kinematic compensation to the motor
// drivers. Controllers are the engine's discrete state space (PID, robust), a scheduled K(σ), F(σ)
// of fixed order (LPV), or open loop (K = 0, F = I).

#include "fdtune/engine/lti.h"
#include "fdtune/models/cylindrical_rig.h"

#include <Eigen/Core>

#include <array>
#include <atomic>
#include <functional>
#include <memory>
#include <optional>

namespace fdtune::models {

/// u = K (r − y) + F r_ahead, updated once per outer sample. r is the reference the feedback
/// compares with; r_ahead is the same reference N_a samples ahead (N_a = preview_horizon()).
class TrackingController {
 public:
  virtual ~TrackingController() = default;
  /// Zeroes the controller states.
  virtual void reset() = 0;
  /// r, r_ahead, y: [r; θ; h] (m, rad, m). Returns u (same units).
  virtual Eigen::Vector3d update(const Eigen::Vector3d& r, const Eigen::Vector3d& r_ahead, const Eigen::Vector3d& y) = 0;
  virtual int preview_horizon() const { return 0; }
};

/// K = 0, F = I: the reference goes straight to the inverse kinematics (the paper's "OL").
class OpenLoopController final : public TrackingController {
 public:
  void reset() override {}
  Eigen::Vector3d update(const Eigen::Vector3d&, const Eigen::Vector3d& r_ahead, const Eigen::Vector3d&) override { return r_ahead; }
};

/// K(σ), F(σ) as discrete state space of fixed orders evaluated at each sample (σ from the
/// measured y); the states carry over when σ changes (the eq.-29 realisation has a σ-independent
/// state). A fixed controller returns the same matrices for every y. F absent: F = I (static).
/// The law runs in deviations from the first reference r₀ (the FRFs are small-signal data and
/// the states start at zero): u = r₀ + K(σ)(r − y) + F(σ)(r_ahead − r₀).
class ScheduledController final : public TrackingController {
 public:
  using Schedule = std::function<StateSpace(const Eigen::Vector3d& y)>;
  /// feedback: 3 inputs (e), 3 outputs (u); feedforward: 3 inputs (r_ahead), 3 outputs; both
  /// discrete at `sample_time`; their orders must not change with y. preview_horizon ≥ 0 samples.
  ScheduledController(Schedule feedback, std::optional<Schedule> feedforward, double sample_time, int preview_horizon = 0);
  /// A time-invariant K and F (e.g. the PID K_c with F = I).
  static ScheduledController fixed(const StateSpace& feedback, std::optional<StateSpace> feedforward, int preview_horizon = 0);

  void reset() override;
  Eigen::Vector3d update(const Eigen::Vector3d& r, const Eigen::Vector3d& r_ahead, const Eigen::Vector3d& y) override;
  int preview_horizon() const override { return preview_; }

 private:
  Schedule feedback_;
  std::optional<Schedule> feedforward_;
  double sample_time_;
  int preview_;
  Eigen::VectorXd xk_, xf_;
  Eigen::Vector3d offset_ = Eigen::Vector3d::Zero();
  bool started_ = false;
};

/// One tracking run: per outer sample t the measured y_t, the command u_t and δ_t (eq. 41).
struct TrackingRun {
  Eigen::VectorXd time;       ///< s
  Eigen::Vector3d y0 = Eigen::Vector3d::Zero();  ///< y read before sample 0 (after the reset and the settling samples)
  Eigen::MatrixXd y, u;       ///< T × 3
  Eigen::MatrixXd reference;  ///< T × 3: the reference row y_t is compared with (row t + 1, the last repeated)
  Eigen::VectorXd deviation;  ///< δ, m
  double l2 = 0.0;            ///< √(Σ δ_t²), m (Table 1's norm up to the constant √Ts)
  double rms = 0.0, max = 0.0;///< m
  bool saturated = false;     ///< a driver hit its torque limit
  /// Per driver [r, θ, h], the longest episode at the torque limit (s; the settling samples included).
  std::array<double, 3> longest_saturation_s{};
  bool cancelled = false;
};

/// Runs the loop on `reference` (T × 3, [r, θ, h]): the rig is reset at reference row 0 and the
/// controller reset; at sample t the controller sees r = ref(t), r_ahead = ref(min(t + N_a, T − 1))
/// and the y measured at the end of sample t − 1. `progress(t, T)` is called every 1000 samples;
/// `cancel` stops the run early (marked cancelled). `settle_samples` ≥ 0 samples of reference
/// row 0 run first, unrecorded (the reference as if it began with that many more samples at rest,
/// the preview included): the rig's reset holds the motor angles, not the links under gravity, so
/// a run from the reset starts with the links' static deflection as an initial error that a loop
/// with integral action removes while it settles; after settling, every controller starts from its
/// own rest at the start pose.
TrackingRun run_tracking(CylindricalRig& rig, TrackingController& controller, const Eigen::MatrixXd& reference,
                         const std::function<void(Eigen::Index, Eigen::Index)>& progress = {},
                         const std::atomic<bool>* cancel = nullptr, Eigen::Index settle_samples = 0);

}  // namespace fdtune::models
