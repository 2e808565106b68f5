#include "fdtune/engine/lti.h"

#include "test_utilities.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <numbers>
#include <random>

namespace fdtune {
namespace {

using test::CompareMatrices;
using ::testing::HasSubstr;

StateSpace random_system(std::mt19937& rng, int n, int ny, int nu, double ts) {
  std::normal_distribution<double> g(0.0, 1.0);
  auto rnd = [&](int r, int c) {
    MatrixXd m(r, c);
    for (int i = 0; i < r; ++i)
      for (int j = 0; j < c; ++j) m(i, j) = g(rng);
    return m;
  };
  MatrixXd a = rnd(n, n);
  // Scale into the stable region so responses stay moderate.
  const double rho = a.eigenvalues().cwiseAbs().maxCoeff();
  if (ts > 0.0)
    a *= 0.95 / std::max(rho, 1e-9);
  else
    a -= (rho + 0.5) * MatrixXd::Identity(n, n);
  return StateSpace(a, rnd(n, nu), rnd(ny, n), rnd(ny, nu), ts);
}

MatrixXcd dense_response(const StateSpace& s, cd p) {
  const Eigen::Index n = s.states();
  const MatrixXcd m = p * MatrixXcd::Identity(n, n) - s.A.cast<cd>();
  return s.C.cast<cd>() * m.fullPivLu().solve(s.B.cast<cd>()) + s.D.cast<cd>();
}

VectorXd log_grid(double lo, double hi, int n) {
  VectorXd w(n);
  for (int k = 0; k < n; ++k) w[k] = lo * std::pow(hi / lo, double(k) / (n - 1));
  return w;
}

TEST(StateSpace, HessenbergResponseMatchesDenseSolve) {
  std::mt19937 rng(1234);
  for (int trial = 0; trial < 20; ++trial) {
    const double ts = trial % 2 ? 1e-3 : 0.0;
    const int n = 1 + trial, ny = trial % 3 ? 3 : 1, nu = trial % 4 ? 3 : 1;
    const StateSpace s = random_system(rng, n, ny, nu, ts);
    const VectorXd w = log_grid(0.1, ts > 0 ? std::numbers::pi / ts : 1e4, 60);
    const FrequencyResponse r = frequency_response(s, w);
    ASSERT_EQ(r.size(), w.size());
    for (Eigen::Index k = 0; k < w.size(); ++k) {
      SCOPED_TRACE("trial " + std::to_string(trial) + " k " + std::to_string(k));
      EXPECT_TRUE(CompareMatrices(r.data[k], dense_response(s, frequency_point(w[k], ts)), 1e-10));
    }
  }
}

TEST(FrequencyEvaluator, BatchAndSinglePointAgreeWithDenseSolve) {
  std::mt19937 rng(77);
  for (int trial = 0; trial < 6; ++trial) {
    const double ts = trial % 2 == 0 ? 1e-3 : 0.0;
    const StateSpace s = random_system(rng, 18, 3, 3, ts);
    const FrequencyEvaluator eval(s);
    EXPECT_TRUE(eval.modal()) << "trial " << trial;
    VectorXcd points(150);  // more than one internal chunk
    for (Eigen::Index k = 0; k < points.size(); ++k)
      points[k] = frequency_point(std::pow(10.0, -1.0 + 4.0 * double(k) / 149.0) * (ts > 0 ? 0.7 : 1.0), ts);
    std::vector<MatrixXcd> batch;
    eval.evaluate(points, batch);
    ASSERT_EQ(batch.size(), 150u);
    MatrixXcd single;
    for (Eigen::Index k = 0; k < points.size(); ++k) {
      eval.evaluate(points[k], single);
      const MatrixXcd ref = dense_response(s, points[k]);
      EXPECT_TRUE(CompareMatrices(batch[static_cast<std::size_t>(k)], ref, 1e-10)) << "trial " << trial << " k " << k;
      EXPECT_TRUE(CompareMatrices(single, ref, 1e-10)) << "trial " << trial << " k " << k;
    }
  }
}

TEST(FrequencyEvaluator, FallsBackWhereModalTermsCancel) {
  // 1/((s+1)(s+2)...(s+8)) in companion form: at s = j·1e4 the modal terms are ~1e-4 each while
  // their sum is ~1e-32, so every such point must be redone in Hessenberg form.
  VectorXd den = poly_from_roots(-VectorXd::LinSpaced(8, 1.0, 8.0).cast<cd>());
  const TransferFunction tf(VectorXd::Constant(1, 1.0), den);
  const StateSpace s = to_state_space(tf);
  const FrequencyEvaluator eval(s);
  VectorXcd points(3);
  points << cd(0.0, 1e4), cd(0.0, 3e4), cd(0.0, 0.5);
  std::vector<MatrixXcd> out;
  eval.evaluate(points, out);
  if (eval.modal()) {
    EXPECT_GE(eval.fallbacks(), 2);
  }
  for (Eigen::Index k = 0; k < points.size(); ++k) {
    const cd ref = tf.evaluate(points[k])(0, 0);
    const cd got = out[static_cast<std::size_t>(k)](0, 0);
    EXPECT_LE(std::abs(got - ref), 1e-9 * std::abs(ref)) << "k " << k << ": got " << got << ", reference " << ref;
  }
}

TEST(StateSpace, ResponseIsInvariantUnderSimilarity) {
  std::mt19937 rng(7);
  const StateSpace s = random_system(rng, 8, 3, 3, 0.0);
  std::normal_distribution<double> g;
  MatrixXd t(8, 8);
  for (int i = 0; i < 8; ++i)
    for (int j = 0; j < 8; ++j) t(i, j) = g(rng) + (i == j ? 4.0 : 0.0);
  const MatrixXd ti = t.inverse();
  const StateSpace s2(ti * s.A * t, ti * s.B, s.C * t, s.D);
  const VectorXd w = log_grid(1e-2, 1e3, 40);
  const FrequencyResponse r1 = frequency_response(s, w), r2 = frequency_response(s2, w);
  for (Eigen::Index k = 0; k < w.size(); ++k) EXPECT_TRUE(CompareMatrices(r1.data[k], r2.data[k], 1e-9));
}

TEST(StateSpace, StaticGainHasNoStates) {
  MatrixXd d(2, 3);
  d << 1, 2, 3, 4, 5, 6;
  const StateSpace g = StateSpace::gain(d, 0.01);
  EXPECT_EQ(g.states(), 0);
  EXPECT_TRUE(CompareMatrices(evaluate(g, cd(0.3, 0.4)), d.cast<cd>(), 0.0));
}

TEST(StateSpace, ValidationNamesTheMatrix) {
  auto msg = [](auto f) {
    try {
      f();
    } catch (const std::invalid_argument& e) {
      return std::string(e.what());
    }
    return std::string("no exception");
  };
  EXPECT_THAT(msg([] { StateSpace(MatrixXd::Zero(2, 3), MatrixXd::Zero(2, 1), MatrixXd::Zero(1, 2), MatrixXd::Zero(1, 1)); }),
              HasSubstr("state_space.A: must be square, got 2x3"));
  EXPECT_THAT(msg([] { StateSpace(MatrixXd::Zero(2, 2), MatrixXd::Zero(3, 1), MatrixXd::Zero(1, 2), MatrixXd::Zero(1, 1)); }),
              HasSubstr("state_space.B: has 3 rows, A has 2"));
  EXPECT_THAT(msg([] { StateSpace(MatrixXd::Zero(2, 2), MatrixXd::Zero(2, 1), MatrixXd::Zero(1, 3), MatrixXd::Zero(1, 1)); }),
              HasSubstr("state_space.C: has 3 columns, A has 2"));
  EXPECT_THAT(msg([] { StateSpace(MatrixXd::Zero(2, 2), MatrixXd::Zero(2, 1), MatrixXd::Zero(1, 2), MatrixXd::Zero(2, 1)); }),
              HasSubstr("state_space.D: has 2 rows, C has 1"));
  EXPECT_THAT(msg([] { StateSpace(MatrixXd::Zero(2, 2), MatrixXd::Zero(2, 1), MatrixXd::Zero(1, 2), MatrixXd::Zero(1, 2)); }),
              HasSubstr("state_space.D: has 2 columns, B has 1"));
  EXPECT_THAT(msg([] {
                MatrixXd a = MatrixXd::Zero(2, 2);
                a(1, 0) = NAN;
                StateSpace(a, MatrixXd::Zero(2, 1), MatrixXd::Zero(1, 2), MatrixXd::Zero(1, 1));
              }),
              HasSubstr("state_space.A: entry (1,0) is not finite"));
  EXPECT_THAT(msg([] { StateSpace::gain(MatrixXd::Ones(1, 1), -1.0); }),
              HasSubstr("state_space.sample_time: must be finite and ≥ 0"));
  EXPECT_THAT(msg([] {
                VectorXd w(2);
                w << 1.0, 4000.0;
                frequency_response(StateSpace::gain(MatrixXd::Ones(1, 1), 1e-3), w);
              }),
              HasSubstr("frequencies[1]: frequency 4000 is above the Nyquist frequency"));
}

TEST(StateSpace, PoleCountSeparatesUnstableAndIntegrators) {
  MatrixXd a = MatrixXd::Zero(5, 5);
  a.diagonal() << 1.0, 0.5, -1.2, 1.0 + 1e-12, 0.2;  // discrete: z=1 twice, one outside (−1.2)
  const StateSpace s(a, MatrixXd::Ones(5, 1), MatrixXd::Ones(1, 5), MatrixXd::Zero(1, 1), 0.01);
  const PoleCount c = count_poles(s);
  EXPECT_EQ(c.integrators, 2);
  EXPECT_EQ(c.unstable, 1);
  EXPECT_EQ(c.other_boundary, 0);
  MatrixXd ac(3, 3);
  ac << 0, 0, 0, 0, 0, 2, 0, -2, 0;  // continuous: integrator and ±2j
  const StateSpace sc(ac, MatrixXd::Ones(3, 1), MatrixXd::Ones(1, 3), MatrixXd::Zero(1, 1));
  const PoleCount cc = count_poles(sc);
  EXPECT_EQ(cc.integrators, 1);
  EXPECT_EQ(cc.other_boundary, 2);
  EXPECT_EQ(cc.unstable, 0);
}

TEST(TransferFunction, RealisationHasTheSameResponse) {
  // (2s^2 + 3s + 1) / (s^3 + 4s^2 + 6s + 4), and a biproper discrete one.
  VectorXd num(3), den(4);
  num << 2, 3, 1;
  den << 1, 4, 6, 4;
  const TransferFunction tf(num, den);
  const StateSpace ss = to_state_space(tf);
  EXPECT_EQ(ss.states(), 3);
  for (double w : {0.01, 0.3, 1.0, 7.0, 300.0})
    EXPECT_TRUE(CompareMatrices(evaluate(ss, cd(0, w)), tf.evaluate(cd(0, w)), 1e-12));
  VectorXd nd(3), dd(3);
  nd << 1.0, -0.5, 0.06;
  dd << 2.0, -1.0, 0.18;
  const TransferFunction tfd(nd, dd, 0.1);
  const StateSpace ssd = to_state_space(tfd);
  for (double w : {0.01, 1.0, 30.0})
    EXPECT_TRUE(CompareMatrices(evaluate(ssd, frequency_point(w, 0.1)), tfd.evaluate(frequency_point(w, 0.1)), 1e-12));
}

TEST(TransferFunction, StateSpaceToTransferFunctionRoundTrip) {
  std::mt19937 rng(99);
  for (int trial = 0; trial < 10; ++trial) {
    const double ts = trial % 2 ? 0.01 : 0.0;
    const StateSpace s = random_system(rng, 1 + trial % 6, 2, 2, ts);
    const TransferFunction tf = to_transfer_function(s);
    for (double w : {0.05, 0.7, 5.0, 60.0}) {
      const cd p = frequency_point(w, ts);
      EXPECT_TRUE(CompareMatrices(tf.evaluate(p), evaluate(s, p), 1e-8));
    }
  }
}

TEST(TransferFunction, RejectsImproperAndEmpty) {
  auto msg = [](auto f) {
    try {
      f();
    } catch (const std::invalid_argument& e) {
      return std::string(e.what());
    }
    return std::string("no exception");
  };
  EXPECT_THAT(msg([] { TransferFunction(VectorXd::Ones(3), VectorXd::Ones(2)); }),
              HasSubstr("transfer_function.num[0][0]: improper: numerator degree 2 exceeds denominator degree 1"));
  EXPECT_THAT(msg([] { TransferFunction(VectorXd::Ones(1), VectorXd::Zero(2)); }),
              HasSubstr("transfer_function.den[0][0]: is the zero polynomial"));
}

TEST(Polynomial, FromRootsAndEvaluate) {
  VectorXcd r(3);
  r << cd(-1, 0), cd(-2, 1), cd(-2, -1);
  const VectorXd p = poly_from_roots(r);  // (s+1)(s²+4s+5) = s³ + 5s² + 9s + 5
  VectorXd expect(4);
  expect << 1, 5, 9, 5;
  EXPECT_TRUE(CompareMatrices(p, expect, 1e-14));
  EXPECT_NEAR(std::abs(poly_evaluate(p, cd(-2, 1))), 0.0, 1e-13);
  VectorXd a(2), b(2);
  a << 1, 1;
  b << 1, -1;
  VectorXd ab(3);
  ab << 1, 0, -1;
  EXPECT_TRUE(CompareMatrices(poly_multiply(a, b), ab, 0.0));
}

}  // namespace
}  // namespace fdtune
