// fdtune measure / fdtune simulate: the experiment pipeline and the tracking benchmark on the
// built-in simulated cylindrical arm (models/). See docs/CLI.md.
#include "options.h"

#include "fdtune/engine/codecs.h"
#include "fdtune/engine/synthesis/design.h"
#include "fdtune/engine/synthesis/pid_tune.h"
#include "fdtune/models/control_loop.h"
#include "fdtune/models/experiment.h"
#include "fdtune/models/hilbert_reference.h"
#include "fdtune/models/kinematic_compensation.h"
#include "fdtune/models/reproduce_arm.h"

#include <nlohmann/json.hpp>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <map>
#include <memory>
#include <optional>
#include <ostream>
#include <stdexcept>
#include <string>
#include <vector>

namespace fdtune {
namespace {

using nlohmann::json;

constexpr const char* kMeasureHelp =
    "Usage: fdtune measure --model MODEL --grid GRID|default --out FRF [--no-compensation] [--quiet]\n"
    "\n"
    "Runs the multisine campaign of the robotic-arm paper (Section 4) on the simulated cylindrical\n"
    "arm: at every operating point of GRID one experiment per input direction, several periods and\n"
    "realisations, transients discarded; estimates the MIMO FRF with its sample variance (eq. 9) and\n"
    "writes the fdtune.frf/1 set to FRF (.json, .csv or .mat). MODEL is a fdtune.cylindrical_arm/1\n"
    "parameter file (models/cylindrical_arm.json). GRID is a fdtune.grid/1 file (docs/CLI.md) or\n"
    "'default': the paper's 15 points {r} x {h} at theta = 0 with the default multisine. Unless\n"
    "--no-compensation, the kinematic error is calibrated first (slow sweeps, eq. 5-7) and\n"
    "compensated during the experiments. Progress goes to stderr.\n";

constexpr const char* kSimulateHelp =
    "Usage: fdtune simulate --model MODEL --controller CTRL --reference hilbert --out RUN\n"
    "                       [--hilbert-order N] [--max-speed M_PER_S] [--no-compensation] [--quiet]\n"
    "                       [--frf FRF --bandwidth RAD_S [--phase-margin DEG]]   (CTRL = pid)\n"
    "\n"
    "Runs the sampled 2DoF loop (robotic-arm paper, Section 6) on the simulated arm along the Hilbert\n"
    "curve (Fig. 9) and reports the deviation delta (eq. 41): its L2 norm, RMS and maximum.\n"
    "CTRL: 'open-loop' (K = 0, F = I); 'pid' (per-axis PID tuned from the FRF diagonal for the given\n"
    "crossover and phase margin, default 60 deg, with F = I: the paper's PID row); a fdtune.design/1\n"
    "file from 'fdtune design' (K(sigma), F(sigma) evaluated at the measured scheduling value every\n"
    "sample, with the design's preview horizon); or a fdtune.ss/1 file with a discrete K (3 inputs e,\n"
    "3 outputs u, sample time 1 ms; F = I). RUN (.json or .csv) receives time, reference, y, u and delta per\n"
    "sample. --hilbert-order (default 2) and --max-speed (default 0.1 m/s) shape the reference.\n";

Parsed parse(const std::vector<std::string>& args, const std::vector<std::string>& with_value, const std::vector<std::string>& flags) {
  Parsed p = parse_options(args, 0, with_value, flags);
  if (!p.positional.empty()) throw UsageError("unexpected argument \"" + p.positional.front() + "\"");
  return p;
}

const std::string& required(const Parsed& a, const std::string& name) {
  const auto it = a.values.find(name);
  if (it == a.values.end()) throw UsageError(name + ": missing");
  return it->second;
}

double parse_number(const std::string& text, const std::string& option) {
  std::size_t used = 0;
  double v = NAN;
  try {
    v = std::stod(text, &used);
  } catch (const std::exception&) {
    used = 0;
  }
  if (used != text.size() || !std::isfinite(v)) throw UsageError(option + ": expected a number, got \"" + text + "\"");
  return v;
}

bool ends_with(const std::string& s, const std::string& suffix) {
  return s.size() >= suffix.size() && s.compare(s.size() - suffix.size(), suffix.size(), suffix) == 0;
}

models::CylindricalArmParameters load_model(const std::string& path) {
  const std::string text = read_file(path);
  const json doc = parse_json(text, path);
  const std::string schema = doc.is_object() ? doc.value("schema", std::string()) : std::string();
  if (schema != "fdtune.cylindrical_arm/1")
    throw std::invalid_argument("--model: " + path + ": schema \"" + schema + "\" is not supported (expected \"fdtune.cylindrical_arm/1\")");
  try {
    return models::parse_cylindrical_arm(text);
  } catch (const std::invalid_argument& e) {
    throw std::invalid_argument(path + ": " + e.what());  // as load_cylindrical_arm reports it
  }
}

double number_field(const json& j, const std::string& key, const std::string& path, double fallback) {
  if (!j.contains(key)) return fallback;
  if (!j.at(key).is_number()) throw std::invalid_argument(path + "." + key + ": expected a number");
  return j.at(key).get<double>();
}

/// A fdtune.grid/1 document: operating points and multisine settings.
void parse_grid(const json& doc, const std::string& source, std::vector<models::CampaignPoint>& points,
                models::MultisineExperimentOptions& ms) {
  if (!doc.is_object()) throw std::invalid_argument(source + ": expected a JSON object");
  if (doc.value("schema", std::string()) != "fdtune.grid/1") throw std::invalid_argument(source + ": schema: expected \"fdtune.grid/1\"");
  for (const auto& [key, value] : doc.items())
    if (key != "schema" && key != "points" && key != "multisine" && key.rfind('_', 0) != 0)
      throw std::invalid_argument(source + ": " + key + ": unknown key");
  if (doc.contains("points")) {
    const json& list = doc.at("points");
    if (!list.is_array() || list.empty()) throw std::invalid_argument(source + ": points: expected a non-empty array");
    points.clear();
    for (std::size_t i = 0; i < list.size(); ++i) {
      const std::string path = "points[" + std::to_string(i) + "]";
      const json& p = list[i];
      if (!p.is_object() || !p.contains("r_m") || !p.contains("h_m"))
        throw std::invalid_argument(source + ": " + path + ": expected {\"name\", \"r_m\", \"theta_rad\", \"h_m\"}");
      models::CampaignPoint c;
      const double r = number_field(p, "r_m", path, 0), th = number_field(p, "theta_rad", path, 0), h = number_field(p, "h_m", path, 0);
      c.point.name = p.value("name", "p" + std::to_string(i + 1));
      c.point.scheduling = {{"r", r}, {"theta", th}, {"h", h}};
      c.u0 = Eigen::Vector3d(r, th, h);
      points.push_back(c);
    }
  }
  if (doc.contains("multisine")) {
    const json& m = doc.at("multisine");
    const std::string path = "multisine";
    if (!m.is_object()) throw std::invalid_argument(source + ": multisine: expected an object");
    auto count = [&](const std::string& key, Eigen::Index fallback) {
      const double v = number_field(m, key, path, static_cast<double>(fallback));
      if (v != std::floor(v) || v < 0 || v > 1e7) throw std::invalid_argument(source + ": multisine." + key + ": expected a non-negative integer");
      return static_cast<Eigen::Index>(v);
    };
    ms.period_samples = count("period_samples", ms.period_samples);
    ms.max_bin = count("max_bin", ms.max_bin);
    ms.transient_periods = count("transient_periods", ms.transient_periods);
    ms.periods = count("periods", ms.periods);
    ms.realisations = count("realisations", ms.realisations);
    ms.seed = static_cast<std::uint32_t>(count("seed", ms.seed));
    ms.gamma = number_field(m, "gamma", path, ms.gamma);
    if (m.contains("peak")) {
      const json& pk = m.at("peak");
      if (!pk.is_array() || pk.size() != 3) throw std::invalid_argument(source + ": multisine.peak: expected [r_m, theta_rad, h_m]");
      for (std::size_t i = 0; i < 3; ++i) {
        if (!pk[i].is_number()) throw std::invalid_argument(source + ": multisine.peak[" + std::to_string(i) + "]: expected a number");
        ms.peak[static_cast<Eigen::Index>(i)] = pk[i].get<double>();
      }
    }
  }
}

void calibrate(models::CylindricalRig& rig, std::ostream& err, bool quiet) {
  if (!quiet) err << "kinematic calibration: sweeping 3 joints...\n";
  const auto fit = models::calibrate_and_compensate(rig);
  if (!quiet)
    for (std::size_t i = 0; i < 3; ++i)
      err << "  joint " << i + 1 << ": order-2 amplitude " << fit[i].amplitude(2) << " motor rad, residual rms " << fit[i].residual_rms
          << " of " << fit[i].filtered_rms << "\n";
}

int measure(const Parsed& a, std::ostream& out, std::ostream& err) {
  const std::string& model = required(a, "--model");
  const std::string& grid = required(a, "--grid");
  const std::string& out_path = required(a, "--out");
  const bool quiet = a.flags.count("--quiet") > 0;
  const models::CylindricalArmParameters p = load_model(model);
  std::vector<models::CampaignPoint> points = models::default_cylindrical_grid(p.l1);
  models::MultisineExperimentOptions ms = models::arm_multisine();
  if (grid != "default") parse_grid(parse_json(read_file(grid), grid), grid, points, ms);
  models::CylindricalRigPlant plant(p, models::arm_rig_options(p));
  const auto start = std::chrono::steady_clock::now();
  if (!a.flags.count("--no-compensation")) calibrate(plant.rig(), err, quiet);
  const FrequencyResponseSet set = models::measure_campaign(
      plant, points, ms, {"u_r", "u_theta", "u_h"}, {"r", "theta", "h"}, [&](std::size_t done, std::size_t total) {
        if (!quiet) err << "\rmeasure: point " << done << "/" << total << (done == total ? "\n" : "") << std::flush;
      });
  write_frf_file(set, out_path);
  const double wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  out << "wrote " << out_path << " (" << set.operating_points.size() << " operating points, " << set.frequencies.size()
      << " frequencies, " << wall << " s)\n";
  return 0;
}

/// K(σ), F(σ) of a fdtune.design/1 document, scheduled on the measured output named by the design.
std::unique_ptr<models::TrackingController> design_controller(const json& doc, const std::string& source) {
  if (!doc.contains("feedback") || doc.at("feedback").is_null())
    throw std::invalid_argument(source + ": feedback: the design has no controller (status \"" + doc.value("status", std::string("?")) + "\")");
  const synthesis::LpvFactors k = synthesis::lpv_factors_from_json(doc.at("feedback"));
  std::optional<synthesis::LpvFactors> f;
  if (doc.contains("feedforward") && !doc.at("feedforward").is_null()) f = synthesis::lpv_factors_from_json(doc.at("feedforward"));
  try {
    return models::lpv_controller(k, f, doc.value("preview_horizon", 0));
  } catch (const std::invalid_argument& e) {
    throw std::invalid_argument(source + ": " + e.what());
  }
}

int simulate(const Parsed& a, std::ostream& out, std::ostream& err) {
  const std::string& model = required(a, "--model");
  const std::string& ctrl = required(a, "--controller");
  const std::string& reference = required(a, "--reference");
  const std::string& out_path = required(a, "--out");
  const bool quiet = a.flags.count("--quiet") > 0;
  if (reference != "hilbert") throw UsageError("--reference: expected \"hilbert\", got \"" + reference + "\"");
  if (!ends_with(out_path, ".json") && !ends_with(out_path, ".csv")) throw UsageError("--out: expected a .json or .csv file, got \"" + out_path + "\"");
  models::HilbertReferenceOptions ho;
  if (a.values.count("--hilbert-order")) {
    const double v = parse_number(a.values.at("--hilbert-order"), "--hilbert-order");
    if (v != std::floor(v) || v < 1 || v > 4) throw UsageError("--hilbert-order: expected an integer in 1..4, got " + a.values.at("--hilbert-order"));
    ho.order = static_cast<int>(v);
  }
  if (a.values.count("--max-speed")) ho.max_speed = parse_number(a.values.at("--max-speed"), "--max-speed");
  const models::CylindricalArmParameters p = load_model(model);
  const models::HilbertReference ref = models::hilbert_reference(ho);
  std::unique_ptr<models::TrackingController> controller;
  const bool pid = ctrl == "pid";
  if (!pid && (a.values.count("--frf") || a.values.count("--bandwidth") || a.values.count("--phase-margin")))
    throw UsageError("--frf, --bandwidth and --phase-margin apply to --controller pid only");
  if (ctrl == "open-loop") {
    controller = std::make_unique<models::OpenLoopController>();
  } else if (pid) {
    const FrequencyResponseSet frf = read_frf_file(required(a, "--frf"));
    const double bw = parse_number(required(a, "--bandwidth"), "--bandwidth");
    const double pm = a.values.count("--phase-margin") ? parse_number(a.values.at("--phase-margin"), "--phase-margin") : 60.0;
    const synthesis::PidTuneResult tuned = synthesis::tune_pid(frf, bw, pm);
    if (!quiet)
      err << "pid: kp " << tuned.axes[0].kp << ", ki " << tuned.axes[0].ki << ", kd " << tuned.axes[0].kd << " (axis 1); kp scaled by "
          << tuned.kp_scale << ", gain by " << tuned.gain_scale << "; Nyquist on the FRF: " << (tuned.stable ? "stable" : "NOT stable")
          << " at every point\n";
    controller = std::make_unique<models::ScheduledController>(models::ScheduledController::fixed(tuned.controller, std::nullopt));
  } else {
    const json doc = parse_json(read_file(ctrl), ctrl);
    const std::string schema = doc.is_object() ? doc.value("schema", std::string()) : std::string();
    if (schema == synthesis::DesignResult::kSchema) {
      controller = design_controller(doc, ctrl);
    } else {
      const StateSpace k = read_state_space_file(ctrl);
      controller = std::make_unique<models::ScheduledController>(models::ScheduledController::fixed(k, std::nullopt));
    }
  }
  models::CylindricalRig rig(p, models::arm_rig_options(p));
  if (!a.flags.count("--no-compensation")) calibrate(rig, err, quiet);
  const auto start = std::chrono::steady_clock::now();
  const models::TrackingRun run = models::run_tracking(rig, *controller, ref.cylindrical, [&](Eigen::Index done, Eigen::Index total) {
    if (!quiet) err << "\rsimulate: " << done << "/" << total << " samples" << std::flush;
  });
  if (!quiet) err << "\n";
  const double wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  if (ends_with(out_path, ".csv")) {
    std::string text = "time_s,r_ref_m,theta_ref_rad,h_ref_m,r_m,theta_rad,h_m,u_r_m,u_theta_rad,u_h_m,deviation_m\n";
    char line[512];
    for (Eigen::Index t = 0; t < run.y.rows(); ++t) {
      std::snprintf(line, sizeof line, "%.17g,%.17g,%.17g,%.17g,%.17g,%.17g,%.17g,%.17g,%.17g,%.17g,%.17g\n", run.time(t),
                    run.reference(t, 0), run.reference(t, 1), run.reference(t, 2), run.y(t, 0), run.y(t, 1), run.y(t, 2),
                    run.u(t, 0), run.u(t, 1), run.u(t, 2), run.deviation(t));
      text += line;
    }
    write_file_atomic(out_path, text);
  } else {
    json j;
    j["schema"] = "fdtune.run/1";
    j["controller"] = ctrl;
    j["reference"] = {{"kind", "hilbert"}, {"order", ho.order}, {"max_speed_m_per_s", ho.max_speed}, {"duration_s", ref.time(ref.time.size() - 1)}};
    j["sample_time"] = rig.outer_sample_time();
    j["kinematic_compensation"] = !a.flags.count("--no-compensation");
    j["deviation"] = {{"l2_m", run.l2}, {"rms_m", run.rms}, {"max_m", run.max}};
    j["saturated"] = run.saturated;
    j["time_s"] = std::vector<double>(run.time.data(), run.time.data() + run.time.size());
    j["reference_rthetah"] = matrix_to_json(run.reference);
    j["y_rthetah"] = matrix_to_json(run.y);
    j["u_rthetah"] = matrix_to_json(run.u);
    j["deviation_m"] = std::vector<double>(run.deviation.data(), run.deviation.data() + run.deviation.size());
    write_file_atomic(out_path, dump_json_checked(j) + "\n");
  }
  out << "controller " << ctrl << ": delta L2 " << run.l2 << " m, RMS " << run.rms * 1e3 << " mm, max " << run.max * 1e3 << " mm over "
      << run.y.rows() << " samples (" << ref.time(ref.time.size() - 1) << " s simulated in " << wall << " s)"
      << (run.saturated ? "; a driver saturated" : "") << "\nwrote " << out_path << "\n";
  return 0;
}

}  // namespace

/// `fdtune measure ...` / `fdtune simulate ...` (args after the command name); 0 on success. Usage
/// and input errors propagate (UsageError, std::invalid_argument) to run_cli, which reports them.
int run_rig_command(const std::string& command, const std::vector<std::string>& args, std::ostream& out, std::ostream& err) {
  if (command == "measure") {
    const Parsed a = parse(args, {"--model", "--grid", "--out"}, {"--no-compensation", "--quiet"});
    if (a.help) {
      out << kMeasureHelp;
      return 0;
    }
    return measure(a, out, err);
  }
  const Parsed a = parse(args, {"--model", "--controller", "--reference", "--out", "--hilbert-order", "--max-speed", "--frf",
                                "--bandwidth", "--phase-margin"},
                         {"--no-compensation", "--quiet"});
  if (a.help) {
    out << kSimulateHelp;
    return 0;
  }
  return simulate(a, out, err);
}

}  // namespace fdtune
