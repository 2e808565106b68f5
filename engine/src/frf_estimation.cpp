#include "fdtune/engine/frf_estimation.h"

#include <unsupported/Eigen/FFT>

#include <algorithm>
#include <cmath>
#include <numbers>
#include <string>

namespace fdtune {
namespace {

std::string str(Eigen::Index i) { return std::to_string(i); }
std::string str(std::size_t i) { return std::to_string(i); }

// DFT bins of every kept period of one record: per period a (bins × channels) matrix.
std::vector<MatrixXcd> period_spectra(const MatrixXd& signal, const FrfEstimationOptions& o, Eigen::Index periods,
                                      Eigen::FFT<double>& fft) {
  const Eigen::Index n = o.period_samples;
  const Eigen::Index nb = static_cast<Eigen::Index>(o.bins.size());
  std::vector<MatrixXcd> out(static_cast<std::size_t>(periods), MatrixXcd(nb, signal.cols()));
  std::vector<double> segment(static_cast<std::size_t>(n));
  std::vector<cd> spectrum(static_cast<std::size_t>(n));
  for (Eigen::Index p = 0; p < periods; ++p) {
    const Eigen::Index start = (o.transient_periods + p) * n;
    for (Eigen::Index c = 0; c < signal.cols(); ++c) {
      for (Eigen::Index i = 0; i < n; ++i) segment[static_cast<std::size_t>(i)] = signal(start + i, c);
      fft.fwd(spectrum.data(), segment.data(), n);
      for (Eigen::Index k = 0; k < nb; ++k)
        out[static_cast<std::size_t>(p)](k, c) = spectrum[static_cast<std::size_t>(o.bins[static_cast<std::size_t>(k)])];
    }
  }
  return out;
}

void check_finite(const MatrixXd& m, const std::string& field) {
  for (Eigen::Index j = 0; j < m.cols(); ++j)
    for (Eigen::Index i = 0; i < m.rows(); ++i)
      if (!std::isfinite(m(i, j)))
        throw_invalid(field, "sample " + str(i) + " of channel " + str(j) + " is not finite");
}

struct Spectra {
  std::vector<MatrixXcd> u;  // per kept period: bins × nu
  std::vector<MatrixXcd> y;  // per kept period: bins × ny
};

// G = Y·U⁻¹ through the SVD U = W Σ Vᴴ: G = Y V Σ⁻¹ Wᴴ.
MatrixXcd solve_block(const MatrixXcd& y, const MatrixXcd& u, double min_rcond, const std::string& where) {
  const Eigen::JacobiSVD<MatrixXcd> svd(u, Eigen::ComputeFullU | Eigen::ComputeFullV);
  const VectorXd& s = svd.singularValues();
  const double rcond = s[0] > 0.0 ? s[s.size() - 1] / s[0] : 0.0;
  if (!(rcond >= min_rcond))
    throw_invalid(where, "input spectra are singular (reciprocal condition " + format_number(rcond) + " < " +
                             format_number(min_rcond) + "); the excitation is not rich at this bin");
  const VectorXcd inv_s = s.cast<cd>().cwiseInverse();
  const MatrixXcd yv = y * svd.matrixV();
  return yv * inv_s.asDiagonal() * svd.matrixU().adjoint();
}

}  // namespace

FrfEstimate estimate_frf(const std::vector<Realisation>& realisations, const FrfEstimationOptions& o) {
  if (!std::isfinite(o.sample_time) || o.sample_time <= 0.0)
    throw_invalid("sample_time", "must be finite and > 0, got " + format_number(o.sample_time));
  if (o.period_samples < 2) throw_invalid("period_samples", "must be ≥ 2, got " + str(o.period_samples));
  if (o.transient_periods < 0)
    throw_invalid("transient_periods", "must be ≥ 0, got " + str(o.transient_periods));
  if (!(o.min_reciprocal_condition >= 0.0 && o.min_reciprocal_condition < 1.0))
    throw_invalid("min_reciprocal_condition", "must be in [0, 1), got " + format_number(o.min_reciprocal_condition));
  if (o.bins.empty()) throw_invalid("bins", "no bin to estimate");
  for (std::size_t k = 0; k < o.bins.size(); ++k) {
    const std::string field = "bins[" + str(k) + "]";
    if (o.bins[k] < 1 || 2 * o.bins[k] > o.period_samples)
      throw_invalid(field, "bin " + str(o.bins[k]) + " outside 1 ≤ l ≤ N/2 = " + str(o.period_samples / 2));
    if (k > 0 && o.bins[k] <= o.bins[k - 1])
      throw_invalid(field, "bins must be strictly increasing: " + str(o.bins[k]) + " after " + str(o.bins[k - 1]));
  }
  if (realisations.empty()) throw_invalid("realisations", "no realisation given");
  if (realisations.front().empty()) throw_invalid("realisations[0]", "has no experiment");
  const Eigen::Index nu = realisations.front().front().input.cols();
  const Eigen::Index ny = realisations.front().front().output.cols();
  if (nu < 1) throw_invalid("realisations[0][0].input", "has no channel");
  if (ny < 1) throw_invalid("realisations[0][0].output", "has no channel");

  // Validate every record and find the number of complete kept periods.
  Eigen::Index min_periods = -1;
  for (std::size_t m = 0; m < realisations.size(); ++m) {
    const std::string rfield = "realisations[" + str(m) + "]";
    if (static_cast<Eigen::Index>(realisations[m].size()) != nu)
      throw_invalid(rfield, "has " + str(realisations[m].size()) + " experiments, expected nu = " + str(nu) +
                                " (one per input direction)");
    for (std::size_t e = 0; e < realisations[m].size(); ++e) {
      const ExperimentRecord& r = realisations[m][e];
      const std::string field = rfield + "[" + str(e) + "]";
      if (r.input.cols() != nu)
        throw_invalid(field + ".input", "has " + str(r.input.cols()) + " channels, expected nu = " + str(nu));
      if (r.output.cols() != ny)
        throw_invalid(field + ".output", "has " + str(r.output.cols()) + " channels, expected ny = " + str(ny));
      if (r.input.rows() != r.output.rows())
        throw_invalid(field + ".output", "has " + str(r.output.rows()) + " samples but the input has " +
                                             str(r.input.rows()));
      const Eigen::Index kept = r.input.rows() / o.period_samples - o.transient_periods;
      if (kept < 1)
        throw_invalid(field + ".input", str(r.input.rows()) + " samples hold no complete period of " +
                                            str(o.period_samples) + " after " + str(o.transient_periods) +
                                            " transient period(s)");
      check_finite(r.input, field + ".input");
      check_finite(r.output, field + ".output");
      min_periods = min_periods < 0 ? kept : std::min(min_periods, kept);
    }
  }

  const std::size_t nb = o.bins.size();
  const Eigen::Index big_m = static_cast<Eigen::Index>(realisations.size());
  const bool per_period = big_m == 1;
  Eigen::FFT<double> fft;

  // blocks[b][k]: the estimate of block b (a realisation, or a period when M = 1) at bin k.
  std::vector<std::vector<MatrixXcd>> blocks;
  for (std::size_t m = 0; m < realisations.size(); ++m) {
    std::vector<Spectra> spectra;
    for (const ExperimentRecord& r : realisations[m]) {
      const Eigen::Index kept = per_period ? min_periods : r.input.rows() / o.period_samples - o.transient_periods;
      spectra.push_back({period_spectra(r.input, o, kept, fft), period_spectra(r.output, o, kept, fft)});
    }
    const Eigen::Index block_count = per_period ? min_periods : 1;
    for (Eigen::Index b = 0; b < block_count; ++b) {
      std::vector<MatrixXcd> estimate(nb);
      for (std::size_t k = 0; k < nb; ++k) {
        MatrixXcd u(nu, nu);
        MatrixXcd y(ny, nu);
        for (Eigen::Index e = 0; e < nu; ++e) {
          const Spectra& s = spectra[static_cast<std::size_t>(e)];
          if (per_period) {
            u.col(e) = s.u[static_cast<std::size_t>(b)].row(static_cast<Eigen::Index>(k)).transpose();
            y.col(e) = s.y[static_cast<std::size_t>(b)].row(static_cast<Eigen::Index>(k)).transpose();
          } else {
            u.col(e).setZero();
            y.col(e).setZero();
            for (std::size_t p = 0; p < s.u.size(); ++p) {
              u.col(e) += s.u[p].row(static_cast<Eigen::Index>(k)).transpose();
              y.col(e) += s.y[p].row(static_cast<Eigen::Index>(k)).transpose();
            }
            u.col(e) /= static_cast<double>(s.u.size());
            y.col(e) /= static_cast<double>(s.u.size());
          }
        }
        const std::string where = "bins[" + str(k) + "] (l = " + str(o.bins[k]) + ", realisations[" + str(m) + "]" +
                                  (per_period ? ", period " + str(b) : std::string()) + ")";
        estimate[k] = solve_block(y, u, o.min_reciprocal_condition, where);
      }
      blocks.push_back(std::move(estimate));
    }
  }

  FrfEstimate out;
  out.realisations = big_m;
  out.periods = min_periods;
  out.frequencies.resize(static_cast<Eigen::Index>(nb));
  const double resolution = 2.0 * std::numbers::pi / (static_cast<double>(o.period_samples) * o.sample_time);
  for (std::size_t k = 0; k < nb; ++k)
    out.frequencies[static_cast<Eigen::Index>(k)] = resolution * static_cast<double>(o.bins[k]);
  const double count = static_cast<double>(blocks.size());
  out.response.assign(nb, MatrixXcd::Zero(ny, nu));
  for (const auto& block : blocks)
    for (std::size_t k = 0; k < nb; ++k) out.response[k] += block[k];
  for (std::size_t k = 0; k < nb; ++k) out.response[k] /= count;
  if (blocks.size() >= 2) {
    out.variance.assign(nb, MatrixXd::Zero(ny, nu));
    for (const auto& block : blocks)
      for (std::size_t k = 0; k < nb; ++k) out.variance[k] += (block[k] - out.response[k]).cwiseAbs2();
    for (std::size_t k = 0; k < nb; ++k) out.variance[k] /= count * (count - 1.0);
  }
  return out;
}

std::vector<Eigen::Index> excited_bins(const VectorXd& period, double relative_threshold) {
  const Eigen::Index n = period.size();
  if (n < 2) throw_invalid("period", "needs at least 2 samples, got " + str(n));
  if (!(relative_threshold > 0.0 && relative_threshold < 1.0))
    throw_invalid("relative_threshold", "must be in (0, 1), got " + format_number(relative_threshold));
  for (Eigen::Index i = 0; i < n; ++i)
    if (!std::isfinite(period[i])) throw_invalid("period", "sample " + str(i) + " is not finite");
  std::vector<double> x(period.data(), period.data() + n);
  std::vector<cd> spectrum(static_cast<std::size_t>(n));
  Eigen::FFT<double> fft;
  fft.fwd(spectrum.data(), x.data(), n);
  double largest = 0.0;
  for (Eigen::Index l = 1; 2 * l <= n; ++l) largest = std::max(largest, std::abs(spectrum[static_cast<std::size_t>(l)]));
  if (largest == 0.0) throw_invalid("period", "is constant: no bin is excited");
  std::vector<Eigen::Index> bins;
  for (Eigen::Index l = 1; 2 * l <= n; ++l)
    if (std::abs(spectrum[static_cast<std::size_t>(l)]) > relative_threshold * largest) bins.push_back(l);
  return bins;
}

FrequencyResponseSet make_frf_set(const std::vector<OperatingPoint>& points, const std::vector<FrfEstimate>& estimates,
                                  const std::vector<std::string>& inputs, const std::vector<std::string>& outputs,
                                  double sample_time) {
  if (points.size() != estimates.size())
    throw_invalid("estimates", "has " + str(estimates.size()) + " estimates for " + str(points.size()) +
                                   " operating points");
  if (estimates.empty()) throw_invalid("estimates", "no estimate given");
  FrequencyResponseSet set;
  set.sample_time = sample_time;
  set.frequency_unit = FrequencyUnit::RadPerSecond;
  const VectorXd& w = estimates.front().frequencies;
  if (w.size() == 0) throw_invalid("estimates[0].frequencies", "is empty");
  set.frequencies.assign(w.data(), w.data() + w.size());
  set.inputs = inputs;
  set.outputs = outputs;
  for (std::size_t p = 0; p < estimates.size(); ++p) {
    const FrfEstimate& e = estimates[p];
    const std::string field = "estimates[" + str(p) + "]";
    if (e.frequencies.size() != w.size() || (e.frequencies - w).cwiseAbs().maxCoeff() > 0.0)
      throw_invalid(field + ".frequencies", "differs from the grid of estimates[0] (" + str(w.size()) + " points)");
    set.operating_points.push_back({points[p], e.response, e.variance});
  }
  set.validate();
  return set;
}

}  // namespace fdtune
