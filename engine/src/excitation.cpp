#include "fdtune/engine/excitation.h"

#include <unsupported/Eigen/FFT>

#include <algorithm>
#include <cmath>
#include <numbers>
#include <string>

namespace fdtune {
namespace {

constexpr double kTwoPi = 2.0 * std::numbers::pi;

std::string str(Eigen::Index i) { return std::to_string(i); }

void check_period(Eigen::Index period_samples, double sample_time, const std::string& prefix) {
  if (period_samples < 4 || period_samples % 2 != 0)
    throw_invalid(prefix + "period_samples", "must be even and ≥ 4, got " + str(period_samples));
  if (!std::isfinite(sample_time) || sample_time <= 0.0)
    throw_invalid(prefix + "sample_time", "must be finite and > 0, got " + format_number(sample_time));
}

void check_bins(const std::vector<Eigen::Index>& bins, Eigen::Index period_samples) {
  if (bins.empty()) throw_invalid("bins", "no excited bin");
  for (std::size_t k = 0; k < bins.size(); ++k) {
    const std::string field = "bins[" + std::to_string(k) + "]";
    if (bins[k] < 1 || 2 * bins[k] >= period_samples)
      throw_invalid(field, "bin " + str(bins[k]) + " outside 1 ≤ l < N/2 = " + str(period_samples / 2) +
                               " (period_samples " + str(period_samples) + ")");
    if (k > 0 && bins[k] <= bins[k - 1])
      throw_invalid(field, "bins must be strictly increasing: " + str(bins[k]) + " after " + str(bins[k - 1]));
  }
}

double wrap_phase(double phi) {
  double p = std::fmod(phi, kTwoPi);
  if (p < 0.0) p += kTwoPi;
  return p;
}

// One period by inverse FFT of the two-sided spectrum N·A/2·e^{±jφ} at ±l.
void synthesise(Multisine& m) {
  const Eigen::Index n = m.period_samples;
  std::vector<cd> spectrum(static_cast<std::size_t>(n), cd(0.0, 0.0));
  spectrum[0] = cd(static_cast<double>(n) * m.offset, 0.0);
  for (std::size_t k = 0; k < m.bins.size(); ++k) {
    const cd c = 0.5 * static_cast<double>(n) * m.amplitudes[static_cast<Eigen::Index>(k)] *
                 std::polar(1.0, m.phases[static_cast<Eigen::Index>(k)]);
    spectrum[static_cast<std::size_t>(m.bins[k])] = c;
    spectrum[static_cast<std::size_t>(n - m.bins[k])] = std::conj(c);
  }
  std::vector<cd> time(static_cast<std::size_t>(n));
  Eigen::FFT<double> fft;
  fft.inv(time.data(), spectrum.data(), n);  // includes the 1/N factor
  m.samples.resize(n);
  for (Eigen::Index i = 0; i < n; ++i) m.samples[i] = time[static_cast<std::size_t>(i)].real();
}

}  // namespace

VectorXd Multisine::frequencies_rad_s() const {
  VectorXd w(static_cast<Eigen::Index>(bins.size()));
  for (std::size_t k = 0; k < bins.size(); ++k)
    w[static_cast<Eigen::Index>(k)] =
        kTwoPi * static_cast<double>(bins[k]) / (static_cast<double>(period_samples) * sample_time);
  return w;
}

VectorXd Multisine::repeat(Eigen::Index periods) const {
  if (periods < 1) throw_invalid("periods", "must be ≥ 1, got " + str(periods));
  VectorXd out(samples.size() * periods);
  for (Eigen::Index p = 0; p < periods; ++p) out.segment(p * samples.size(), samples.size()) = samples;
  return out;
}

double Multisine::peak() const {
  if (samples.size() == 0) return 0.0;
  return (samples.array() - offset).abs().maxCoeff();
}

void Multisine::scale(double factor) {
  if (!std::isfinite(factor) || factor < 0.0)
    throw_invalid("factor", "must be finite and ≥ 0, got " + format_number(factor));
  amplitudes *= factor;
  samples = ((samples.array() - offset) * factor + offset).matrix();
}

void Multisine::scale_to_peak(double limit) {
  if (!std::isfinite(limit) || limit <= 0.0)
    throw_invalid("limit", "must be finite and > 0, got " + format_number(limit));
  const double p = peak();
  if (p <= 0.0) throw_invalid("samples", "the multisine is constant; it cannot be scaled to a peak");
  scale(limit / p);
}

Multisine arm_multisine(const ArmMultisineOptions& options, std::mt19937& rng) {
  check_period(options.period_samples, options.sample_time, "");
  const Eigen::Index n = options.period_samples;
  if (!std::isfinite(options.beta) || options.beta <= 0.0)
    throw_invalid("beta", "must be finite and > 0, got " + format_number(options.beta));
  if (!std::isfinite(options.gamma) || options.gamma < 0.0)
    throw_invalid("gamma", "must be finite and ≥ 0, got " + format_number(options.gamma));
  if (!std::isfinite(options.offset)) throw_invalid("offset", "is not finite");
  const Eigen::Index max_bin = options.max_bin == 0 ? n / 2 - 1 : options.max_bin;
  if (max_bin < 1 || 2 * max_bin >= n)
    throw_invalid("max_bin", "must be in 1..N/2-1 = " + str(n / 2 - 1) + " (or 0 for all), got " +
                                 str(options.max_bin));

  Multisine m;
  m.sample_time = options.sample_time;
  m.period_samples = n;
  m.offset = options.offset;
  m.amplitudes.resize(max_bin);
  m.phases.resize(max_bin);
  std::uniform_int_distribution<Eigen::Index> delay(1, n - 1);
  for (Eigen::Index k = 1; k <= max_bin; ++k) {
    const Eigen::Index a = delay(rng);
    m.bins.push_back(k);
    m.delays.push_back(a);
    m.amplitudes[k - 1] = std::pow(options.beta / static_cast<double>(k), options.gamma);
    // sin(x) = cos(x − π/2) with x = 2πk(t − a)/N; k·a reduced mod N keeps the phase exact.
    const double ka = static_cast<double>((k * a) % n);
    m.phases[k - 1] = wrap_phase(-kTwoPi * ka / static_cast<double>(n) - 0.5 * std::numbers::pi);
  }
  synthesise(m);
  return m;
}

Multisine multisine_from_spectrum(Eigen::Index period_samples, double sample_time,
                                  const std::vector<Eigen::Index>& bins, const VectorXd& spectrum,
                                  std::mt19937& rng, double offset) {
  check_period(period_samples, sample_time, "");
  check_bins(bins, period_samples);
  if (spectrum.size() != static_cast<Eigen::Index>(bins.size()))
    throw_invalid("spectrum", "has " + str(spectrum.size()) + " values for " + std::to_string(bins.size()) + " bins");
  for (Eigen::Index k = 0; k < spectrum.size(); ++k)
    if (!std::isfinite(spectrum[k]) || spectrum[k] < 0.0)
      throw_invalid("spectrum[" + str(k) + "]", "must be finite and ≥ 0, got " + format_number(spectrum[k]));
  if (!std::isfinite(offset)) throw_invalid("offset", "is not finite");

  Multisine m;
  m.sample_time = sample_time;
  m.period_samples = period_samples;
  m.offset = offset;
  m.bins = bins;
  m.amplitudes = (2.0 * (spectrum.array() / static_cast<double>(period_samples)).sqrt()).matrix();
  m.phases.resize(spectrum.size());
  std::uniform_real_distribution<double> phase(0.0, kTwoPi);
  for (Eigen::Index k = 0; k < spectrum.size(); ++k) m.phases[k] = phase(rng);
  synthesise(m);
  return m;
}

std::vector<Eigen::Index> odd_bins(const OddMultisineOptions& options) {
  check_period(options.period_samples, options.sample_time, "");
  const double nyquist = std::numbers::pi / options.sample_time;
  if (!std::isfinite(options.min_frequency) || options.min_frequency < 0.0)
    throw_invalid("min_frequency", "must be finite and ≥ 0 rad/s, got " + format_number(options.min_frequency));
  if (!std::isfinite(options.max_frequency) || options.max_frequency < options.min_frequency ||
      options.max_frequency >= nyquist)
    throw_invalid("max_frequency", "must satisfy min_frequency " + format_number(options.min_frequency) +
                                       " ≤ max_frequency < π/Ts = " + format_number(nyquist) + " rad/s, got " +
                                       format_number(options.max_frequency));
  const double resolution = kTwoPi / (static_cast<double>(options.period_samples) * options.sample_time);
  std::vector<Eigen::Index> bins;
  for (Eigen::Index l = 1; 2 * l < options.period_samples; l += 2) {
    const double w = resolution * static_cast<double>(l);
    if (w >= options.min_frequency * (1.0 - 1e-12) && w <= options.max_frequency * (1.0 + 1e-12)) bins.push_back(l);
  }
  if (bins.empty())
    throw_invalid("min_frequency", "no odd bin in [" + format_number(options.min_frequency) + ", " +
                                       format_number(options.max_frequency) + "] rad/s at resolution " +
                                       format_number(resolution) + " rad/s");
  return bins;
}

Multisine odd_random_phase_multisine(const OddMultisineOptions& options,
                                     const std::function<double(double)>& spectrum, std::mt19937& rng) {
  if (!spectrum) throw_invalid("spectrum", "no spectrum function given");
  const std::vector<Eigen::Index> bins = odd_bins(options);
  const double resolution = kTwoPi / (static_cast<double>(options.period_samples) * options.sample_time);
  VectorXd values(static_cast<Eigen::Index>(bins.size()));
  for (std::size_t k = 0; k < bins.size(); ++k) {
    const double w = resolution * static_cast<double>(bins[k]);
    const double phi = spectrum(w);
    if (!std::isfinite(phi) || phi < 0.0)
      throw_invalid("spectrum", "Φ_u(" + format_number(w) + " rad/s) must be finite and ≥ 0, got " +
                                    format_number(phi));
    values[static_cast<Eigen::Index>(k)] = phi;
  }
  return multisine_from_spectrum(options.period_samples, options.sample_time, bins, values, rng, options.offset);
}

VectorXd closed_loop_reference_spectrum(const VectorXd& input_spectrum, const FrequencyResponse& plant,
                                        const FrequencyResponse& controller) {
  plant.validate("plant");
  controller.validate("controller");
  if (plant.outputs() != 1 || plant.inputs() != 1)
    throw_invalid("plant", "must be SISO (1x1), got " + str(plant.outputs()) + "x" + str(plant.inputs()));
  if (controller.outputs() != 1 || controller.inputs() != 1)
    throw_invalid("controller",
                  "must be SISO (1x1), got " + str(controller.outputs()) + "x" + str(controller.inputs()));
  if (controller.size() != plant.size() || (controller.frequencies - plant.frequencies).cwiseAbs().maxCoeff() >
                                               1e-12 * plant.frequencies.cwiseAbs().maxCoeff())
    throw_invalid("controller.frequencies", "must equal the plant's grid (" + str(plant.size()) + " points)");
  if (input_spectrum.size() != plant.size())
    throw_invalid("input_spectrum", "has " + str(input_spectrum.size()) + " values for " + str(plant.size()) +
                                        " frequencies");
  VectorXd phi_r(plant.size());
  for (Eigen::Index k = 0; k < plant.size(); ++k) {
    const double phi_u = input_spectrum[k];
    if (!std::isfinite(phi_u) || phi_u < 0.0)
      throw_invalid("input_spectrum[" + str(k) + "]", "must be finite and ≥ 0, got " + format_number(phi_u));
    const double return_difference = std::norm(1.0 + controller.data[static_cast<std::size_t>(k)](0, 0) *
                                                          plant.data[static_cast<std::size_t>(k)](0, 0));
    phi_r[k] = phi_u * return_difference;
  }
  return phi_r;
}

}  // namespace fdtune
