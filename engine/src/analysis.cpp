#include "fdtune/engine/analysis.h"

#include "loop_checks.h"

#include <Eigen/Eigenvalues>
#include <Eigen/LU>
#include <Eigen/SVD>

#include <algorithm>
#include <cmath>
#include <functional>
#include <numbers>
#include <string>

namespace fdtune {
namespace {

constexpr double kPi = std::numbers::pi;
constexpr double kInf = std::numeric_limits<double>::infinity();

double sigma_max(const MatrixXcd& m) {
  if (m.size() == 0) return 0.0;
  if (m.size() == 1) return std::abs(m(0, 0));
  Eigen::JacobiSVD<MatrixXcd> svd(m);
  return svd.singularValues()(0);
}

/// Wraps an angle to (-π, π].
double wrap_pi(double a) {
  double r = std::remainder(a, 2.0 * kPi);
  if (r <= -kPi) r += 2.0 * kPi;
  return r;
}

void require_siso(const FrequencyResponse& g, const std::string& field) {
  if (g.outputs() != 1 || g.inputs() != 1)
    throw_invalid(field, "margins need a SISO loop, got " + std::to_string(g.outputs()) + "x" +
                             std::to_string(g.inputs()));
}

/// Zero of f on [a, b] with f(a)·f(b) ≤ 0 (Illinois false position with bisection safeguard), to |b-a| ≤ xtol.
double find_root(const std::function<double(double)>& f, double a, double b, double fa, double fb, double xtol) {
  if (fa == 0.0) return a;
  if (fb == 0.0) return b;
  int side = 0;
  for (int it = 0; it < 200 && std::abs(b - a) > xtol; ++it) {
    double c = (a * fb - b * fa) / (fb - fa);
    // Safeguard: fall back to bisection when the secant point is not well inside the bracket.
    const double lo = std::min(a, b), hi = std::max(a, b);
    if (!(c > lo + 0.01 * (hi - lo) && c < hi - 0.01 * (hi - lo)) || it % 4 == 3) c = 0.5 * (a + b);
    const double fc = f(c);
    if (fc == 0.0) return c;
    if ((fc < 0.0) == (fb < 0.0)) {
      b = c;
      fb = fc;
      if (side == -1) fa *= 0.5;
      side = -1;
    } else {
      a = c;
      fa = fc;
      if (side == 1) fb *= 0.5;
      side = 1;
    }
  }
  return std::abs(fa) < std::abs(fb) ? a : b;
}

/// One crossing of a SISO loop: frequency and the complex loop value there.
struct Crossing {
  double omega;
  cd value;
};

/// Combines crossings into margins by the conventions of Octave's `margin`:
/// - gain margin 1/|L| at phase crossovers (L real negative): the smallest one among crossings with |L| ≤ 1,
///   otherwise the largest one among those with |L| > 1;
/// - phase margin 180° + ∠L (∠L in (-180°, 180°]) at gain crossovers (|L| = 1), the smallest one;
/// - delay margin: the smallest delay τ = PM_i(rad)/ω_i over all gain crossovers i.
Margins combine(const std::vector<Crossing>& phase_crossings, const std::vector<Crossing>& gain_crossings,
                double sample_time) {
  Margins m;
  bool have_small = false;
  double best_small = kInf, best_small_w = 0.0, best_large = -kInf, best_large_w = 0.0;
  for (const Crossing& c : phase_crossings) {
    const double mag = std::abs(c.value);
    const double gm = 1.0 / mag;
    if (mag <= 1.0) {
      have_small = true;
      if (gm < best_small) {
        best_small = gm;
        best_small_w = c.omega;
      }
    } else if (gm > best_large) {
      best_large = gm;
      best_large_w = c.omega;
    }
  }
  if (have_small) {
    m.gain_margin = best_small;
    m.phase_crossover_rad_s = best_small_w;
  } else if (best_large > -kInf) {
    m.gain_margin = best_large;
    m.phase_crossover_rad_s = best_large_w;
  }
  m.gain_margin_db = std::isinf(m.gain_margin) ? kInf : 20.0 * std::log10(m.gain_margin);

  for (const Crossing& c : gain_crossings) {
    const double pm_deg = 180.0 + std::arg(c.value) * 180.0 / kPi;
    if (pm_deg < m.phase_margin_deg) {
      m.phase_margin_deg = pm_deg;
      m.crossover_rad_s = c.omega;
    }
    const double delay = pm_deg * kPi / 180.0 / c.omega;
    m.delay_margin_s = std::min(m.delay_margin_s, delay);
  }
  if (sample_time > 0.0) m.delay_margin_samples = m.delay_margin_s / sample_time;
  return m;
}

/// Interpolation in t = ln ω between grid points k and k+1 at parameter θ ∈ [0, 1]: log-magnitude and unwrapped
/// phase linear in ln ω.
struct LogPolar {
  double t, logmag, phase;
};

Crossing interpolate(const LogPolar& a, const LogPolar& b, double theta) {
  const double t = a.t + theta * (b.t - a.t);
  const double lm = a.logmag + theta * (b.logmag - a.logmag);
  const double ph = a.phase + theta * (b.phase - a.phase);
  return {std::exp(t), std::polar(std::exp(lm), ph)};
}

void check_same_grid(const FrequencyResponse& p, const FrequencyResponse& k) {
  p.validate("plant");
  k.validate("controller");
  if (p.size() != k.size() || p.frequencies != k.frequencies)
    throw_invalid("controller.frequencies", "must equal the plant grid (" + std::to_string(p.size()) + " vs " +
                                                std::to_string(k.size()) + " points)");
  if (p.sample_time != k.sample_time)
    throw_invalid("controller.sample_time", "must equal the plant's, got " + format_number(k.sample_time) +
                                                " vs " + format_number(p.sample_time));
  if (p.outputs() != k.inputs() || p.inputs() != k.outputs())
    throw_invalid("controller", "is " + std::to_string(k.outputs()) + "x" + std::to_string(k.inputs()) +
                                    ", expected " + std::to_string(p.inputs()) + "x" + std::to_string(p.outputs()) +
                                    " for a " + std::to_string(p.outputs()) + "x" + std::to_string(p.inputs()) +
                                    " plant");
}

/// Continuous-time equivalent of a discrete model under z = (1+s)/(1-s) (frequency ν = tan(ωTs/2)); same H∞
/// norm. Requires I + A nonsingular (no pole at z = -1).
bool bilinear_to_continuous(const StateSpace& d, StateSpace& c) {
  const Eigen::Index n = d.states();
  const MatrixXd ipa = MatrixXd::Identity(n, n) + d.A;
  Eigen::PartialPivLU<MatrixXd> lu(ipa);
  if (n > 0) {
    const double rc = lu.rcond();
    if (!(rc > 1e-13)) return false;
  }
  const MatrixXd ipa_inv_b = lu.solve(d.B);
  const MatrixXd ipa_inv_amI = lu.solve(d.A - MatrixXd::Identity(n, n));
  const MatrixXd ipa_t = ipa.transpose();
  const MatrixXd c_ipa_inv = Eigen::PartialPivLU<MatrixXd>(ipa_t).solve(d.C.transpose()).transpose();
  c.A = ipa_inv_amI;
  c.B = std::sqrt(2.0) * ipa_inv_b;
  c.C = std::sqrt(2.0) * c_ipa_inv;
  c.D = d.D - d.C * ipa_inv_b;
  c.sample_time = 0.0;
  return true;
}

/// Frequencies ω > 0 where σ(G(jω)) = γ for some singular value: imaginary-axis eigenvalues of the Hamiltonian
/// H(γ) = [A + B R⁻¹Dᵀ C, B R⁻¹ Bᵀ; -Cᵀ(I + D R⁻¹ Dᵀ)C, -(A + B R⁻¹ Dᵀ C)ᵀ], R = γ²I - DᵀD (continuous model).
/// Returns false if R is singular.
bool hamiltonian_crossings(const StateSpace& s, double gamma, double rel_tol, std::vector<double>& omegas) {
  omegas.clear();
  const Eigen::Index n = s.states(), nu = s.inputs(), ny = s.outputs();
  if (n == 0) return true;
  const MatrixXd r = gamma * gamma * MatrixXd::Identity(nu, nu) - s.D.transpose() * s.D;
  Eigen::FullPivLU<MatrixXd> rlu(r);
  if (!rlu.isInvertible()) return false;
  const MatrixXd rinv_dt_c = rlu.solve(s.D.transpose() * s.C);
  const MatrixXd rinv_bt = rlu.solve(s.B.transpose());
  const MatrixXd a11 = s.A + s.B * rinv_dt_c;
  MatrixXd h(2 * n, 2 * n);
  h.topLeftCorner(n, n) = a11;
  h.topRightCorner(n, n) = s.B * rinv_bt;
  h.bottomLeftCorner(n, n) =
      -s.C.transpose() * (MatrixXd::Identity(ny, ny) + s.D * rlu.solve(s.D.transpose())) * s.C;
  h.bottomRightCorner(n, n) = -a11.transpose();
  Eigen::EigenSolver<MatrixXd> es(h, false);
  if (es.info() != Eigen::Success) return false;
  const double scale = std::max(1.0, h.norm());
  for (Eigen::Index i = 0; i < es.eigenvalues().size(); ++i) {
    const cd l = es.eigenvalues()(i);
    if (l.imag() > 0.0 && std::abs(l.real()) <= rel_tol * std::max(scale, std::abs(l))) omegas.push_back(l.imag());
  }
  std::sort(omegas.begin(), omegas.end());
  return true;
}

double spectral_abscissa(const VectorXcd& poles, bool discrete) {
  double r = discrete ? 0.0 : -kInf;
  for (Eigen::Index i = 0; i < poles.size(); ++i) r = std::max(r, discrete ? std::abs(poles(i)) : poles(i).real());
  return r;
}

PeakGain hinf_norm_continuous(const StateSpace& sys, double tol) {
  const FrequencyEvaluator ev(sys);
  MatrixXcd g;
  auto sigma_at = [&](double w) {
    ev.evaluate(cd(0.0, w), g);
    return sigma_max(g);
  };
  PeakGain best;
  best.value = sigma_max(sys.D.cast<cd>());
  best.frequency = kInf;
  best.index = 0;
  auto consider = [&](double w) {
    const double s = sigma_at(w);
    if (s > best.value) {
      best.value = s;
      best.frequency = w;
    }
  };
  consider(0.0);
  // Initial sweep: the pole frequencies (resonance peaks) and a coarse log grid around them.
  const VectorXcd poles = sys.poles();
  double wlo = kInf, whi = 0.0;
  for (Eigen::Index i = 0; i < poles.size(); ++i) {
    const double wn = std::abs(poles(i));
    if (wn > 0.0) {
      wlo = std::min(wlo, wn);
      whi = std::max(whi, wn);
      consider(std::abs(poles(i).imag()) > 0.0 ? std::abs(poles(i).imag()) : wn);
      consider(wn);
    }
  }
  if (!std::isfinite(wlo)) {
    wlo = 1.0;
    whi = 1.0;
  }
  const int sweep = 400;
  const double l0 = std::log10(wlo) - 2.0, l1 = std::log10(whi) + 2.0;
  for (int k = 0; k <= sweep; ++k) consider(std::pow(10.0, l0 + (l1 - l0) * k / sweep));
  if (best.value == 0.0) return best;

  std::vector<double> omegas;
  for (int iter = 0; iter < 100; ++iter) {
    const double gamma = (1.0 + 2.0 * tol) * best.value;
    if (!hamiltonian_crossings(sys, gamma, 1e-7, omegas) || omegas.empty()) break;
    const double before = best.value;
    for (std::size_t i = 0; i + 1 < omegas.size(); ++i) consider(0.5 * (omegas[i] + omegas[i + 1]));
    // Single crossing (e.g. close to a pair that merged): probe it and its neighbourhood.
    for (double w : omegas) consider(w);
    if (!(best.value > before)) break;
  }
  // Local polishing of the peak (golden section on ln ω), so that the value is the attained maximum.
  if (std::isfinite(best.frequency) && best.frequency > 0.0) {
    double a = std::log(best.frequency) - 1e-3, b = std::log(best.frequency) + 1e-3;
    const double gr = (std::sqrt(5.0) - 1.0) / 2.0;
    double c = b - gr * (b - a), d = a + gr * (b - a);
    double fc = sigma_at(std::exp(c)), fd = sigma_at(std::exp(d));
    for (int it = 0; it < 80 && b - a > 1e-15; ++it) {
      if (fc > fd) {
        b = d;
        d = c;
        fd = fc;
        c = b - gr * (b - a);
        fc = sigma_at(std::exp(c));
      } else {
        a = c;
        c = d;
        fc = fd;
        d = a + gr * (b - a);
        fd = sigma_at(std::exp(d));
      }
    }
    consider(std::exp(0.5 * (a + b)));
  }
  return best;
}

/// Dense log grid (rad/s) for locating crossings of a SISO state-space loop, with extra points around every
/// pole frequency (resolving light damping).
std::vector<double> scan_grid(const StateSpace& loop) {
  const bool discrete = loop.is_discrete();
  const double ts = loop.sample_time;
  const double nyquist = discrete ? kPi / ts : kInf;
  const VectorXcd poles = loop.poles();
  std::vector<double> w;
  double wlo = kInf, whi = 0.0;
  for (Eigen::Index i = 0; i < poles.size(); ++i) {
    cd p = poles(i);
    if (discrete) {
      if (std::abs(p) == 0.0) continue;
      p = std::log(p) / ts;  // continuous-equivalent pole
    }
    const double wn = std::abs(p);
    if (!(wn > 0.0) || !std::isfinite(wn)) continue;
    wlo = std::min(wlo, wn);
    whi = std::max(whi, wn);
    const double zeta = std::max(std::abs(p.real()) / wn, 1e-12);
    const double wd = std::abs(p.imag()) > 0.0 ? std::abs(p.imag()) : wn;
    for (int k = -40; k <= 40; ++k) {
      const double x = wd * (1.0 + zeta * k * 0.25);
      if (x > 0.0) w.push_back(x);
    }
  }
  if (!std::isfinite(wlo)) wlo = whi = discrete ? nyquist / 10.0 : 1.0;
  double l0 = std::log10(wlo) - 4.0, l1 = discrete ? std::log10(nyquist) : std::log10(whi) + 4.0;
  l0 = std::min(l0, l1 - 4.0);
  const int per_decade = 400;
  const int n = static_cast<int>(std::ceil((l1 - l0) * per_decade));
  for (int k = 0; k <= n; ++k) w.push_back(std::pow(10.0, l0 + (l1 - l0) * k / n));
  if (discrete) w.push_back(nyquist);
  std::sort(w.begin(), w.end());
  std::vector<double> out;
  for (double x : w)
    if (x > 0.0 && x <= nyquist && (out.empty() || x > out.back() * (1.0 + 1e-13))) out.push_back(x);
  if (discrete && out.back() < nyquist) out.push_back(nyquist);
  return out;
}

/// Imaginary-axis zeros (ω > 0) of G(s) = L(s) - L(-s) for a continuous SISO model: candidates for the phase
/// crossovers (L(jω) real). Realisation diag(A, -A), [B; B], [C, C], 0; zeros from the system pencil.
std::vector<double> phase_crossing_candidates(const StateSpace& c) {
  std::vector<double> out;
  const Eigen::Index n = c.states();
  if (n == 0) return out;
  const Eigen::Index m = 2 * n + 1;
  MatrixXd a = MatrixXd::Zero(m, m), e = MatrixXd::Zero(m, m);
  a.topLeftCorner(n, n) = c.A;
  a.block(n, n, n, n) = -c.A;
  a.block(0, 2 * n, n, 1) = c.B;
  a.block(n, 2 * n, n, 1) = c.B;
  a.block(2 * n, 0, 1, n) = c.C;
  a.block(2 * n, n, 1, n) = c.C;
  e.topLeftCorner(2 * n, 2 * n).setIdentity();
  Eigen::GeneralizedEigenSolver<MatrixXd> ges(a, e, false);
  if (ges.info() != Eigen::Success) return out;
  const double scale = std::max(1.0, a.norm());
  for (Eigen::Index i = 0; i < m; ++i) {
    const double beta = ges.betas()(i);
    if (std::abs(beta) < 1e-12) continue;
    const cd l = ges.alphas()(i) / beta;
    if (l.imag() > 0.0 && std::abs(l.real()) <= 1e-6 * std::max(scale, std::abs(l))) out.push_back(l.imag());
  }
  return out;
}

}  // namespace

MatrixXd singular_values(const FrequencyResponse& g) {
  g.validate("response");
  const Eigen::Index r = std::min(g.outputs(), g.inputs());
  MatrixXd out(r, g.size());
  for (Eigen::Index k = 0; k < g.size(); ++k) {
    if (r == 0) continue;
    Eigen::JacobiSVD<MatrixXcd> svd(g.data[static_cast<std::size_t>(k)]);
    out.col(k) = svd.singularValues();
  }
  return out;
}

PeakGain hinf_peak(const FrequencyResponse& g) {
  g.validate("response");
  PeakGain p;
  p.value = -1.0;
  for (Eigen::Index k = 0; k < g.size(); ++k) {
    const double s = sigma_max(g.data[static_cast<std::size_t>(k)]);
    if (s > p.value) {
      p.value = s;
      p.frequency = g.frequencies(k);
      p.index = k;
    }
  }
  return p;
}

PeakGain hinf_norm(const StateSpace& sys, double tol) {
  sys.validate("sys");
  if (!(tol > 0.0) || !(tol < 1.0)) throw_invalid("tol", "must be in (0, 1), got " + format_number(tol));
  if (!sys.is_stable())
    throw_invalid("sys", "hinf_norm needs a stable model, spectral abscissa " +
                             format_number(spectral_abscissa(sys.poles(), sys.is_discrete())));
  if (!sys.is_discrete()) return hinf_norm_continuous(sys, tol);
  StateSpace c;
  if (!bilinear_to_continuous(sys, c)) throw_invalid("sys.A", "has an eigenvalue at z = -1");
  PeakGain p = hinf_norm_continuous(c, tol);
  // ν = tan(ωTs/2); ν = ∞ is the Nyquist frequency.
  p.frequency = std::isinf(p.frequency) ? kPi / sys.sample_time : 2.0 * std::atan(p.frequency) / sys.sample_time;
  return p;
}

double h2_squared_sampled(const FrequencyResponse& g) {
  g.validate("response");
  double integral = 0.0;
  for (Eigen::Index k = 0; k + 1 < g.size(); ++k) {
    const double f0 = g.data[static_cast<std::size_t>(k)].squaredNorm();
    const double f1 = g.data[static_cast<std::size_t>(k + 1)].squaredNorm();
    integral += 0.5 * (f0 + f1) * (g.frequencies(k + 1) - g.frequencies(k));
  }
  // Both signs of ω: 2 × the one-sided integral; Ts/(2π) for sampled data (θ = ω·Ts).
  const double scale = g.sample_time > 0.0 ? g.sample_time / (2.0 * kPi) : 1.0 / (2.0 * kPi);
  return 2.0 * integral * scale;
}

Margins margins(const FrequencyResponse& loop) {
  loop.validate("loop");
  require_siso(loop, "loop");
  const Eigen::Index nf = loop.size();
  std::vector<LogPolar> lp(static_cast<std::size_t>(nf));
  for (Eigen::Index k = 0; k < nf; ++k) {
    const cd v = loop.data[static_cast<std::size_t>(k)](0, 0);
    if (v == cd(0.0, 0.0)) throw_invalid("loop.data[" + std::to_string(k) + "]", "loop gain is exactly zero");
    LogPolar& p = lp[static_cast<std::size_t>(k)];
    p.t = std::log(loop.frequencies(k));
    p.logmag = std::log(std::abs(v));
    p.phase = std::arg(v);
    if (k > 0) {
      const LogPolar& q = lp[static_cast<std::size_t>(k - 1)];
      p.phase = q.phase + wrap_pi(p.phase - q.phase);
    }
  }
  std::vector<Crossing> phase_x, gain_x;
  for (std::size_t k = 0; k + 1 < lp.size(); ++k) {
    const LogPolar& a = lp[k];
    const LogPolar& b = lp[k + 1];
    if ((a.logmag < 0.0) != (b.logmag < 0.0)) gain_x.push_back(interpolate(a, b, a.logmag / (a.logmag - b.logmag)));
    // Phase crossovers: the unwrapped phase passes -180° + 360°·m.
    const double lo = std::min(a.phase, b.phase), hi = std::max(a.phase, b.phase);
    for (double m = std::ceil((lo + kPi) / (2.0 * kPi) - 1.0); m <= std::floor((hi + kPi) / (2.0 * kPi)) + 1.0;
         m += 1.0) {
      const double target = -kPi + 2.0 * kPi * m;
      const double sa = a.phase - target, sb = b.phase - target;
      if ((sa < 0.0) != (sb < 0.0)) {
        Crossing c = interpolate(a, b, sa / (sa - sb));
        c.value = cd(-std::abs(c.value), 0.0);
        phase_x.push_back(c);
      }
    }
  }
  // A sampled loop is real at the Nyquist frequency: a negative value there is a phase crossover.
  if (loop.sample_time > 0.0 && loop.frequencies(nf - 1) >= kPi / loop.sample_time * (1.0 - 1e-12)) {
    const cd v = loop.data[static_cast<std::size_t>(nf - 1)](0, 0);
    const bool already =
        !phase_x.empty() && std::abs(phase_x.back().omega - loop.frequencies(nf - 1)) <= 1e-9 * phase_x.back().omega;
    if (v.real() < 0.0 && !already) phase_x.push_back({loop.frequencies(nf - 1), cd(-std::abs(v), 0.0)});
  }
  return combine(phase_x, gain_x, loop.sample_time);
}

Margins margins(const StateSpace& loop) {
  loop.validate("loop");
  if (loop.outputs() != 1 || loop.inputs() != 1)
    throw_invalid("loop", "margins need a SISO loop, got " + std::to_string(loop.outputs()) + "x" +
                              std::to_string(loop.inputs()));
  const bool discrete = loop.is_discrete();
  const double ts = loop.sample_time;
  const double nyquist = discrete ? kPi / ts : kInf;
  const FrequencyEvaluator ev(loop);
  MatrixXcd g;
  auto value = [&](double w) {
    ev.evaluate(frequency_point(w, ts), g);
    return g(0, 0);
  };
  // Crossing functions of t = ln ω: log|L| (gain) and Im L / |L| = sin ∠L (phase).
  auto f_gain = [&](double t) { return std::log(std::abs(value(std::exp(t)))); };
  auto f_phase = [&](double t) {
    const cd v = value(std::exp(t));
    return v.imag() / std::abs(v);
  };

  std::vector<double> gain_cand, phase_cand;
  // Exact candidates from eigenvalue problems on the (continuous-equivalent) model.
  StateSpace cont = loop;
  bool have_cont = true;
  if (discrete) have_cont = bilinear_to_continuous(loop, cont);
  auto to_omega = [&](double nu) { return discrete ? 2.0 * std::atan(nu) / ts : nu; };
  if (have_cont) {
    std::vector<double> om;
    if (hamiltonian_crossings(cont, 1.0, 1e-6, om))
      for (double x : om) gain_cand.push_back(to_omega(x));
    for (double x : phase_crossing_candidates(cont)) phase_cand.push_back(to_omega(x));
  }

  const std::vector<double> grid = scan_grid(loop);
  std::vector<cd> vals(grid.size());
  for (std::size_t k = 0; k < grid.size(); ++k) vals[k] = value(grid[k]);

  const double xtol = 1e-14;
  std::vector<double> gain_w, phase_w;
  auto refine_interval = [&](const std::function<double(double)>& f, double w0, double w1, double f0, double f1,
                             std::vector<double>& out) {
    const double t = find_root(f, std::log(w0), std::log(w1), f0, f1, xtol);
    out.push_back(std::exp(t));
  };
  for (std::size_t k = 0; k + 1 < grid.size(); ++k) {
    const double ga = std::log(std::abs(vals[k])), gb = std::log(std::abs(vals[k + 1]));
    if (std::isfinite(ga) && std::isfinite(gb) && (ga < 0.0) != (gb < 0.0))
      refine_interval(f_gain, grid[k], grid[k + 1], ga, gb, gain_w);
    const double pa = vals[k].imag() / std::abs(vals[k]), pb = vals[k + 1].imag() / std::abs(vals[k + 1]);
    if (std::isfinite(pa) && std::isfinite(pb) && (pa < 0.0) != (pb < 0.0) &&
        (vals[k].real() < 0.0 || vals[k + 1].real() < 0.0))
      refine_interval(f_phase, grid[k], grid[k + 1], pa, pb, phase_w);
  }
  // Polish the eigenvalue candidates (which catch crossings between grid points).
  auto polish = [&](const std::function<double(double)>& f, double w, std::vector<double>& out) {
    if (!(w > 0.0) || w > nyquist * (1.0 + 1e-12)) return;
    w = std::min(w, nyquist);
    const double t = std::log(w);
    const double ft = f(t);
    if (ft == 0.0) {
      out.push_back(w);
      return;
    }
    for (double d : {1e-9, 1e-7, 1e-5, 1e-3}) {
      const double a = t - d, b = std::min(t + d, std::log(nyquist));
      const double fa = f(a), fb = f(b);
      if ((fa < 0.0) != (ft < 0.0)) {
        out.push_back(std::exp(find_root(f, a, t, fa, ft, xtol)));
        return;
      }
      if ((fb < 0.0) != (ft < 0.0)) {
        out.push_back(std::exp(find_root(f, t, b, ft, fb, xtol)));
        return;
      }
    }
    if (std::abs(ft) < 1e-9) out.push_back(w);  // tangential crossing
  };
  for (double w : gain_cand) polish(f_gain, w, gain_w);
  for (double w : phase_cand) polish(f_phase, w, phase_w);
  if (discrete) {
    const cd v = value(nyquist);
    if (v.real() < 0.0) phase_w.push_back(nyquist);
  }

  auto collect = [&](std::vector<double>& ws, bool phase) {
    std::sort(ws.begin(), ws.end());
    std::vector<Crossing> out;
    for (double w : ws) {
      if (!out.empty() && w <= out.back().omega * (1.0 + 1e-9)) continue;
      const cd v = value(w);
      if (!std::isfinite(std::abs(v)) || std::abs(v) == 0.0) continue;
      if (phase) {
        if (!(v.real() < 0.0) || std::abs(v.imag()) > 1e-8 * std::abs(v)) continue;
        out.push_back({w, cd(v.real(), 0.0)});
      } else {
        if (std::abs(std::abs(v) - 1.0) > 1e-8) continue;
        out.push_back({w, v});
      }
    }
    return out;
  };
  return combine(collect(phase_w, true), collect(gain_w, false), ts);
}

std::vector<Margins> loop_at_a_time_margins(const FrequencyResponse& plant, const FrequencyResponse& controller) {
  check_same_grid(plant, controller);
  const Eigen::Index n = plant.outputs();
  if (plant.inputs() != n)
    throw_invalid("plant", "loop-at-a-time margins need a square plant, got " + std::to_string(n) + "x" +
                               std::to_string(plant.inputs()));
  std::vector<FrequencyResponse> loops(static_cast<std::size_t>(n));
  for (auto& l : loops) {
    l.frequencies = plant.frequencies;
    l.sample_time = plant.sample_time;
    l.data.reserve(static_cast<std::size_t>(plant.size()));
  }
  const MatrixXcd eye = MatrixXcd::Identity(n, n);
  for (Eigen::Index k = 0; k < plant.size(); ++k) {
    // Input loop KP; L_i = 1/[(I + KP)^{-1}]_ii - 1 = (KP)_ii - (KP)_io (I + (KP)_oo)^{-1} (KP)_oi.
    const MatrixXcd kp = controller.data[static_cast<std::size_t>(k)] * plant.data[static_cast<std::size_t>(k)];
    const MatrixXcd si = (eye + kp).partialPivLu().solve(eye);
    for (Eigen::Index i = 0; i < n; ++i)
      loops[static_cast<std::size_t>(i)].data.push_back(MatrixXcd::Constant(1, 1, 1.0 / si(i, i) - 1.0));
  }
  std::vector<Margins> out;
  for (const auto& l : loops) out.push_back(margins(l));
  return out;
}

SensitivityPeaks sensitivity_peaks(const FrequencyResponse& plant, const FrequencyResponse& controller) {
  check_same_grid(plant, controller);
  const Eigen::Index n = plant.outputs();
  const MatrixXcd eye = MatrixXcd::Identity(n, n);
  SensitivityPeaks r;
  double smax = -1.0, tmax = -1.0;
  for (Eigen::Index k = 0; k < plant.size(); ++k) {
    const MatrixXcd pk = plant.data[static_cast<std::size_t>(k)] * controller.data[static_cast<std::size_t>(k)];
    const MatrixXcd s = (eye + pk).partialPivLu().solve(eye);
    const MatrixXcd t = pk * s;
    const double ss = sigma_max(s), st = sigma_max(t);
    if (ss > smax) {
      smax = ss;
      r.max_sensitivity_rad_s = plant.frequencies(k);
    }
    if (st > tmax) {
      tmax = st;
      r.max_complementary_rad_s = plant.frequencies(k);
    }
  }
  r.max_sensitivity_db = 20.0 * std::log10(smax);
  r.max_complementary_db = 20.0 * std::log10(tmax);
  return r;
}

NyquistResult nyquist_stability(const FrequencyResponse& loop, int open_loop_unstable, int integrators) {
  loop.validate("loop");
  if (loop.outputs() != loop.inputs())
    throw_invalid("loop", "must be square, got " + std::to_string(loop.outputs()) + "x" +
                              std::to_string(loop.inputs()));
  if (open_loop_unstable < 0)
    throw_invalid("open_loop_unstable", "must be ≥ 0, got " + std::to_string(open_loop_unstable));
  if (integrators < 0) throw_invalid("integrators", "must be ≥ 0, got " + std::to_string(integrators));
  const Eigen::Index n = loop.outputs();
  const MatrixXcd eye = MatrixXcd::Identity(n, n);
  NyquistResult r;
  r.min_distance = kInf;
  std::vector<cd> f;
  f.reserve(static_cast<std::size_t>(loop.size()) + 200);
  if (integrators == n && loop.size() > 0) {
    // One integrator per channel: below ω_1 the loop behaves as L(ω_1)·ω_1/ω (the rest of the loop
    // flat there, the integrators' phase already in L(ω_1)). Extend the grid down to ω_1·1e-20 so
    // that the ω → 0⁺ end sees |L| ≫ 1 even when the measured grid starts near or above the
    // integrators' crossover.
    const MatrixXcd& l1 = loop.data.front();
    for (int m = 200; m >= 1; --m) {
      const MatrixXcd mm = eye + std::pow(10.0, m / 10.0) * l1;
      f.push_back(n == 1 ? mm(0, 0) : mm.partialPivLu().determinant());
    }
  }
  for (Eigen::Index k = 0; k < loop.size(); ++k) {
    const MatrixXcd m = eye + loop.data[static_cast<std::size_t>(k)];
    const cd d = n == 1 ? m(0, 0) : m.partialPivLu().determinant();
    f.push_back(d);
    r.min_distance = std::min(r.min_distance, std::abs(d));
  }
  if (!(r.min_distance > 0.0)) {
    r.stable = false;
    r.closed_loop_unstable = -1;
    return r;
  }
  // Phase change of det(I+L) along the grid (0 < ω_1 < ... < ω_N).
  double grid_change = 0.0;
  for (std::size_t k = 0; k + 1 < f.size(); ++k) {
    const double step = wrap_pi(std::arg(f[k + 1]) - std::arg(f[k]));
    grid_change += step;
    r.max_phase_step_deg = std::max(r.max_phase_step_deg, std::abs(step) * 180.0 / kPi);
  }
  // Ends of the positive half of the contour. Below ω_1, det(I+L) ≈ c/(jω)^q with c real and q = `integrators`,
  // so its phase tends to -qπ/2 or π - qπ/2: the change from ω → 0⁺ to ω_1 is the distance of ∠f(ω_1) to the
  // nearer of those directions. Above ω_N the response is assumed to settle on the real axis (continuous:
  // |L| small, det(I+L) → det(I+D); sampled: the value at the Nyquist frequency is real).
  auto to_real_axis = [](double angle) {
    // signed angle from the nearest real direction (0 or π) to `angle`, in (-π/2, π/2]
    double a = wrap_pi(angle);
    if (a > kPi / 2.0) a -= kPi;
    if (a <= -kPi / 2.0) a += kPi;
    return a;
  };
  const double q = static_cast<double>(integrators);
  const double low_change = to_real_axis(std::arg(f.front()) + q * kPi / 2.0);
  const double high_change = -to_real_axis(std::arg(f.back()));
  // Conjugate symmetry: the negative-frequency half contributes the same change as the positive one. The
  // indentation around the q poles at s = 0 (z = 1), a small half circle to the right of (outside) them traversed
  // counter-clockwise as seen from the pole, turns c/(s)^q by -qπ.
  const double total = 2.0 * (low_change + grid_change + high_change) - q * kPi;
  r.encirclements = static_cast<int>(std::lround(total / (2.0 * kPi)));
  r.closed_loop_unstable = open_loop_unstable - r.encirclements;
  r.stable = r.closed_loop_unstable == 0;
  return r;
}

EigenStabilityResult closed_loop_stability(const StateSpace& plant, const StateSpace& controller) {
  plant.validate("plant");
  detail::check_controller_closes_loop(controller, plant.outputs(), plant.inputs(), plant.sample_time);
  const Eigen::Index np = plant.states(), nk = controller.states(), nu = plant.inputs();
  // u = -K y, y = P u:  (I + Dk Dp) u = -(Dk Cp xp + Ck xk).
  const MatrixXd e = MatrixXd::Identity(nu, nu) + controller.D * plant.D;
  Eigen::FullPivLU<MatrixXd> lu(e);
  if (!lu.isInvertible()) throw_invalid("controller.D", "the loop is ill-posed: I + Dk·Dp is singular");
  const MatrixXd up = -lu.solve(controller.D * plant.C);  // u = up xp + uk xk
  const MatrixXd uk = -lu.solve(controller.C);
  MatrixXd a(np + nk, np + nk);
  a.topLeftCorner(np, np) = plant.A + plant.B * up;
  a.topRightCorner(np, nk) = plant.B * uk;
  a.bottomLeftCorner(nk, np) = controller.B * (plant.C + plant.D * up);
  a.bottomRightCorner(nk, nk) = controller.A + controller.B * plant.D * uk;
  EigenStabilityResult r;
  const bool discrete = plant.is_discrete();
  if (a.rows() > 0) {
    Eigen::EigenSolver<MatrixXd> es(a, false);
    r.poles = es.eigenvalues();
  }
  r.spectral_abscissa = spectral_abscissa(r.poles, discrete);
  r.stable = discrete ? r.spectral_abscissa < 1.0 : r.spectral_abscissa < 0.0;
  return r;
}

}  // namespace fdtune
