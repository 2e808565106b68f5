// Kinematic-error fit (eq. 5-7) on synthetic sweeps with a known error: the fit must return the
// harmonics it was given, ignore a slow trend (high-pass) and reject malformed logs by field.
#include "fdtune/engine/kinematic_error.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>
#include <iostream>
#include <random>

namespace fdtune {
namespace {

using ::testing::HasSubstr;

struct Sweep {
  VectorXd v, q;
};

// One-way sweep over `revs` motor revolutions, ε(v) = 8e-3 sin(2v + 0.3) + 2e-3 sin(4v + 1.1)
// + 1e-3 sin(v − 0.4) + trend 5e-3 sin(0.01 v), joint encoder noise σ = 2e-6 rad (link).
Sweep make_sweep(double revs, double ratio, unsigned seed) {
  std::mt19937 rng(seed);
  std::normal_distribution<double> noise(0.0, 2e-6);
  const Eigen::Index n = static_cast<Eigen::Index>(revs * 2000);
  Sweep s;
  s.v.resize(n);
  s.q.resize(n);
  for (Eigen::Index i = 0; i < n; ++i) {
    const double v = 3.0 + 2.0 * M_PI * revs * static_cast<double>(i) / static_cast<double>(n - 1);
    const double eps = 8e-3 * std::sin(2 * v + 0.3) + 2e-3 * std::sin(4 * v + 1.1) + 1e-3 * std::sin(v - 0.4) +
                       5e-3 * std::sin(0.01 * v);
    s.v(i) = v;
    s.q(i) = (v + eps) / ratio + noise(rng);
  }
  return s;
}

TEST(KinematicError, RecoversTheHarmonicsAndIgnoresTheTrend) {
  const Sweep s = make_sweep(8.0, 100.0, 7);
  const KinematicErrorModel m = fit_kinematic_error(s.v, s.q, 100.0);
  std::cout << "order 2: " << m.amplitude(2) << " (true 8e-3), order 4: " << m.amplitude(4) << " (2e-3), order 1: "
            << m.amplitude(1) << " (1e-3), order 3: " << m.amplitude(3) << " (0); residual rms " << m.residual_rms
            << " of filtered rms " << m.filtered_rms << "\n";
  // Bin averaging over 2π/256 attenuates order k by sinc(k·π/256) (≤ 0.03% at k = 4); the
  // noise (2e-4 motor rad per sample over ~16000 samples) adds ~3e-6.
  EXPECT_NEAR(m.amplitude(2), 8e-3, 2e-5);
  EXPECT_NEAR(m.amplitude(4), 2e-3, 2e-5);
  EXPECT_NEAR(m.amplitude(1), 1e-3, 2e-5);
  EXPECT_LT(m.amplitude(3), 2e-5);
  // Phase of order 2: ε̂ matches the true harmonic part, not just its amplitude.
  for (double v : {5.0, 17.3, 40.0}) {
    const double harmonic = 8e-3 * std::sin(2 * v + 0.3) + 2e-3 * std::sin(4 * v + 1.1) + 1e-3 * std::sin(v - 0.4);
    EXPECT_NEAR(m(v), harmonic, 5e-5) << "v = " << v;
  }
  EXPECT_LT(m.residual_rms, 0.05 * m.filtered_rms);
}

TEST(KinematicError, ReverseSweepGivesTheSameModel) {
  Sweep s = make_sweep(6.0, 80.0, 3);
  const KinematicErrorModel forward = fit_kinematic_error(s.v, s.q, 80.0);
  const KinematicErrorModel backward = fit_kinematic_error(s.v.reverse().eval(), s.q.reverse().eval(), 80.0);
  for (double v : {4.0, 10.0, 30.0}) EXPECT_NEAR(forward(v), backward(v), 1e-9) << "v = " << v;
}

TEST(KinematicError, RejectsBadLogsNamingTheField) {
  const Sweep s = make_sweep(4.0, 100.0, 1);
  auto message = [](auto&& f) {
    try {
      f();
    } catch (const std::invalid_argument& e) {
      return std::string(e.what());
    }
    return std::string("no exception");
  };
  EXPECT_THAT(message([&] { fit_kinematic_error(s.v, s.q.head(10), 100.0); }), HasSubstr("joint_angle: expected"));
  EXPECT_THAT(message([&] { fit_kinematic_error(s.v, s.q, -1.0); }), HasSubstr("gear_ratio: must be finite and > 0"));
  EXPECT_THAT(message([&] { fit_kinematic_error(s.v.head(500), s.q.head(500), 100.0); }), HasSubstr("at least 2 are needed"));
  VectorXd bad = s.q;
  bad(17) = NAN;
  EXPECT_THAT(message([&] { fit_kinematic_error(s.v, bad, 100.0); }), HasSubstr("joint_angle[17]: is not finite"));
  VectorXd back = s.v;
  back.tail(3000) = back.tail(3000).reverse().eval();
  EXPECT_THAT(message([&] { fit_kinematic_error(back, s.q, 100.0); }), HasSubstr("a one-way sweep is needed"));
  KinematicErrorFitOptions o;
  o.orders = {2.0, -1.0};
  EXPECT_THAT(message([&] { fit_kinematic_error(s.v, s.q, 100.0, o); }), HasSubstr("orders[1]: must be finite and > 0"));
}

}  // namespace
}  // namespace fdtune
