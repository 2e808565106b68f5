#include "fdtune/models/workflows.h"

#include "fdtune/engine/codecs.h"
#include "fdtune/engine/synthesis/design_json.h"
#include "fdtune/engine/types.h"

#include <chrono>
#include <cmath>
#include <cstdio>
#include <optional>

namespace fdtune::models {
namespace {

using nlohmann::json;

bool is_set(const std::atomic<bool>* flag) { return flag != nullptr && flag->load(std::memory_order_relaxed); }

double number_at(const json& object, const std::string& key, const std::string& pointer, double fallback) {
  if (!object.contains(key)) return fallback;
  if (!object.at(key).is_number()) throw_invalid(pointer + "/" + key, "expected a number");
  const double v = object.at(key).get<double>();
  if (!std::isfinite(v)) throw_invalid(pointer + "/" + key, "expected a finite number");
  return v;
}

void reject_unknown(const json& object, const std::vector<std::string>& known, const std::string& pointer) {
  for (const auto& [key, value] : object.items()) {
    if (key.rfind('_', 0) == 0) continue;
    bool ok = false;
    for (const auto& k : known) ok = ok || k == key;
    if (!ok) throw_invalid(pointer + "/" + key, "unknown key");
  }
}

/// Simulated seconds of the calibration sweeps (ramp over the span plus the two dwells).
double calibration_seconds(const KinematicCalibrationOptions& o) {
  return o.span.sum() / o.link_speed + 6 * o.dwell;
}

/// Simulated seconds of one campaign point (every realisation and input direction).
double point_seconds(const MultisineExperimentOptions& m, double sample_time) {
  return static_cast<double>(m.realisations * 3 * (m.transient_periods + m.periods) * m.period_samples) * sample_time;
}

/// Runs the calibration on `rig`; reports fractions [0, share] of the workflow. False if cancelled.
bool calibrate(CylindricalRig& rig, const CalibrationStep& step, const WorkflowProgress& progress, double share,
               const std::atomic<bool>* cancel) {
  KinematicCalibrationOptions o;
  o.cancel = cancel;
  o.progress = [&](int joints) {
    if (progress) progress(share * joints / 3.0, "kinematic calibration: joint " + std::to_string(joints) + "/3 swept");
  };
  if (progress) progress(0.0, "kinematic calibration: sweeping 3 joints");
  const std::array<KinematicErrorModel, 3> fit = calibrate_and_compensate(rig, o);
  if (is_set(cancel)) return false;
  if (step.fitted) step.fitted(fit);
  return true;
}

}  // namespace

CylindricalRigOptions standard_rig_options(const CylindricalArmParameters& p) {
  CylindricalRigOptions o;
  o.gains = default_driver_gains(p);
  o.simulation.fixed_step = o.outer_sample_time / o.driver_ticks_per_sample;  // one RK4 step per driver tick
  o.simulation.dynamics = CylindricalArmSimulation::Dynamics::Compiled;      // Simbody-validated, ~20x faster
  return o;
}

const std::vector<std::string>& rig_inputs() {
  static const std::vector<std::string> names = {"u_r", "u_theta", "u_h"};
  return names;
}

const std::vector<std::string>& rig_outputs() {
  static const std::vector<std::string> names = {"r", "theta", "h"};
  return names;
}

MultisineExperimentOptions campaign_multisine(std::uint32_t seed) {
  MultisineExperimentOptions ms;
  ms.period_samples = 1000;  // 1 s: bins every 2π rad/s
  ms.max_bin = 0;            // bins 1..N/2 − 1: up to 3135 rad/s, next to Nyquist (3142 rad/s), so
                             // that a Nyquist count on the measured FRF sees the whole contour
  ms.transient_periods = 1;
  ms.periods = 2;
  ms.realisations = 2;
  ms.peak = Eigen::Vector3d(1e-4, 2e-4, 1e-4);  // m, rad, m
  ms.seed = seed;
  return ms;
}

CampaignPlan default_campaign(const CylindricalArmParameters& parameters) {
  CampaignPlan plan;
  plan.points = default_cylindrical_grid(parameters.l1);
  plan.multisine = campaign_multisine(1);
  return plan;
}

std::array<KinematicErrorModel, 3> calibrate_and_compensate(CylindricalRig& rig, const KinematicCalibrationOptions& options) {
  const std::array<KinematicErrorModel, 3> fit = calibrate_kinematic_error(rig, options);
  if (!is_set(options.cancel)) rig.set_compensation(kinematic_compensation(fit));
  return fit;
}

std::vector<CampaignPoint> parse_campaign_points(const json& list, const std::string& pointer) {
  if (!list.is_array() || list.empty()) throw_invalid(pointer, "expected a non-empty array of points");
  std::vector<CampaignPoint> points;
  for (std::size_t i = 0; i < list.size(); ++i) {
    const std::string at = pointer + "/" + std::to_string(i);
    const json& p = list[i];
    if (!p.is_object() || !p.contains("r_m") || !p.contains("h_m"))
      throw_invalid(at, "expected {\"name\", \"r_m\", \"theta_rad\", \"h_m\"}");
    reject_unknown(p, {"name", "r_m", "theta_rad", "h_m"}, at);
    if (p.contains("name") && (!p.at("name").is_string() || p.at("name").get<std::string>().empty()))
      throw_invalid(at + "/name", "expected a non-empty string");
    CampaignPoint c;
    const double r = number_at(p, "r_m", at, 0), th = number_at(p, "theta_rad", at, 0), h = number_at(p, "h_m", at, 0);
    c.point.name = p.value("name", std::string("p").append(std::to_string(i + 1)));
    c.point.scheduling = {{"r", r}, {"theta", th}, {"h", h}};
    c.u0 = Eigen::Vector3d(r, th, h);
    points.push_back(c);
  }
  return points;
}

void apply_multisine(const json& m, MultisineExperimentOptions& ms, const std::string& pointer) {
  if (!m.is_object()) throw_invalid(pointer, "expected an object");
  reject_unknown(m, {"period_samples", "max_bin", "transient_periods", "periods", "realisations", "seed", "gamma", "peak"}, pointer);
  auto count = [&](const std::string& key, Eigen::Index fallback) {
    const double v = number_at(m, key, pointer, static_cast<double>(fallback));
    if (v != std::floor(v) || v < 0 || v > 1e7) throw_invalid(pointer + "/" + key, "expected a non-negative integer");
    return static_cast<Eigen::Index>(v);
  };
  ms.period_samples = count("period_samples", ms.period_samples);
  ms.max_bin = count("max_bin", ms.max_bin);
  ms.transient_periods = count("transient_periods", ms.transient_periods);
  ms.periods = count("periods", ms.periods);
  ms.realisations = count("realisations", ms.realisations);
  ms.seed = static_cast<std::uint32_t>(count("seed", ms.seed));
  ms.gamma = number_at(m, "gamma", pointer, ms.gamma);
  if (m.contains("peak")) {
    const json& pk = m.at("peak");
    if (!pk.is_array() || pk.size() != 3) throw_invalid(pointer + "/peak", "expected [r_m, theta_rad, h_m]");
    ms.peak.resize(3);
    for (std::size_t i = 0; i < 3; ++i) {
      if (!pk[i].is_number()) throw_invalid(pointer + "/peak/" + std::to_string(i), "expected a number");
      ms.peak[static_cast<Eigen::Index>(i)] = pk[i].get<double>();
    }
  }
}

void apply_grid(const json& grid, CampaignPlan& plan, const std::string& pointer) {
  if (!grid.is_object()) throw_invalid(pointer, "expected a JSON object");
  reject_unknown(grid, {"schema", "points", "multisine"}, pointer);
  if (grid.contains("schema") && grid.at("schema") != "fdtune.grid/1") throw_invalid(pointer + "/schema", "expected \"fdtune.grid/1\"");
  if (grid.contains("points")) plan.points = parse_campaign_points(grid.at("points"), pointer + "/points");
  if (grid.contains("multisine")) apply_multisine(grid.at("multisine"), plan.multisine, pointer + "/multisine");
}

json campaign_json(const CampaignPlan& plan) {
  json points = json::array();
  for (const CampaignPoint& c : plan.points)
    points.push_back({{"name", c.point.name}, {"r_m", c.u0[0]}, {"theta_rad", c.u0[1]}, {"h_m", c.u0[2]}});
  const MultisineExperimentOptions& m = plan.multisine;
  return {{"points", points},
          {"multisine",
           {{"period_samples", m.period_samples},
            {"max_bin", m.max_bin},
            {"transient_periods", m.transient_periods},
            {"periods", m.periods},
            {"realisations", m.realisations},
            {"seed", m.seed},
            {"gamma", m.gamma},
            {"peak", std::vector<double>(m.peak.data(), m.peak.data() + m.peak.size())}}}};
}

CampaignRunResult run_campaign(const CylindricalArmParameters& parameters, const CampaignPlan& plan, const CampaignRunOptions& options) {
  CylindricalRigPlant plant(parameters, standard_rig_options(parameters));
  const double ts = plant.sample_time();
  const KinematicCalibrationOptions calibration_defaults;
  const double calib = options.calibration.enabled ? calibration_seconds(calibration_defaults) : 0.0;
  const double per_point = point_seconds(plan.multisine, ts);
  const double total = calib + per_point * static_cast<double>(plan.points.size());
  // Every setting and point is checked before the calibration's sweeps.
  validate(plan.multisine, plant.inputs());
  if (plan.points.empty()) throw_invalid("points", "is empty");
  for (std::size_t k = 0; k < plan.points.size(); ++k) {
    try {
      inverse_kinematics(plant.rig().geometry(), Eigen::Vector3d(plan.points[k].u0));
    } catch (const std::invalid_argument& e) {
      throw_invalid("points[" + std::to_string(k) + "]", e.what());
    }
  }
  CampaignRunResult result;
  if (options.calibration.enabled && !calibrate(plant.rig(), options.calibration, options.progress, calib / total, options.cancel)) {
    result.cancelled = true;
    return result;
  }
  MultisineExperimentOptions ms = plan.multisine;
  ms.cancel = options.cancel;
  result.frf = measure_campaign(plant, plan.points, ms, rig_inputs(), rig_outputs(),
                                [&](std::size_t done, std::size_t count) {
                                  if (options.progress)
                                    options.progress((calib + per_point * static_cast<double>(done)) / total,
                                                     "measured point " + std::to_string(done) + "/" + std::to_string(count));
                                });
  result.cancelled = result.frf.operating_points.empty();
  return result;
}

Eigen::Index scheduling_index(const std::string& variable, const std::string& field) {
  if (variable == "r") return 0;
  if (variable == "theta") return 1;
  if (variable == "h") return 2;
  throw_invalid(field, "expected \"r\", \"theta\" or \"h\" (a measured output), got \"" + variable + "\"");
}

std::unique_ptr<ScheduledController> lpv_controller(const synthesis::LpvFactors& feedback,
                                                    const std::optional<synthesis::LpvFactors>& feedforward, int preview_horizon) {
  const bool scheduled = feedback.degree() > 0 || (feedforward && feedforward->degree() > 0);
  const Eigen::Index index = scheduled ? scheduling_index(feedback.scheduling.variable, "/feedback/scheduling/variable") : 0;
  const auto schedule = [index, scheduled](const synthesis::LpvFactors& f) -> ScheduledController::Schedule {
    return [f, index, scheduled](const Eigen::Vector3d& y) { return scheduled ? f.at_value(y[index]) : f.quotient(0.0); };
  };
  std::optional<ScheduledController::Schedule> ff;
  if (feedforward) ff = schedule(*feedforward);
  return std::make_unique<ScheduledController>(schedule(feedback), ff, feedback.sample_time, preview_horizon);
}

std::unique_ptr<TrackingController> design_tracking_controller(const json& doc) {
  if (!doc.is_object() || !doc.contains("feedback") || doc.at("feedback").is_null())
    throw_invalid("/feedback", "the design has no controller (status \"" +
                                   (doc.is_object() ? doc.value("status", std::string("?")) : std::string("?")) + "\")");
  const synthesis::LpvFactors k = synthesis::lpv_factors_from_json(doc.at("feedback"));
  std::optional<synthesis::LpvFactors> f;
  if (doc.contains("feedforward") && !doc.at("feedforward").is_null()) f = synthesis::lpv_factors_from_json(doc.at("feedforward"));
  return lpv_controller(k, f, doc.value("preview_horizon", 0));
}

TrackingRunResult run_hilbert_tracking(const CylindricalArmParameters& parameters, TrackingController& controller,
                                       const TrackingRunOptions& options) {
  TrackingRunResult result;
  result.reference = hilbert_reference(options.reference);
  CylindricalRig rig(parameters, standard_rig_options(parameters));
  result.sample_time = rig.outer_sample_time();
  const KinematicCalibrationOptions calibration_defaults;
  const double calib = options.calibration.enabled ? calibration_seconds(calibration_defaults) : 0.0;
  const double run_s = static_cast<double>(result.reference.time.size()) * result.sample_time;
  const double total = calib + run_s;
  if (options.calibration.enabled && !calibrate(rig, options.calibration, options.progress, calib / total, options.cancel)) {
    result.run.cancelled = true;
    return result;
  }
  const auto start = std::chrono::steady_clock::now();
  result.run = run_tracking(
      rig, controller, result.reference.cylindrical,
      [&](Eigen::Index done, Eigen::Index count) {
        if (options.progress)
          options.progress((calib + run_s * static_cast<double>(done) / static_cast<double>(count)) / total,
                           "tracking: " + std::to_string(done) + "/" + std::to_string(count) + " samples");
      },
      options.cancel);
  result.wall_time_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  return result;
}

json tracking_run_json(const TrackingRunResult& result, const std::string& controller, const TrackingRunOptions& options) {
  const TrackingRun& run = result.run;
  const Eigen::VectorXd& t = result.reference.time;
  json j;
  j["schema"] = "fdtune.run/1";
  j["controller"] = controller;
  j["reference"] = {{"kind", "hilbert"},
                    {"order", options.reference.order},
                    {"max_speed_m_per_s", options.reference.max_speed},
                    {"duration_s", t.size() > 0 ? t(t.size() - 1) : 0.0}};
  j["sample_time"] = result.sample_time;
  j["kinematic_compensation"] = options.calibration.enabled;
  j["deviation"] = {{"l2_m", run.l2}, {"rms_m", run.rms}, {"max_m", run.max}};
  j["saturated"] = run.saturated;
  j["longest_saturation_s"] = run.longest_saturation_s;
  j["cancelled"] = run.cancelled;
  j["time_s"] = std::vector<double>(run.time.data(), run.time.data() + run.time.size());
  j["reference_rthetah"] = matrix_to_json(run.reference);
  j["y_rthetah"] = matrix_to_json(run.y);
  j["u_rthetah"] = matrix_to_json(run.u);
  j["deviation_m"] = std::vector<double>(run.deviation.data(), run.deviation.data() + run.deviation.size());
  return j;
}

std::string tracking_run_csv(const TrackingRun& run) {
  std::string text = "time_s,r_ref_m,theta_ref_rad,h_ref_m,r_m,theta_rad,h_m,u_r_m,u_theta_rad,u_h_m,deviation_m\n";
  char line[512];
  for (Eigen::Index t = 0; t < run.y.rows(); ++t) {
    std::snprintf(line, sizeof line, "%.17g,%.17g,%.17g,%.17g,%.17g,%.17g,%.17g,%.17g,%.17g,%.17g,%.17g\n", run.time(t),
                  run.reference(t, 0), run.reference(t, 1), run.reference(t, 2), run.y(t, 0), run.y(t, 1), run.y(t, 2), run.u(t, 0),
                  run.u(t, 1), run.u(t, 2), run.deviation(t));
    text += line;
  }
  return text;
}

}  // namespace fdtune::models
