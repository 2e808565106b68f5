// Generalized Nyquist criterion on FRF data, alone and in the loop analysis (analyze_loop), versus
// closed-loop eigenvalues, on seeded random loops.

#include <gtest/gtest.h>

#include <Eigen/Eigenvalues>
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <numbers>
#include <random>
#include <string>

#include "fdtune/engine/analysis.h"
#include "fdtune/engine/interconnect.h"
#include "fdtune/engine/loop_analysis.h"
#include "test_utilities.h"

namespace fdtune {
namespace {

constexpr double kPi = std::numbers::pi;

/// Random real model with the given number of states; poles drawn in the s-plane (continuous) or directly in
/// the z-plane (discrete), a fraction of them unstable; `integrators` extra states at s = 0 / z = 1.
StateSpace random_model(std::mt19937& rng, int nx, int ny, int nu, double ts, double p_unstable, int integrators,
                        bool feedthrough) {
  std::uniform_real_distribution<double> u(0.0, 1.0);
  std::normal_distribution<double> n(0.0, 1.0);
  const bool discrete = ts > 0.0;
  const int total = nx + integrators;
  MatrixXd a = MatrixXd::Zero(total, total);
  int i = 0;
  while (i < nx) {
    const bool unstable = u(rng) < p_unstable;
    if (discrete) {
      const double r = unstable ? 1.0 + 0.3 * u(rng) : 0.2 + 0.78 * u(rng);
      if (i + 1 < nx && u(rng) < 0.6) {
        const double phi = kPi * (0.01 + 0.95 * u(rng));
        a(i, i) = a(i + 1, i + 1) = r * std::cos(phi);
        a(i, i + 1) = r * std::sin(phi);
        a(i + 1, i) = -a(i, i + 1);
        i += 2;
      } else {
        a(i, i) = (u(rng) < 0.8 ? 1.0 : -1.0) * r;
        ++i;
      }
    } else {
      const double wn = std::pow(10.0, -1.0 + 3.0 * u(rng));
      if (i + 1 < nx && u(rng) < 0.6) {
        const double zeta = (unstable ? -1.0 : 1.0) * (0.01 + 0.7 * u(rng));
        a(i, i) = a(i + 1, i + 1) = -zeta * wn;
        a(i, i + 1) = wn * std::sqrt(1.0 - zeta * zeta);
        a(i + 1, i) = -a(i, i + 1);
        i += 2;
      } else {
        a(i, i) = unstable ? wn : -wn;
        ++i;
      }
    }
  }
  for (int k = nx; k < total; ++k) a(k, k) = discrete ? 1.0 : 0.0;
  MatrixXd t = MatrixXd::NullaryExpr(total, total, [&]() { return 0.3 * n(rng); }) +
               MatrixXd::Identity(total, total);
  const MatrixXd ti = t.inverse();
  a = t * a * ti;
  const MatrixXd b = t * MatrixXd::NullaryExpr(total, nu, [&]() { return n(rng); });
  const MatrixXd c = MatrixXd::NullaryExpr(ny, total, [&]() { return n(rng); }) * ti;
  const MatrixXd d = feedthrough ? MatrixXd(0.3 * MatrixXd::NullaryExpr(ny, nu, [&]() { return n(rng); }))
                                 : MatrixXd::Zero(ny, nu);
  return StateSpace(a, b, c, d, ts);
}

double boundary_distance(const VectorXcd& poles, bool discrete, bool skip_integrators) {
  double dist = std::numeric_limits<double>::infinity();
  for (Eigen::Index i = 0; i < poles.size(); ++i) {
    const cd p = poles(i);
    if (skip_integrators && std::abs(discrete ? p - 1.0 : p) < 1e-9) continue;
    dist = std::min(dist, discrete ? std::abs(std::abs(p) - 1.0) : std::abs(p.real()));
  }
  return dist;
}

/// Characteristic frequency range of the loop: the open- and closed-loop poles (zeros of det(I+L)), as
/// continuous-time magnitudes (discrete: |ln z|/Ts).
void frequency_span(const VectorXcd& poles, double ts, double& lo, double& hi) {
  for (Eigen::Index i = 0; i < poles.size(); ++i) {
    cd p = poles(i);
    if (ts > 0.0) p = std::log(p) / ts;
    const double m = std::abs(p);
    if (m > 1e-9 && std::isfinite(m)) {
      lo = std::min(lo, m);
      hi = std::max(hi, m);
    }
  }
}

FrequencyResponse loop_response(const StateSpace& p, const StateSpace& k, const VectorXd& w) {
  const FrequencyResponse fp = frequency_response(p, w), fk = frequency_response(k, w);
  FrequencyResponse l = fp;
  for (Eigen::Index i = 0; i < w.size(); ++i) l.data[i] = fp.data[i] * fk.data[i];
  return l;
}

/// A random plant/controller pair whose open- and closed-loop poles keep 1e-3 from the stability
/// boundary (integrators apart), with its closed-loop eigenvalues.
struct RandomPair {
  StateSpace p, k;
  PoleCount cp, ck;
  int plant_int = 0, ctrl_int = 0;
  EigenStabilityResult eig;
  int cl_unstable = 0;  ///< closed-loop eigenvalues in the unstable region
};

/// Draws size×size pairs until one qualifies; `redrawn_open` / `redrawn_closed` count the rejects.
RandomPair draw_pair(std::mt19937& rng, int size, double ts, int& redrawn_open, int& redrawn_closed) {
  std::uniform_real_distribution<double> u(0.0, 1.0);
  for (;;) {
    RandomPair r;
    const int np = 1 + static_cast<int>(u(rng) * 4.0);
    const int nk = static_cast<int>(u(rng) * 3.0);
    r.plant_int = u(rng) < 0.15 ? 1 : 0;
    r.ctrl_int = u(rng) < 0.4 ? size : 0;
    r.p = random_model(rng, np, size, size, ts, 0.3, r.plant_int, u(rng) < 0.3);
    r.k = random_model(rng, nk, size, size, ts, 0.2, r.ctrl_int, true);
    const double gain = std::pow(10.0, -1.5 + 3.0 * u(rng));
    r.k.C *= gain;
    r.k.D *= gain;
    r.cp = count_poles(r.p);
    r.ck = count_poles(r.k);
    if (r.cp.other_boundary + r.ck.other_boundary > 0 || boundary_distance(r.p.poles(), ts > 0, true) < 1e-3 ||
        boundary_distance(r.k.poles(), ts > 0, true) < 1e-3) {
      ++redrawn_open;
      continue;
    }
    r.eig = closed_loop_stability(r.p, r.k);
    if (boundary_distance(r.eig.poles, ts > 0, false) < 1e-3) {
      ++redrawn_closed;
      continue;
    }
    for (Eigen::Index i = 0; i < r.eig.poles.size(); ++i)
      r.cl_unstable += ts > 0 ? std::abs(r.eig.poles(i)) > 1.0 : r.eig.poles(i).real() > 0.0;
    return r;
  }
}

/// Log grid from 1e-4 below the slowest pole of the pair (open and closed loop) to the Nyquist
/// frequency (sampled) or 1e4 above the fastest pole (continuous), `per_decade` points a decade.
VectorXd pair_grid(const RandomPair& r, double ts, int per_decade) {
  double lo = std::numeric_limits<double>::infinity(), hi = 0.0;
  frequency_span(r.p.poles(), ts, lo, hi);
  frequency_span(r.k.poles(), ts, lo, hi);
  frequency_span(r.eig.poles, ts, lo, hi);
  if (!std::isfinite(lo)) lo = hi = 1.0;
  const double wlo = lo * 1e-4;
  const double whi = ts > 0 ? kPi / ts : hi * 1e4;
  const int npts = static_cast<int>(std::ceil(std::log10(whi / wlo) * per_decade)) + 1;
  VectorXd w(npts);
  for (int i = 0; i < npts; ++i) w(i) = wlo * std::pow(whi / wlo, static_cast<double>(i) / (npts - 1));
  w(npts - 1) = whi;
  return w;
}

TEST(Nyquist, RandomLoopsAgreeWithClosedLoopEigenvalues) {
  std::mt19937 rng(1234);
  const int per_class = 40;  // 3 sizes × 2 domains × 40 = 240 pairs
  int pairs = 0, disagreements = 0, count_mismatch = 0, redrawn_closed = 0, redrawn_open = 0;
  int stable_count = 0, unstable_ol = 0, with_integrators = 0, refined = 0;
  double worst_step = 0.0;
  for (int size : {1, 2, 3}) {
    for (double ts : {0.0, 1e-3}) {
      for (int c = 0; c < per_class; ++c) {
        const RandomPair r = draw_pair(rng, size, ts, redrawn_open, redrawn_closed);
        const int ol_unstable = r.cp.unstable + r.ck.unstable;
        const int integrators = r.cp.integrators + r.ck.integrators;
        ASSERT_EQ(integrators, r.plant_int + r.ctrl_int);
        // Start at 200 points per decade; refine until the phase of det(I+L) moves < 10° per step.
        int per_decade = 200;
        NyquistResult nyq;
        for (int attempt = 0; attempt < 7; ++attempt) {
          nyq = nyquist_stability(loop_response(r.p, r.k, pair_grid(r, ts, per_decade)), ol_unstable, integrators);
          if (nyq.max_phase_step_deg < 10.0) break;
          per_decade *= 2;
          ++refined;
        }
        worst_step = std::max(worst_step, nyq.max_phase_step_deg);
        ++pairs;
        stable_count += r.eig.stable;
        unstable_ol += ol_unstable > 0;
        with_integrators += integrators > 0;
        if (nyq.stable != r.eig.stable) {
          ++disagreements;
          ADD_FAILURE() << "pair " << pairs << " size " << size << " Ts " << ts << ": Nyquist says "
                        << (nyq.stable ? "stable" : "unstable") << " (encirclements " << nyq.encirclements
                        << ", open-loop unstable " << ol_unstable << ", integrators " << integrators
                        << "), eigenvalues say " << (r.eig.stable ? "stable" : "unstable") << " (abscissa "
                        << r.eig.spectral_abscissa << ")";
        }
        if (nyq.closed_loop_unstable != r.cl_unstable) {
          ++count_mismatch;
          ADD_FAILURE() << "pair " << pairs << ": inferred " << nyq.closed_loop_unstable
                        << " unstable closed-loop poles, eigenvalues give " << r.cl_unstable;
        }
      }
    }
  }
  std::printf(
      "nyquist: %d pairs, %d stability disagreements, %d unstable-count mismatches; redrawn: %d (closed-loop "
      "pole within 1e-3 of the boundary), %d (open-loop pole within 1e-3 of the boundary); %d stable closed "
      "loops, %d unstable open loops, %d with integrators; %d grid refinements, worst phase step %.2f deg\n",
      pairs, disagreements, count_mismatch, redrawn_closed, redrawn_open, stable_count, unstable_ol,
      with_integrators, refined, worst_step);
  EXPECT_GE(pairs, 200);
  EXPECT_EQ(disagreements, 0);
  EXPECT_EQ(count_mismatch, 0);
  // Both verdicts and all the hard cases occur often enough for the comparison to mean something
  // (the seeded draw gives 43 stable closed loops out of 240).
  EXPECT_GE(stable_count, pairs / 6);
  EXPECT_LE(stable_count, pairs - pairs / 5);
  EXPECT_GE(unstable_ol, pairs / 5);
  EXPECT_GE(with_integrators, pairs / 5);
}

/// Closed-loop eigenvalues of feedback(P K, I) from the engine's interconnection.
int closed_loop_unstable_by_interconnect(const StateSpace& p, const StateSpace& k) {
  const Eigen::Index n = p.outputs();
  const VectorXcd poles =
      feedback(series(k, p), StateSpace::gain(MatrixXd::Identity(n, n), p.sample_time)).poles();
  int unstable = 0;
  for (Eigen::Index i = 0; i < poles.size(); ++i)
    unstable += p.is_discrete() ? std::abs(poles(i)) > 1.0 : poles(i).real() > 0.0;
  return unstable;
}

// analyze_loop on the plant's FRF, told the plant's unstable poles and integrators (which the FRF
// cannot show), against the eigenvalues of the interconnected parametric models; and the count it
// would infer were the plant's unstable poles not declared, which is off by exactly their number.
TEST(LoopAnalysis, VerdictWithThePlantsPolesAgreesWithClosedLoopEigenvalues) {
  std::mt19937 rng(4321);
  int pairs = 0, redrawn_open = 0, redrawn_closed = 0, stable_count = 0, unstable_plants = 0, stable_and_unstable = 0;
  for (int size : {1, 2}) {
    for (double ts : {0.0, 1e-3}) {
      for (int c = 0; c < 25; ++c) {
        const RandomPair r = draw_pair(rng, size, ts, redrawn_open, redrawn_closed);
        const int truth = closed_loop_unstable_by_interconnect(r.p, r.k);
        ASSERT_EQ(truth, r.cl_unstable);
        LoopOptions declared{.plant = {.unstable = r.cp.unstable, .integrators = r.cp.integrators}};
        LoopReport rep;
        FrequencyResponse plant_frf;
        for (int per_decade = 200; per_decade <= 12800; per_decade *= 2) {
          plant_frf = frequency_response(r.p, pair_grid(r, ts, per_decade));
          rep = analyze_loop(plant_frf, r.k, declared);
          if (rep.nyquist.max_phase_step_deg < 10.0) break;
        }
        ++pairs;
        EXPECT_EQ(rep.open_loop_unstable, r.cp.unstable + r.ck.unstable);
        EXPECT_EQ(rep.integrators, r.cp.integrators + r.ck.integrators);
        EXPECT_EQ(rep.margins.size(), static_cast<std::size_t>(size));
        EXPECT_EQ(rep.stable(), truth == 0) << "pair " << pairs << " size " << size << " Ts " << ts;
        EXPECT_EQ(rep.nyquist.closed_loop_unstable, truth) << "pair " << pairs;
        stable_count += truth == 0;
        if (r.cp.unstable > 0) {
          ++unstable_plants;
          stable_and_unstable += truth == 0;
          declared.plant.unstable = 0;
          declared.stability_only = true;
          const LoopReport undeclared = analyze_loop(plant_frf, r.k, declared);
          EXPECT_EQ(undeclared.nyquist.closed_loop_unstable, truth - r.cp.unstable) << "pair " << pairs;
          EXPECT_TRUE(undeclared.margins.empty());
        }
      }
    }
  }
  std::printf("loop analysis: %d pairs, %d stable closed loops, %d unstable plants (%d of them stabilised)\n",
              pairs, stable_count, unstable_plants, stable_and_unstable);
  EXPECT_GE(stable_count, pairs / 10);
  EXPECT_GE(unstable_plants, pairs / 5);
  EXPECT_GE(stable_and_unstable, 1);
}

TEST(Nyquist, IntegratorArcAndClassicalCases) {
  // L = k/(s(s+1)(s+2)): stable for k < 6, two RHP closed-loop poles for k > 6.
  MatrixXd a(3, 3), b(3, 1), c(1, 3), d = MatrixXd::Zero(1, 1);
  a << 0, 1, 0, 0, 0, 1, 0, -2, -3;
  b << 0, 0, 1;
  VectorXd w(6001);
  for (int i = 0; i < w.size(); ++i) w(i) = std::pow(10.0, -4.0 + 8.0 * i / (w.size() - 1.0));
  for (double k : {1.0, 5.9, 6.1, 20.0}) {
    c << k, 0, 0;
    const NyquistResult r = nyquist_stability(frequency_response(StateSpace(a, b, c, d), w), 0, 1);
    EXPECT_EQ(r.stable, k < 6.0) << "k " << k;
    EXPECT_EQ(r.closed_loop_unstable, k < 6.0 ? 0 : 2) << "k " << k;
    EXPECT_EQ(r.encirclements, k < 6.0 ? 0 : -2) << "k " << k;
  }
  // P = 1/(s-1), K = k: one counter-clockwise encirclement makes the loop stable for k > 1.
  MatrixXd one = MatrixXd::Ones(1, 1);
  for (double k : {0.5, 2.0}) {
    const NyquistResult r = nyquist_stability(frequency_response(StateSpace(one, one, k * one, 0 * one), w), 1, 0);
    EXPECT_EQ(r.stable, k > 1.0) << "k " << k;
    EXPECT_EQ(r.encirclements, k > 1.0 ? 1 : 0) << "k " << k;
  }
  // Double integrator with lead: L = k (s + 0.1)/(s² (s + 10)), q = 2, stable for large enough k.
  MatrixXd a2(3, 3), b2(3, 1), c2(1, 3);
  a2 << 0, 1, 0, 0, 0, 1, 0, 0, -10;
  b2 << 0, 0, 1;
  for (double k : {0.05, 20.0}) {
    c2 << 0.1 * k, k, 0;
    // closed loop s³ + 10 s² + k s + 0.1 k: Routh 10·k > 0.1·k, stable for every k > 0.
    const StateSpace l(a2, b2, c2, MatrixXd::Zero(1, 1));
    const EigenStabilityResult e = closed_loop_stability(l, StateSpace::gain(one));
    const NyquistResult r = nyquist_stability(frequency_response(l, w), 0, 2);
    EXPECT_TRUE(e.stable) << "k " << k;
    EXPECT_TRUE(r.stable) << "k " << k;
    EXPECT_EQ(r.closed_loop_unstable, 0) << "k " << k;
  }
  // Conditionally unstable double integrator without lead: L = k/(s²(s+1)): always 2 RHP closed-loop poles.
  c2 << 1.0, 0, 0;
  a2 << 0, 1, 0, 0, 0, 1, 0, 0, -1;
  const NyquistResult r = nyquist_stability(frequency_response(StateSpace(a2, b2, c2, MatrixXd::Zero(1, 1)), w), 0, 2);
  EXPECT_FALSE(r.stable);
  EXPECT_EQ(r.closed_loop_unstable, 2);
}

// A measured grid starts where it starts (here 6 rad/s), often above the crossover of a slow
// integral action: the verdict must still match the closed-loop eigenvalues. 3×3 plant with DC gain
// near I and a lightly damped, coupled resonance; K = k_i/s per axis (one integrator per channel),
// from gains far below to beyond the stability limit.
TEST(Nyquist, IntegralActionWithTheGridStartingAboveItsCrossover) {
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> u(-0.3, 0.3);
  // P(s) = (I + 0.3 M) ω0²/(s² + 2ζω0 s + ω0²) per entry (coupling M seeded), ω0 = 120, ζ = 0.03.
  const double w0 = 120, z = 0.03;
  MatrixXd m(3, 3);
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) m(i, j) = (i == j ? 1.0 : 0.0) + u(rng);
  MatrixXd a = MatrixXd::Zero(6, 6), b = MatrixXd::Zero(6, 3), c = MatrixXd::Zero(3, 6);
  for (int i = 0; i < 3; ++i) {
    a(2 * i, 2 * i + 1) = 1;
    a(2 * i + 1, 2 * i) = -w0 * w0;
    a(2 * i + 1, 2 * i + 1) = -2 * z * w0;
    b(2 * i + 1, i) = w0 * w0;
  }
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) c(i, 2 * j) = m(i, j);
  const StateSpace plant(a, b, c, MatrixXd::Zero(3, 3));
  VectorXd w(3000);
  for (int i = 0; i < w.size(); ++i) w(i) = 6.0 * std::pow(10.0, 3.0 * i / (w.size() - 1.0));
  int checked = 0, unstable = 0;
  for (double ki : {0.01, 0.5, 3.0, 20.0, 200.0, 2000.0}) {
    const StateSpace k(MatrixXd::Zero(3, 3), MatrixXd::Identity(3, 3), ki * MatrixXd::Identity(3, 3), MatrixXd::Zero(3, 3));
    const EigenStabilityResult e = closed_loop_stability(plant, k);
    const FrequencyResponse p = frequency_response(plant, w), kf = frequency_response(k, w);
    FrequencyResponse l = p;
    for (std::size_t f = 0; f < l.data.size(); ++f) l.data[f] = p.data[f] * kf.data[f];
    const NyquistResult r = nyquist_stability(l, 0, 3);
    EXPECT_EQ(r.stable, e.stable) << "ki " << ki << ": Nyquist " << r.closed_loop_unstable << " unstable, eigenvalues "
                                  << (e.stable ? "stable" : "unstable") << " (|L(6 rad/s)| ~ " << ki / 6.0 << ")";
    ++checked;
    unstable += e.stable ? 0 : 1;
  }
  EXPECT_GE(unstable, 1) << "the gain range must reach instability";
  EXPECT_LE(unstable, checked - 2);
}

}  // namespace
}  // namespace fdtune
