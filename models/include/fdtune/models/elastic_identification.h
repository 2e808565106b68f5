#pragma once
// Closed-loop frequency-domain identification of the elastic two-link arm (elastic-joint paper,
// Section III): the arm under the rigid linearising inner loop (eq. 4) held by a PD controller
// F_ident, excited per joint by odd random-phase multisines whose reference spectrum is designed
// from G_ident and F_ident (eq. 7-10), in several configurations; the FRF u → θ with its sample
// variance (eq. 11-14); the linearised gray-box model of each configuration for the fit of K, F_v,
// F_vm (eq. 15-16); and the additive uncertainty around the nominal configuration (Section III-D).
//
// Estimator: joint input-output. The FRF is Ĝ = Ȳ·Ū⁻¹ from the period-averaged DFTs of the
// plant input u (reference plus feedback, as applied) and the motor angles θ. Because r is
// periodic and the same in every period, Ȳ and Ū are the r-synchronous parts of θ and u, so
// Ȳ·Ū⁻¹ = (S_θr)(S_ur)⁻¹ = G: noise that enters u through the feedback averages out instead of
// biasing the estimate (as it would in a direct, non-periodic errors-in-variables fit), and unlike
// the indirect estimator (G from the closed loop S_θr and the known F_ident) it needs no model of
// the controller, so a PD with its discretisation, the hold command or the torque limits do not
// enter the result.

#include "fdtune/engine/frequency_response.h"
#include "fdtune/engine/identification/elastic_joint.h"
#include "fdtune/engine/identification/uncertainty.h"
#include "fdtune/models/elastic_arm.h"
#include "fdtune/models/elastic_arm_plant.h"
#include "fdtune/models/experiment.h"

#include <Eigen/Core>
#include <nlohmann/json.hpp>

#include <atomic>
#include <cstdint>
#include <functional>
#include <optional>
#include <numbers>
#include <string>
#include <vector>

namespace fdtune::models {

/// F_ident(s) = K_p + K_d s per joint on the motor angles, sampled as
/// u_n = u_hold + r_n − K_p (θ_n − θ0) − K_d (θ_n − θ_{n−1})/Ts.
struct PdGains {
  /// 1/s² (rad/s² per rad). The uncompensated motor friction makes each joint about
  /// 1/(s(s + F_vm/M)) with F_vm/M ≈ 22-28 rad/s at low frequency; these gains put the slowest
  /// closed-loop pole near −4.6 rad/s (transients die within a fraction of a period) and the
  /// crossover near 2 Hz, below the first elastic mode.
  Vector2 kp{150.0, 150.0};
  Vector2 kd{15.0, 15.0};  ///< 1/s
};

/// The paper's G_ident(s) = ω_r²/ω_a² · (s² + 2ξω_a s + ω_a²)/(s²(s² + 2ξω_r s + ω_r²)) of one joint.
struct IdentificationPrior {
  double antiresonance = 0.0;  ///< ω_a, rad/s, > 0
  double resonance = 0.0;      ///< ω_r, rad/s, > 0
  double damping = 0.05;       ///< ξ, > 0
};

/// The arm under the inner loop (ElasticArmPlant) with F_ident closed around it, as a SampledPlant:
/// reset(u0) takes the configuration q0 (2, rad) and puts the arm at rest there; step(r) applies
/// the reference r (2, rad/s²) with the PD feedback and returns θ (2, rad). command(r) is the u the
/// arm receives, which the identification records. (reset()'s argument is the configuration, not
/// an input level; and measure_multisine on this plant would record r and so estimate the closed
/// loop r → θ: identify_elastic_arm records u to estimate G.)
class ElasticArmClosedLoop final : public SampledPlant {
 public:
  ElasticArmClosedLoop(const ElasticArmParameters& plant, const ElasticArmParameters& rigid_model,
                       const ElasticArmPlantOptions& options, const PdGains& gains);
  Eigen::Index inputs() const override { return 2; }
  Eigen::Index outputs() const override { return 2; }
  double sample_time() const override { return plant_.sample_time(); }
  void reset(const Eigen::VectorXd& q0) override;
  Eigen::VectorXd step(const Eigen::VectorXd& r) override;
  Eigen::VectorXd output() const override { return theta_; }
  bool saturated() const override { return saturated_; }

  /// u (2, rad/s²) that step() will apply for reference r given the current output.
  Eigen::VectorXd command(const Eigen::VectorXd& r) const;
  /// θ0 (2, rad), measured at the last reset().
  const Eigen::VectorXd& rest_output() const { return theta0_; }
  /// u_hold (2, rad/s²) of the last reset(): the command that keeps the arm at rest.
  Eigen::VectorXd hold_command() const { return plant_.hold_command(); }
  const ElasticArmPlant& plant() const { return plant_; }

 private:
  ElasticArmPlant plant_;
  PdGains gains_;
  Eigen::VectorXd theta0_, theta_, theta_prev_;
  bool saturated_ = false;
};

/// The paper's seven configurations (q1, q2), rad, nominal first: (0, 0), (±π/2, 0), (0, ±π/2),
/// (−π/2, π/2), (π/2, −π/2) — every joint at its extremes and centre; the last two keep the
/// forearm horizontal with the shoulder at its extremes. (The paper names the values, not the
/// pairs.)
std::vector<Vector2> paper_configurations();
/// Operating-point names of configurations: "q1=<v>,q2=<v>" with v in rad to 4 decimals.
std::string configuration_name(const Vector2& q);

/// Settings of the campaign (defaults: the paper's Section III-C).
struct ElasticIdentificationOptions {
  std::vector<Vector2> configurations = paper_configurations();  ///< (q1, q2), rad; non-empty, distinct
  Eigen::Index period_samples = 4096;  ///< N_p, even
  Eigen::Index transient_periods = 1;  ///< discarded at the start of each experiment, ≥ 0
  Eigen::Index periods = 1;            ///< kept periods per experiment, ≥ 1
  Eigen::Index realisations = 6;       ///< per joint, ≥ 2 (the variance of eq. 14 runs over them)
  double min_frequency_hz = 0.5;       ///< excited band (odd bins only), Hz
  double max_frequency_hz = 50.0;      ///< < 1/(2 Ts)
  Vector2 reference_peak{20.0, 20.0};  ///< peak |r_e| of the multisine on joint e, rad/s², > 0
  PdGains gains;
  /// G_ident per joint for eq. 10: preliminary knowledge of the modes. Defaults: anti-resonances
  /// from the one-joint estimate sqrt(K/M_L,ii) with the model file's values at q = 0 (4.5 Hz,
  /// 13 Hz), resonances at the coupled modes of the linearised arm there (5.9 Hz, 28 Hz).
  std::array<IdentificationPrior, 2> prior{IdentificationPrior{2 * std::numbers::pi * 4.5, 2 * std::numbers::pi * 5.9, 0.1},
                                           IdentificationPrior{2 * std::numbers::pi * 13.0, 2 * std::numbers::pi * 28.0, 0.1}};
  /// Desired plant-input spectrum Φ_u(ω) (ω in rad/s, relative units; the multisine is scaled to
  /// reference_peak afterwards). Empty: flat.
  std::function<double(double)> input_spectrum;
  /// Ts, encoder quantisation, inner loop, RK4 step (here 1 ms = Ts/4: the highest mode, near
  /// 30 Hz, has ω·h ≈ 0.2, where classical RK4's error is ~1e-6 per step).
  ElasticArmPlantOptions plant = default_plant();
  std::uint32_t seed = 1;              ///< phases of realisation m on joint e: std::mt19937(seed + 2m + e)
  /// Called after each configuration with (done, total) (may be empty).
  std::function<void(std::size_t, std::size_t)> progress;
  const std::atomic<bool>* cancel = nullptr;  ///< polled every 100 samples

  /// Throws std::invalid_argument naming the option.
  void validate() const;
  /// The plant options above: ElasticArmPlantOptions with a 1 ms RK4 step.
  static ElasticArmPlantOptions default_plant() {
    ElasticArmPlantOptions p;
    p.simulation.step = 1e-3;
    return p;
  }
};

/// The result: one operating point per configuration (scheduling q1, q2 in rad; channels u_1,
/// u_2 in rad/s² → theta_1, theta_2 in rad; response at z = exp(jωTs)) with the variance of
/// eq. 14, and the linearised model of each configuration for the gray-box fit.
struct ElasticIdentification {
  FrequencyResponseSet frf;  ///< no operating points when cancelled
  std::vector<identification::ElasticJointLinearModel> models;  ///< per configuration (rigid_model's parameters)
  bool saturated = false;    ///< a torque limit was reached in some experiment
  bool cancelled = false;
  double max_excursion = 0.0;  ///< max |θ − θ0| over all experiments, rad
};

/// Runs the campaign on `plant` under the inner loop built from `rigid_model`.
ElasticIdentification identify_elastic_arm(const ElasticArmParameters& plant, const ElasticArmParameters& rigid_model,
                                           const ElasticIdentificationOptions& options);

/// The linearised system Σ of the arm at configuration q0 for the gray-box fit: the rigid part from
/// `rigid_model` (M_L(q0), ∂τ_G/∂q, J; M̂ and K_θ at θ0 with the hold command u0), sampled at `ts`
/// with `inner_loop` (Continuous or Sampled). θ0 is the measured rest output and u0 the command
/// that holds it (both 2 entries).
identification::ElasticJointLinearModel elastic_linear_model(const ElasticArmParameters& rigid_model, const Vector2& q0,
                                                             const Vector2& theta0, const Vector2& u0, double ts,
                                                             InnerLoop inner_loop);

/// K, F_v, F_vm of `p` (the simulator's true values, or a starting guess).
identification::FlexibleParameters flexible_parameters(const ElasticArmParameters& p);

/// The gray-box fit (eq. 15-16) at the operating point `point` of `id` (the paper: the nominal
/// configuration, index 0 of the default campaign), weights from the estimated variance.
identification::GrayBoxFitResult fit_elastic_arm(const ElasticIdentification& id, std::size_t point,
                                                 const identification::FlexibleParameters& initial,
                                                 const identification::GrayBoxFitOptions& options = {});

/// Settings for a run of seconds: configurations (0, 0), (π/2, 0), (0, −π/2); N_p = 1024 (bins
/// every 0.24 Hz); 2 realisations; otherwise the defaults.
ElasticIdentificationOptions quick_identification_options();

/// A start for the fit from the prior knowledge only: K_i = M_L,ii(q0)·ω_a,i² (the one-joint
/// anti-resonance), F_v,i = 1 and F_vm,i = 10 N·m·s/rad.
identification::FlexibleParameters initial_flexible_parameters(const identification::ElasticJointLinearModel& model,
                                                               const std::array<IdentificationPrior, 2>& prior);

/// Section III end to end: the campaign, the gray-box fit at the nominal configuration, Δ_G
/// around it and W_Δ per joint (diagonal entries).
struct ElasticIdentificationSummary {
  ElasticIdentification identification;
  std::size_t nominal = 0;                    ///< index of the configuration q = (0, 0)
  identification::FlexibleParameters initial; ///< the fit's start
  identification::FlexibleParameters truth;   ///< the simulated plant's K, F_v, F_vm
  identification::GrayBoxFitResult fit;
  /// Δ_G and W_Δ of joints 1, 2; absent with a single configuration.
  std::optional<identification::AdditiveUncertainty> uncertainty;
  std::vector<identification::UncertaintyWeight> weights;
};

/// Runs identify_elastic_arm, fit_elastic_arm at the configuration (0, 0) (which must be one of
/// options.configurations) from initial_flexible_parameters, and, with two or more
/// configurations, Δ_G = max_i |G0 − Ĝ_i| with G0 the fitted model at (0, 0) and i over every
/// configuration (the paper's definition) and fit_uncertainty_weight of `weight_order` per joint.
/// A cancelled campaign returns the summary with identification.cancelled and nothing fitted.
ElasticIdentificationSummary identify_and_fit_elastic_arm(const ElasticArmParameters& plant, const ElasticArmParameters& rigid_model,
                                                          const ElasticIdentificationOptions& options, int weight_order = 4,
                                                          const identification::GrayBoxFitOptions& fit_options = {});

/// The summary as JSON (schema "fdtune.elastic_identification/1"): campaign settings, the fit's
/// status and the table of fitted against true values with relative errors, and per joint Δ_G on
/// the grid and W_Δ (numerator, denominator, poles, zeros, |W_Δ|/Δ_G range).
nlohmann::json elastic_identification_json(const ElasticIdentificationSummary& summary, const ElasticIdentificationOptions& options);

}  // namespace fdtune::models
