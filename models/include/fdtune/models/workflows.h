#pragma once
// The rig workflows of `fdtune measure`, `fdtune simulate` and `fdtune reproduce`, shared with the
// server's jobs: the standard rig and campaign multisine, the operating-grid campaign from a JSON
// description, kinematic calibration with its compensation, the campaign and the Hilbert tracking
// run with progress and cancellation, a designed K(σ), F(σ) (or a fdtune.design/1 document) as the
// loop's controller, and the fdtune.run/1 document of a run.
//
// JSON errors name the field as a JSON pointer below the `pointer` argument
// ("/grid/points/2/r_m: expected a number").

#include "fdtune/engine/frequency_response.h"
#include "fdtune/engine/kinematic_error.h"
#include "fdtune/engine/synthesis/design.h"
#include "fdtune/models/control_loop.h"
#include "fdtune/models/cylindrical_arm.h"
#include "fdtune/models/experiment.h"
#include "fdtune/models/hilbert_reference.h"
#include "fdtune/models/kinematic_compensation.h"

#include <nlohmann/json.hpp>

#include <array>
#include <atomic>
#include <cstdint>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <vector>

namespace fdtune::models {

/// The rig every workflow runs: default driver gains, one RK4 step per driver tick, the compiled
/// (Simbody-validated) dynamics.
CylindricalRigOptions standard_rig_options(const CylindricalArmParameters& parameters);

/// Channel names of the rig's FRF sets: inputs u_r, u_theta, u_h and outputs r, theta, h (m, rad, m).
const std::vector<std::string>& rig_inputs();
const std::vector<std::string>& rig_outputs();

/// Operating points and multisine of a campaign.
struct CampaignPlan {
  std::vector<CampaignPoint> points;
  MultisineExperimentOptions multisine;
};

/// The campaign's multisine: period 1000 samples (1 s, bins every 2π rad/s) on bins 1..N/2 − 1 (up
/// to next to Nyquist), 1 transient + 2 kept periods, 2 realisations, peaks
/// [1e-4 m, 2e-4 rad, 1e-4 m], the given seed.
MultisineExperimentOptions campaign_multisine(std::uint32_t seed = 1);

/// The paper's campaign: default_cylindrical_grid(l1) with campaign_multisine(1).
CampaignPlan default_campaign(const CylindricalArmParameters& parameters);

/// Operating points from [{"name"?, "r_m", "theta_rad"?, "h_m"}, ...] (non-empty; default names
/// p1, p2, ...; scheduling {r, theta, h}; u0 = [r; θ; h]).
std::vector<CampaignPoint> parse_campaign_points(const nlohmann::json& list, const std::string& pointer);

/// Overrides the multisine settings named in {"period_samples", "max_bin", "transient_periods",
/// "periods", "realisations", "seed", "gamma", "peak": [r_m, theta_rad, h_m]}; others are rejected.
void apply_multisine(const nlohmann::json& settings, MultisineExperimentOptions& multisine, const std::string& pointer);

/// A grid description {"schema"?, "points"?, "multisine"?} (the body of a fdtune.grid/1 file):
/// replaces the points and overrides the multisine settings it names. Keys starting with "_" are
/// comments; other unknown keys are rejected.
void apply_grid(const nlohmann::json& grid, CampaignPlan& plan, const std::string& pointer);

/// The grid description of a plan ({"points": [...], "multisine": {...}}): apply_grid reads it back.
nlohmann::json campaign_json(const CampaignPlan& plan);

/// Progress of a workflow: fraction done in [0, 1] (of its simulated time) and a stage text.
using WorkflowProgress = std::function<void(double fraction, const std::string& stage)>;

/// Calibrates the kinematic error (the three slow sweeps, eq. 5-7) and installs φ(v) = −ε̂(v) on
/// `rig`; when options.cancel stops the sweeps, the fit is returned and nothing is installed.
std::array<KinematicErrorModel, 3> calibrate_and_compensate(CylindricalRig& rig, const KinematicCalibrationOptions& options = {});

/// Kinematic calibration before a campaign or a run: calibrate_and_compensate on the workflow's rig.
struct CalibrationStep {
  bool enabled = true;
  /// Called with the fitted models once the compensation is installed (may be empty).
  std::function<void(const std::array<KinematicErrorModel, 3>&)> fitted;
};

struct CampaignRunOptions {
  CalibrationStep calibration;
  WorkflowProgress progress;                  ///< after each calibration sweep and each point
  const std::atomic<bool>* cancel = nullptr;  ///< stops within one 100-sample chunk
};

struct CampaignRunResult {
  FrequencyResponseSet frf;                   ///< no operating points when cancelled
  bool cancelled = false;
};

/// The campaign of `fdtune measure` on the simulated cylindrical arm (standard rig): calibration
/// if enabled, then measure_campaign over `plan` (channels rig_inputs() → rig_outputs()).
/// The multisine settings and the points' reach are checked first (errors "points[k]: ...", the
/// option's name), so that a run cancelled from the start only validates.
CampaignRunResult run_campaign(const CylindricalArmParameters& parameters, const CampaignPlan& plan, const CampaignRunOptions& options);

/// Index of a scheduling variable in y = [r; θ; h] ("r", "theta", "h"); throws
/// std::invalid_argument naming `field` otherwise.
Eigen::Index scheduling_index(const std::string& variable, const std::string& field);

/// K(σ) = feedback, F(σ) = feedforward (absent: F = I) as the loop's controller, σ the measured
/// output the feedback's scheduling variable names (r, theta or h; a fixed pair: σ = 0 always),
/// with `preview_horizon` samples of preview. Errors name "/feedback/scheduling/variable".
std::unique_ptr<ScheduledController> lpv_controller(const synthesis::LpvFactors& feedback,
                                                    const std::optional<synthesis::LpvFactors>& feedforward, int preview_horizon);

/// lpv_controller of a fdtune.design/1 document (its feedback, feedforward and preview horizon).
/// Errors name "/feedback" (no controller) or "/feedback/scheduling/variable".
std::unique_ptr<TrackingController> design_tracking_controller(const nlohmann::json& design);

struct TrackingRunOptions {
  HilbertReferenceOptions reference;
  CalibrationStep calibration;
  WorkflowProgress progress;                  ///< every 1000 samples
  const std::atomic<bool>* cancel = nullptr;
};

struct TrackingRunResult {
  HilbertReference reference;
  TrackingRun run;                            ///< run.cancelled when stopped early
  double sample_time = 0;                     ///< s, the rig's outer period
  double wall_time_s = 0;                     ///< of the tracking run (not the calibration)
};

/// The run of `fdtune simulate`: the Hilbert reference, the standard rig calibrated if enabled,
/// run_tracking of `controller`. A cancelled calibration returns an empty, cancelled run.
TrackingRunResult run_hilbert_tracking(const CylindricalArmParameters& parameters, TrackingController& controller,
                                       const TrackingRunOptions& options);

/// The fdtune.run/1 document: controller label, reference {kind, order, max_speed_m_per_s,
/// duration_s}, sample_time, kinematic_compensation, deviation {l2_m, rms_m, max_m}, saturated,
/// longest_saturation_s (per driver), cancelled, and per sample time_s, reference_rthetah, y_rthetah, u_rthetah, deviation_m.
nlohmann::json tracking_run_json(const TrackingRunResult& result, const std::string& controller, const TrackingRunOptions& options);
/// The same samples as CSV (time_s, r_ref_m, theta_ref_rad, h_ref_m, r_m, theta_rad, h_m, u_r_m,
/// u_theta_rad, u_h_m, deviation_m).
std::string tracking_run_csv(const TrackingRun& run);

}  // namespace fdtune::models
