#pragma once
// Gray-box identification of the flexible parameters of an elastic-joint robot from its measured
// FRF (elastic-joint paper, Section III-B, eq. 15-16).
//
// The model is the system Σ of the paper (eq. 5-6): the arm of eq. 1-2 under the rigid
// linearising inner loop τ = M̂(θ)u + Ĥ(θ, θ̇) (eq. 4), linearised at a rest point
// (q0, θ0 = q0 + K⁻¹τ_G(q0), zero rates) and sampled at the outer loop's period. Its input is the
// acceleration command u (rad/s², one per joint), its output the motor angles θ (rad). The rigid
// part (link inertia, gravity stiffness, motor inertia, inner-loop gains) is fixed; the flexible
// part (stiffness K, link-side viscous friction F_v, motor-side viscous friction F_vm, all
// diagonal) is what the fit estimates.

#include "fdtune/engine/frequency_response.h"
#include "fdtune/engine/lti.h"
#include "fdtune/engine/types.h"

#include <string>
#include <vector>

namespace fdtune::identification {

/// How the inner loop's torque reaches the arm.
enum class InnerLoopSampling {
  Sampled,     ///< τ computed from θ at the start of each sample and held for Ts (the paper's 4 ms loop)
  Continuous,  ///< τ follows θ continuously; only u is held over each sample
};

/// The rigid, fixed part of the linearised system Σ at one rest point, n joints.
/// Linearised dynamics (δ = deviation from the rest point):
///   M_L δq̈ + G_q δq + F_v δq̇ + K (δq − δθ) = 0
///   J δθ̈ + F_vm δθ̇ + K (δθ − δq) = δτ,   δτ = M̂ δu + K_θ δθ
/// Sampled at `sample_time` with u_k held over sample k and paired with θ_k measured at its start
/// (so G(z) = C (zI − A)⁻¹ B, strictly proper).
struct ElasticJointLinearModel {
  MatrixXd link_inertia;       ///< M_L(q0), n×n, kg·m², symmetric positive definite
  MatrixXd gravity_stiffness;  ///< G_q = ∂τ_G/∂q at q0, n×n, N·m/rad
  VectorXd motor_inertia;      ///< J (diagonal), n, kg·m², > 0
  MatrixXd command_gain;       ///< M̂(θ0), n×n, kg·m² (torque per rad/s² of u)
  MatrixXd inner_stiffness;    ///< K_θ = ∂(M̂(θ)u0 + τ̂_G(θ))/∂θ at θ0, n×n, N·m/rad
  double sample_time = 0.0;    ///< Ts, s, > 0
  InnerLoopSampling inner_loop = InnerLoopSampling::Sampled;

  Eigen::Index joints() const { return motor_inertia.size(); }
  /// Throws std::invalid_argument naming the member ("link_inertia: must be n×n ...").
  void validate() const;
};

/// The identified parameters: diagonals of K, F_v, F_vm, one entry per joint.
struct FlexibleParameters {
  VectorXd stiffness;       ///< K, N·m/rad, > 0
  VectorXd joint_friction;  ///< F_v, N·m·s/rad, > 0 (the fit works on logarithms)
  VectorXd motor_friction;  ///< F_vm, N·m·s/rad, > 0

  /// Throws std::invalid_argument naming `field`.member[i] unless every entry is finite and > 0
  /// and there are `joints` of each.
  void validate(Eigen::Index joints, const std::string& field = "parameters") const;
};

/// The discrete system Σ (u → θ): 4n states [δq; δθ; δq̇; δθ̇], n inputs, n outputs, D = 0.
StateSpace elastic_joint_system(const ElasticJointLinearModel& model, const FlexibleParameters& parameters);

/// Response of elastic_joint_system on `frequencies` (rad/s, ≤ π/Ts), n×n per frequency, at
/// z = exp(jω·Ts) like the measured FRFs.
std::vector<MatrixXcd> elastic_joint_response(const ElasticJointLinearModel& model, const FlexibleParameters& parameters,
                                              const VectorXd& frequencies);

/// One measured FRF to fit with the rigid model of its rest point.
struct GrayBoxData {
  ElasticJointLinearModel model;
  VectorXd frequencies;             ///< rad/s, nf
  std::vector<MatrixXcd> response;  ///< nf entries, n×n: the nonparametric Ĝ(ω_k)
  std::vector<MatrixXd> variance;   ///< nf entries n×n (σ̂², eq. 14), or empty (then weights 1)
};

/// W_k,ij of eq. 16 (per entry and frequency).
enum class GrayBoxWeighting {
  InverseStandardDeviation,  ///< 1/σ̂ (the paper's choice)
  InverseLogVariance,        ///< |Ĝ|²/σ̂², the inverse variance of log|Ĝ| to first order
  Uniform,                   ///< 1 (also used when no variance is given)
};

struct GrayBoxFitOptions {
  GrayBoxWeighting weighting = GrayBoxWeighting::InverseStandardDeviation;
  bool off_diagonal = true;      ///< false: fit the diagonal entries G_ii only
  int max_iterations = 200;      ///< Levenberg-Marquardt iterations, ≥ 1
  double step_tolerance = 1e-12; ///< stop when the log-parameter step's ∞-norm is below this, > 0
};

enum class GrayBoxFitStatus {
  Converged,      ///< the step fell below step_tolerance
  MaxIterations,  ///< max_iterations reached (the best parameters so far are returned)
  Stalled,        ///< no step decreased the cost any more (at a minimum to rounding)
};

struct GrayBoxFitResult {
  FlexibleParameters parameters;  ///< the minimiser of eq. 16
  GrayBoxFitStatus status = GrayBoxFitStatus::MaxIterations;
  double initial_cost = 0.0;      ///< V_cost (eq. 16) at the initial parameters
  double cost = 0.0;              ///< V_cost at the result
  int iterations = 0;
  std::size_t residuals = 0;      ///< number of weighted terms in V_cost
};

/// Weighted logarithmic least squares on the magnitudes (eq. 15-16):
///   V = Σ_data Σ_k Σ_ij W_k,ij (log|G_ij(ω_k; p)| − log|Ĝ_ij(ω_k)|)²
/// over p = (K, F_v, F_vm) shared by all `data` (one point: the paper's fit at the nominal
/// configuration), by Levenberg-Marquardt on log p starting from `initial`. Entries with
/// |Ĝ_ij| = 0 or zero variance are skipped. Throws std::invalid_argument for inconsistent data
/// ("data[d].response[k]: ...") or options.
GrayBoxFitResult fit_flexible_parameters(const std::vector<GrayBoxData>& data, const FlexibleParameters& initial,
                                         const GrayBoxFitOptions& options = {});

std::string to_string(GrayBoxFitStatus status);

}  // namespace fdtune::identification
