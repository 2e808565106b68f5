#pragma once
// Experiment procedures of the robotic-arm paper (Section 4, eq. 8-9) on any sampled plant:
// the operating-grid multisine campaign (one experiment per input direction around each point,
// several periods and realisations, transients discarded) and an independent stepped-sine
// measurement (steady-state response to one sinusoid at a time). They see the plant only through
// SampledPlant, so a simulated arm and, later, a replayed log of a real rig are interchangeable.

#include "fdtune/engine/frequency_response.h"
#include "fdtune/engine/frf_estimation.h"
#include "fdtune/models/cylindrical_rig.h"

#include <Eigen/Core>

#include <atomic>
#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <vector>

namespace fdtune::models {

/// A plant sampled at a fixed period: u (nu) held for one period, y (ny) measured at its end.
/// Experiments pair u_n with the y read at the START of period n (the end of period n − 1), as the
/// sampled control loop does (robotic-arm paper, Section 6: y is read, then u computed and applied),
/// so the FRF includes the loop's one-sample measurement delay and a design on it sees the plant the
/// controller will run on.
class SampledPlant {
 public:
  virtual ~SampledPlant() = default;
  virtual Eigen::Index inputs() const = 0;
  virtual Eigen::Index outputs() const = 0;
  /// s, > 0
  virtual double sample_time() const = 0;
  /// Brings the plant to rest with the constant input `u0` (nu) applied, e.g. an operating point.
  virtual void reset(const Eigen::VectorXd& u0) = 0;
  /// Applies u (nu) for one period and returns y (ny).
  virtual Eigen::VectorXd step(const Eigen::VectorXd& u) = 0;
  /// y (ny) as measured now (after reset(): at rest).
  virtual Eigen::VectorXd output() const = 0;
  /// Whether any actuator hit its limit since the last reset() (the experiment is then invalid).
  virtual bool saturated() const = 0;
};

/// The cylindrical rig (u, y = [r; θ; h]) as a SampledPlant.
class CylindricalRigPlant final : public SampledPlant {
 public:
  CylindricalRigPlant(const CylindricalArmParameters& parameters, const CylindricalRigOptions& options);
  Eigen::Index inputs() const override { return 3; }
  Eigen::Index outputs() const override { return 3; }
  double sample_time() const override;
  void reset(const Eigen::VectorXd& u0) override;
  Eigen::VectorXd step(const Eigen::VectorXd& u) override;
  Eigen::VectorXd output() const override;
  bool saturated() const override;
  CylindricalRig& rig() { return rig_; }

 private:
  CylindricalRig rig_;
};

/// Settings of one multisine measurement around an operating point.
struct MultisineExperimentOptions {
  Eigen::Index period_samples = 1000;   ///< N (even); bin l is ω_l = 2π·l/(N·Ts)
  Eigen::Index max_bin = 0;             ///< highest excited bin (0 = N/2 − 1); bins 1..max_bin
  Eigen::Index transient_periods = 1;   ///< discarded at the start of each experiment, ≥ 0
  Eigen::Index periods = 2;             ///< kept periods per experiment, ≥ 1
  Eigen::Index realisations = 2;        ///< random-phase realisations M, ≥ 1 (M ≥ 2 or periods ≥ 2 for a variance)
  double gamma = 0.0;                   ///< amplitude law (β/k)^γ of eq. 8, ≥ 0
  Eigen::VectorXd peak;                 ///< nu; peak |u − u0| per input (signal units), > 0
  /// If a run saturates the actuators, the peak is multiplied by this (0 < f < 1) and the run is
  /// repeated, at most `max_retries` times.
  double saturation_backoff = 0.5;
  int max_retries = 4;
  std::uint32_t seed = 1;               ///< seeds the phases (std::mt19937)
  /// Polled every 100 samples: when set, the measurement stops (MultisineMeasurement::cancelled).
  const std::atomic<bool>* cancel = nullptr;
};

/// A multisine FRF at one point and the peaks actually used (after any saturation back-off).
struct MultisineMeasurement {
  FrfEstimate estimate;
  Eigen::VectorXd peak_used;   ///< nu
  bool saturated = false;      ///< true if the last attempt still saturated
  bool cancelled = false;      ///< options.cancel stopped it (no estimate)
};

/// Checks the settings for a plant with `inputs` inputs (peak: `inputs` entries); throws
/// std::invalid_argument naming the option. measure_multisine runs it first.
void validate(const MultisineExperimentOptions& options, Eigen::Index inputs);

/// Measures the FRF around u0: for every realisation m and input e, an arm multisine (eq. 8,
/// phases from `seed`) scaled to peak(e) is added to u0(e) while the other inputs stay at u0,
/// and the FRF is estimated by estimate_frf (eq. 9, averaging, sample variance).
/// Throws std::invalid_argument naming the option.
MultisineMeasurement measure_multisine(SampledPlant& plant, const Eigen::VectorXd& u0,
                                       const MultisineExperimentOptions& options);

/// One operating point of a campaign: its name, scheduling values and the plant input there.
struct CampaignPoint {
  OperatingPoint point;
  Eigen::VectorXd u0;
};

/// The paper's default grid: 15 points on a regular {r, h} grid at θ = 0, r ∈ {0.15, 0.25, 0.35,
/// 0.45, 0.55} m × h ∈ {l1 − 0.1, l1, l1 + 0.1} m; u0 = [r; 0; h], scheduling {r, h}.
std::vector<CampaignPoint> default_cylindrical_grid(double shoulder_height);

/// Runs measure_multisine at every point (seed + point index) and assembles the fdtune.frf/1 set.
/// `progress(done, total)` is called after each point (may be empty). When options.cancel stops
/// it, the returned set has no operating points.
FrequencyResponseSet measure_campaign(SampledPlant& plant, const std::vector<CampaignPoint>& points,
                                      const MultisineExperimentOptions& options,
                                      const std::vector<std::string>& inputs, const std::vector<std::string>& outputs,
                                      const std::function<void(std::size_t, std::size_t)>& progress = {});

/// Settings of a stepped-sine measurement.
struct SteppedSineOptions {
  Eigen::Index period_samples = 1000;  ///< window N; each test frequency is a bin l of it (leakage-free)
  Eigen::Index transient_periods = 2;  ///< windows discarded per sinusoid, ≥ 0
  Eigen::Index periods = 1;            ///< windows averaged, ≥ 1
  Eigen::VectorXd amplitude;           ///< nu; sinusoid amplitude per input (signal units), > 0
};

/// Steady-state response to u = u0 + a_e·cos(ω_l·n·Ts) on input e, one sinusoid and one input at a
/// time: column e of G(ω_l) = Y_l / U_l from the DFT at bin l. Returns ny×nu per bin, at
/// z = exp(jω_l·Ts) like estimate_frf. `saturated` (if given) reports any actuator saturation.
std::vector<Eigen::MatrixXcd> measure_stepped_sine(SampledPlant& plant, const Eigen::VectorXd& u0,
                                                   const std::vector<Eigen::Index>& bins,
                                                   const SteppedSineOptions& options, bool* saturated = nullptr);

}  // namespace fdtune::models
