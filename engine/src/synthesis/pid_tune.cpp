// Per-axis PID tuning from the FRF diagonal.
#include "fdtune/engine/synthesis/pid_tune.h"

#include "fdtune/engine/loop_analysis.h"
#include "fdtune/engine/types.h"

#include <algorithm>
#include <cmath>
#include <vector>

namespace fdtune::synthesis {
namespace {
constexpr double kPi = 3.14159265358979323846;

// P_ii at ω by linear interpolation in log ω of log-magnitude and unwrapped phase, averaged over points.
cd nominal_diagonal(const FrequencyResponseSet& frf, int i, double w) {
  const VectorXd om = frf.frequencies_rad_s();
  const Eigen::Index nf = om.size();
  Eigen::Index k = 0;
  while (k + 2 < nf && om(k + 1) < w) ++k;
  const double t = nf == 1 ? 0.0 : std::clamp((std::log(w) - std::log(om(k))) / (std::log(om(k + 1)) - std::log(om(k))), 0.0, 1.0);
  double logmag = 0, phase = 0;
  for (const auto& op : frf.operating_points) {
    const cd a = op.response[k](i, i), b = op.response[nf == 1 ? k : k + 1](i, i);
    double pa = std::arg(a), pb = std::arg(b);
    while (pb - pa > kPi) pb -= 2 * kPi;
    while (pb - pa < -kPi) pb += 2 * kPi;
    logmag += (1 - t) * std::log(std::abs(a)) + t * std::log(std::abs(b));
    phase += (1 - t) * pa + t * pb;
  }
  const double n = static_cast<double>(frf.operating_points.size());
  return std::polar(std::exp(logmag / n), phase / n);
}

PidTuneResult tune_pid_unchecked(const FrequencyResponseSet& frf, double wc, double pm_deg) {
  frf.validate();
  const double ts = frf.sample_time;
  if (!(ts > 0)) throw_invalid("frf.sample_time", "PID tuning needs sampled data, got " + format_number(ts));
  if (frf.nu() != frf.ny()) throw_invalid("frf", "PID tuning needs a square plant, got " + std::to_string(frf.ny()) + "x" + std::to_string(frf.nu()));
  if (!(wc > 0 && wc < kPi / ts)) throw_invalid("bandwidth_rad_s", "must be in (0, pi/Ts), got " + format_number(wc));
  if (!(pm_deg > 0 && pm_deg < 90)) throw_invalid("phase_margin_deg", "must be in (0, 90), got " + format_number(pm_deg));
  const int n = static_cast<int>(frf.ny());
  PidTuneResult out;
  out.controller = StateSpace(MatrixXd::Zero(2 * n, 2 * n), MatrixXd::Zero(2 * n, n), MatrixXd::Zero(n, 2 * n), MatrixXd::Zero(n, n), ts);
  const cd z = std::exp(cd(0, wc * ts));
  const double a = std::exp(-std::min(10 * wc, 0.9 * kPi / ts) * ts);
  const double c = (1 - a) / ts;
  const cd I = ts * z / (z - 1.0);           // integrator
  const cd D = c * (z - 1.0) / (z - a);      // filtered derivative
  for (int i = 0; i < n; ++i) {
    const cd p = nominal_diagonal(frf, i, wc);
    if (std::abs(p) == 0) throw_invalid("frf", "diagonal entry " + std::to_string(i) + " is zero at the bandwidth");
    // Controller phase needed at ω_c for the target margin, wrapped to (−π, π].
    const double theta = std::remainder(-kPi + pm_deg * kPi / 180 - std::arg(p), 2 * kPi);
    const double mag = 1.0 / std::abs(p);
    PidGains g;
    g.filter_pole = a;
    double kp = 0, ki = 0, kd = 0;
    auto solve_pi = [&](double th) {  // kp + ki I = mag e^{j th}, th in [−85°, −5°]
      const cd t = std::polar(mag, th);
      ki = t.imag() / I.imag();
      kp = t.real() - ki * I.real();
    };
    if (theta > -5 * kPi / 180) {
      // Lead needed: kp (1 + (ω_c/5) I) + kd D = target (two real unknowns).
      const cd t = std::polar(mag, theta);
      const cd e1 = 1.0 + (wc / 5) * I, e2 = D;
      const double det = e1.real() * e2.imag() - e1.imag() * e2.real();
      kp = (t.real() * e2.imag() - t.imag() * e2.real()) / det;
      kd = (e1.real() * t.imag() - e1.imag() * t.real()) / det;
      ki = kp * wc / 5;
      if (!(kd >= 0) || !(kp > 0)) {  // out of reach of this PID form: the least-lag PI
        kd = 0;
        solve_pi(-5 * kPi / 180);
      }
    } else {
      // A PI gives lag in (−90°, 0): more lag than −85° is clipped (the margin ends up larger).
      solve_pi(std::max(theta, -85 * kPi / 180));
    }
    g.kp = kp;
    g.ki = ki;
    g.kd = kd;
    const cd k = kp + ki * I + kd * D;
    g.achieved_phase_margin_deg = (std::remainder(std::arg(p * k), 2 * kPi) + kPi) * 180 / kPi;
    out.axes.push_back(g);
    // States: integrator s (s+ = s + Ts e, out s + Ts e) and derivative filter f (f+ = a f + e).
    StateSpace& K = out.controller;
    K.A(2 * i, 2 * i) = 1;
    K.A(2 * i + 1, 2 * i + 1) = a;
    K.B(2 * i, i) = ts;
    K.B(2 * i + 1, i) = 1;
    K.C(i, 2 * i) = ki;
    K.C(i, 2 * i + 1) = kd * c * (a - 1);
    K.D(i, i) = kp + ki * ts + kd * c;
  }
  return out;
}

/// The diagonal PID with every kp scaled by `kp_scale` and the whole axis by `gain_scale`.
StateSpace scaled_pid(const PidTuneResult& base, double kp_scale, double gain_scale, double ts) {
  StateSpace k = base.controller;
  for (std::size_t i = 0; i < base.axes.size(); ++i) {
    const Eigen::Index r = static_cast<Eigen::Index>(i);
    const PidGains& g = base.axes[i];
    k.C.row(r) *= gain_scale;
    k.D(r, r) = gain_scale * (kp_scale * g.kp + g.ki * ts + (k.D(r, r) - g.kp - g.ki * ts));
  }
  return k;
}

/// The closed loop is stable at every operating point (Nyquist, with the plant's `plant` poles).
bool stabilises_every_point(const FrequencyResponseSet& frf, const StateSpace& k, const PlantPoles& plant) {
  const std::vector<LoopReport> loops = analyze_loop(frf, k, {.plant = plant, .stability_only = true});
  return std::all_of(loops.begin(), loops.end(), [](const LoopReport& l) { return l.stable(); });
}
}  // namespace

PidTuneResult tune_pid(const FrequencyResponseSet& frf, double wc, double pm_deg, const PlantPoles& plant) {
  PidTuneResult base = tune_pid_unchecked(frf, wc, pm_deg);
  const double ts = frf.sample_time;
  // Lightly damped resonances can make the tuned loop unstable although each axis meets its
  // margin at ω_c: first remove the proportional part (toward a pure integrator, which rolls off),
  // then lower the whole gain, until the generalized Nyquist test passes at every point.
  double kp_scale = 1.0, gain_scale = 1.0;
  for (int attempt = 0; attempt < 24; ++attempt) {
    const StateSpace k = scaled_pid(base, kp_scale, gain_scale, ts);
    if (stabilises_every_point(frf, k, plant)) {
      base.controller = k;
      base.kp_scale = kp_scale;
      base.gain_scale = gain_scale;
      base.stable = true;
      for (PidGains& g : base.axes) {
        g.kp *= kp_scale * gain_scale;
        g.ki *= gain_scale;
        g.kd *= gain_scale;
      }
      return base;
    }
    if (kp_scale > 1.0 / 64) kp_scale *= 0.5;
    else gain_scale *= 0.5;
  }
  base.stable = false;  // kept as tuned; the caller sees the verdict
  return base;
}

}  // namespace fdtune::synthesis
