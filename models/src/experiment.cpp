#include "fdtune/models/experiment.h"

#include "fdtune/engine/excitation.h"
#include "fdtune/engine/types.h"

#include <cmath>
#include <numbers>
#include <random>
#include <sstream>

namespace fdtune::models {
namespace {

std::string str(Eigen::Index v) { return std::to_string(v); }

void check_input(const SampledPlant& plant, const Eigen::VectorXd& u0, const std::string& field) {
  if (u0.size() != plant.inputs())
    throw_invalid(field, "expected " + str(plant.inputs()) + " entries (plant inputs), got " + str(u0.size()));
  for (Eigen::Index i = 0; i < u0.size(); ++i)
    if (!std::isfinite(u0[i])) throw_invalid(field + "[" + str(i) + "]", "is not finite");
}

void check_positive(const Eigen::VectorXd& v, Eigen::Index n, const std::string& field) {
  if (v.size() != n) throw_invalid(field, "expected " + str(n) + " entries (plant inputs), got " + str(v.size()));
  for (Eigen::Index i = 0; i < n; ++i)
    if (!(v[i] > 0.0) || !std::isfinite(v[i]))
      throw_invalid(field + "[" + str(i) + "]", "must be finite and > 0, got " + format_number(v[i]));
}

bool is_set(const std::atomic<bool>* flag) { return flag != nullptr && flag->load(std::memory_order_relaxed); }

// Runs one experiment: u(n) = u0 + e_input·signal(n); returns the record (cut short when `cancel` is set).
ExperimentRecord run(SampledPlant& plant, const Eigen::VectorXd& u0, Eigen::Index input, const VectorXd& signal,
                     const std::atomic<bool>* cancel = nullptr) {
  ExperimentRecord r;
  r.input.resize(signal.size(), plant.inputs());
  r.output.resize(signal.size(), plant.outputs());
  plant.reset(u0);
  Eigen::VectorXd u = u0;
  Eigen::VectorXd y = plant.output();  // read at the start of period n, before u_n acts
  for (Eigen::Index n = 0; n < signal.size(); ++n) {
    if (n % 100 == 0 && is_set(cancel)) return r;
    u[input] = u0[input] + signal[n];
    r.input.row(n) = u.transpose();
    r.output.row(n) = y.transpose();
    y = plant.step(u);
  }
  return r;
}

}  // namespace

CylindricalRigPlant::CylindricalRigPlant(const CylindricalArmParameters& parameters, const CylindricalRigOptions& options)
    : rig_(parameters, options) {}

double CylindricalRigPlant::sample_time() const {
  return rig_.outer_sample_time();
}

void CylindricalRigPlant::reset(const Eigen::VectorXd& u0) {
  if (u0.size() != 3) throw_invalid("u0", "expected 3 entries [r; θ; h], got " + str(u0.size()));
  rig_.reset(Eigen::Vector3d(u0));
}

Eigen::VectorXd CylindricalRigPlant::step(const Eigen::VectorXd& u) {
  if (u.size() != 3) throw_invalid("u", "expected 3 entries [r; θ; h], got " + str(u.size()));
  return rig_.step(Eigen::Vector3d(u));
}

bool CylindricalRigPlant::saturated() const { return rig_.saturated(); }

Eigen::VectorXd CylindricalRigPlant::output() const { return rig_.measured_output(); }

void validate(const MultisineExperimentOptions& o, Eigen::Index nu) {
  if (o.period_samples < 4 || o.period_samples % 2 != 0)
    throw_invalid("period_samples", "must be even and ≥ 4, got " + str(o.period_samples));
  if (o.max_bin < 0 || 2 * o.max_bin >= o.period_samples)
    throw_invalid("max_bin", "must be in 0..N/2 − 1 = " + str(o.period_samples / 2 - 1) + ", got " + str(o.max_bin));
  if (o.transient_periods < 0) throw_invalid("transient_periods", "must be ≥ 0, got " + str(o.transient_periods));
  if (o.periods < 1) throw_invalid("periods", "must be ≥ 1, got " + str(o.periods));
  if (o.realisations < 1) throw_invalid("realisations", "must be ≥ 1, got " + str(o.realisations));
  if (!(o.gamma >= 0.0) || !std::isfinite(o.gamma)) throw_invalid("gamma", "must be finite and ≥ 0, got " + format_number(o.gamma));
  check_positive(o.peak, nu, "peak");
  if (!(o.saturation_backoff > 0.0 && o.saturation_backoff < 1.0))
    throw_invalid("saturation_backoff", "must be in (0, 1), got " + format_number(o.saturation_backoff));
  if (o.max_retries < 0) throw_invalid("max_retries", "must be ≥ 0, got " + std::to_string(o.max_retries));
}

MultisineMeasurement measure_multisine(SampledPlant& plant, const Eigen::VectorXd& u0,
                                       const MultisineExperimentOptions& o) {
  check_input(plant, u0, "u0");
  const Eigen::Index nu = plant.inputs();
  validate(o, nu);

  ArmMultisineOptions ms;
  ms.period_samples = o.period_samples;
  ms.sample_time = plant.sample_time();
  ms.gamma = o.gamma;
  ms.max_bin = o.max_bin;
  const Eigen::Index top = o.max_bin == 0 ? o.period_samples / 2 - 1 : o.max_bin;

  MultisineMeasurement result;
  result.peak_used = o.peak;
  for (int attempt = 0;; ++attempt) {
    std::mt19937 rng(o.seed);
    std::vector<Realisation> realisations;
    bool saturated = false;
    for (Eigen::Index m = 0; m < o.realisations && !saturated; ++m) {
      Realisation rec;
      for (Eigen::Index e = 0; e < nu && !saturated; ++e) {
        Multisine s = arm_multisine(ms, rng);
        s.scale_to_peak(result.peak_used[e]);
        rec.push_back(run(plant, u0, e, s.repeat(o.transient_periods + o.periods).array() - s.offset, o.cancel));
        if (is_set(o.cancel)) {
          result.cancelled = true;
          return result;
        }
        saturated = plant.saturated();
      }
      realisations.push_back(std::move(rec));
    }
    if (!saturated || attempt >= o.max_retries) {
      result.saturated = saturated;
      if (saturated) return result;  // an outcome, not an error: the caller decides
      FrfEstimationOptions fo;
      fo.sample_time = plant.sample_time();
      fo.period_samples = o.period_samples;
      fo.transient_periods = o.transient_periods;
      for (Eigen::Index l = 1; l <= top; ++l) fo.bins.push_back(l);
      result.estimate = estimate_frf(realisations, fo);
      return result;
    }
    result.peak_used *= o.saturation_backoff;
  }
}

std::vector<CampaignPoint> default_cylindrical_grid(double shoulder_height) {
  std::vector<CampaignPoint> points;
  for (double h : {shoulder_height - 0.1, shoulder_height, shoulder_height + 0.1})
    for (double r : {0.15, 0.25, 0.35, 0.45, 0.55}) {
      CampaignPoint p;
      std::ostringstream name;
      name << "r" << std::lround(r * 1000) << "_h" << std::lround(h * 1000);
      p.point.name = name.str();
      p.point.scheduling = {{"r", r}, {"h", h}};
      p.u0 = Eigen::Vector3d(r, 0.0, h);
      points.push_back(p);
    }
  return points;
}

FrequencyResponseSet measure_campaign(SampledPlant& plant, const std::vector<CampaignPoint>& points,
                                      const MultisineExperimentOptions& options,
                                      const std::vector<std::string>& inputs, const std::vector<std::string>& outputs,
                                      const std::function<void(std::size_t, std::size_t)>& progress) {
  if (points.empty()) throw_invalid("points", "is empty");
  std::vector<OperatingPoint> ops;
  std::vector<FrfEstimate> estimates;
  for (std::size_t k = 0; k < points.size(); ++k) {
    MultisineExperimentOptions o = options;
    o.seed = options.seed + static_cast<std::uint32_t>(k);
    MultisineMeasurement m = measure_multisine(plant, points[k].u0, o);
    if (m.cancelled) return FrequencyResponseSet{};
    if (m.saturated)
      throw_invalid("points[" + std::to_string(k) + "]",
                    "the actuators saturate even at the reduced peak; lower the multisine peak");
    ops.push_back(points[k].point);
    estimates.push_back(std::move(m.estimate));
    if (progress) progress(k + 1, points.size());
  }
  return make_frf_set(ops, estimates, inputs, outputs, plant.sample_time());
}

std::vector<Eigen::MatrixXcd> measure_stepped_sine(SampledPlant& plant, const Eigen::VectorXd& u0,
                                                   const std::vector<Eigen::Index>& bins,
                                                   const SteppedSineOptions& o, bool* saturated) {
  check_input(plant, u0, "u0");
  const Eigen::Index nu = plant.inputs(), ny = plant.outputs(), n = o.period_samples;
  if (n < 4) throw_invalid("period_samples", "must be ≥ 4, got " + str(n));
  if (o.transient_periods < 0) throw_invalid("transient_periods", "must be ≥ 0, got " + str(o.transient_periods));
  if (o.periods < 1) throw_invalid("periods", "must be ≥ 1, got " + str(o.periods));
  check_positive(o.amplitude, nu, "amplitude");
  for (std::size_t k = 0; k < bins.size(); ++k)
    if (bins[k] < 1 || 2 * bins[k] >= n)
      throw_invalid("bins[" + std::to_string(k) + "]", "must be in 1..N/2 − 1, got " + str(bins[k]));
  if (saturated) *saturated = false;
  std::vector<Eigen::MatrixXcd> out(bins.size(), Eigen::MatrixXcd(ny, nu));
  const Eigen::Index total = (o.transient_periods + o.periods) * n;
  for (std::size_t k = 0; k < bins.size(); ++k) {
    const double w = 2.0 * std::numbers::pi * static_cast<double>(bins[k]) / static_cast<double>(n);
    for (Eigen::Index e = 0; e < nu; ++e) {
      VectorXd signal(total);
      for (Eigen::Index i = 0; i < total; ++i) signal[i] = o.amplitude[e] * std::cos(w * static_cast<double>(i));
      const ExperimentRecord r = run(plant, u0, e, signal);
      if (saturated && plant.saturated()) *saturated = true;
      // Single-bin DFT over the kept windows (Goertzel-free direct sum; N·periods terms).
      std::complex<double> uk = 0.0;
      Eigen::VectorXcd yk = Eigen::VectorXcd::Zero(ny);
      for (Eigen::Index i = o.transient_periods * n; i < total; ++i) {
        const std::complex<double> phasor = std::polar(1.0, -w * static_cast<double>(i));
        uk += (r.input(i, e) - u0[e]) * phasor;
        for (Eigen::Index j = 0; j < ny; ++j) yk[j] += r.output(i, j) * phasor;
      }
      out[k].col(e) = yk / uk;
    }
  }
  return out;
}

}  // namespace fdtune::models
