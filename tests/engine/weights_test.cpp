#include "fdtune/engine/weights.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include <cmath>
#include <functional>
#include <numbers>
#include <stdexcept>

#include "test_utilities.h"

namespace fdtune {
namespace {

using nlohmann::json;
using test::CompareMatrices;
using test::CompareScalars;
using ::testing::HasSubstr;
constexpr double kPi = std::numbers::pi;

VectorXd grid(double ts = 0.0) {
  VectorXd w(7);
  if (ts > 0.0) {
    w << 0.01, 0.3, 1.0, 3.0, 10.0, 0.5 * kPi / ts, 0.99 * kPi / ts;
  } else {
    w << 0.01, 0.3, 1.0, 3.0, 10.0, 100.0, 1e4;
  }
  return w;
}

/// Closed form evaluated on the same grid: f(x) with x = jω (continuous) or exp(jωTs) (discrete).
VectorXcd closed_form(const VectorXd& w, double ts, const std::function<cd(cd)>& f) {
  VectorXcd out(w.size());
  for (Eigen::Index k = 0; k < w.size(); ++k) out(k) = f(ts > 0.0 ? std::polar(1.0, w(k) * ts) : cd(0.0, w(k)));
  return out;
}

VectorXcd respond(const json& spec, const VectorXd& w) { return evaluate_weight(make_weight(spec), w); }

TEST(Weights, Constant) {
  const VectorXd w = grid();
  const VectorXcd r = respond(json{{"type", "constant"}, {"gain", -2.5}}, w);
  EXPECT_TRUE(CompareMatrices(r, VectorXcd::Constant(w.size(), cd(-2.5, 0.0)), 1e-15));
}

TEST(Weights, IntegratorAndDoubleIntegrator) {
  const double ts = 1e-3;
  const VectorXd w = grid(ts);
  EXPECT_TRUE(CompareMatrices(respond(json{{"type", "integrator"}, {"sample_time", ts}}, w),
                              closed_form(w, ts, [](cd z) { return z / (z - 1.0); }), 1e-12));
  EXPECT_TRUE(CompareMatrices(respond(json{{"type", "double_integrator"}, {"sample_time", ts}}, w),
                              closed_form(w, ts, [](cd z) { return 1.0 / ((z - 1.0) * (z - 1.0)); }), 1e-12));
}

TEST(Weights, LowpassContinuous) {
  const VectorXd w = grid();
  const double wc = 7.0, k = 3.0, z = 0.3;
  EXPECT_TRUE(CompareMatrices(respond(json{{"type", "lowpass1"}, {"cutoff_rad_s", wc}, {"gain", k}}, w),
                              closed_form(w, 0.0, [&](cd s) { return k * wc / (s + wc); }), 1e-13));
  EXPECT_TRUE(CompareMatrices(
      respond(json{{"type", "lowpass2"}, {"cutoff_rad_s", wc}, {"damping", z}, {"gain", k}}, w),
      closed_form(w, 0.0, [&](cd s) { return k * wc * wc / (s * s + 2.0 * z * wc * s + wc * wc); }), 1e-13));
  EXPECT_TRUE(CompareMatrices(
      respond(json{{"type", "lowpass2"}, {"cutoff_rad_s", wc}, {"damping", z}, {"gain", k}, {"inverse", true}}, w),
      closed_form(w, 0.0, [&](cd s) { return (s * s + 2.0 * z * wc * s + wc * wc) / (k * wc * wc); }), 1e-13));
  // |W(j wc)| = k / (2ζ) for the second-order low-pass.
  const VectorXd at_wc = VectorXd::Constant(1, wc);
  EXPECT_TRUE(CompareScalars(
      std::abs(respond(json{{"type", "lowpass2"}, {"cutoff_rad_s", wc}, {"damping", z}, {"gain", k}}, at_wc)(0)),
      k / (2.0 * z), 1e-14));
}

TEST(Weights, LowpassTustinPrewarped) {
  const double ts = 1e-3, wc = 300.0, k = 2.0, zeta = 0.4;
  const VectorXd w = grid(ts);
  const double c = wc / std::tan(wc * ts / 2.0);
  auto s_of = [&](cd z) { return c * (z - 1.0) / (z + 1.0); };
  EXPECT_TRUE(CompareMatrices(
      respond(json{{"type", "lowpass1"}, {"cutoff_rad_s", wc}, {"gain", k}, {"sample_time", ts}}, w),
      closed_form(w, ts, [&](cd z) { return k * wc / (s_of(z) + wc); }), 1e-12));
  EXPECT_TRUE(CompareMatrices(
      respond(json{{"type", "lowpass2"}, {"cutoff_rad_s", wc}, {"damping", zeta}, {"gain", k}, {"sample_time", ts}},
              w),
      closed_form(w, ts,
                  [&](cd z) {
                    const cd s = s_of(z);
                    return k * wc * wc / (s * s + 2.0 * zeta * wc * s + wc * wc);
                  }),
      1e-11));
  // Prewarping: the discrete weight equals the continuous one exactly at the cutoff.
  const VectorXd at_wc = VectorXd::Constant(1, wc);
  const cd d = respond(json{{"type", "lowpass1"}, {"cutoff_rad_s", wc}, {"gain", k}, {"sample_time", ts}}, at_wc)(0);
  const cd ct = respond(json{{"type", "lowpass1"}, {"cutoff_rad_s", wc}, {"gain", k}}, at_wc)(0);
  EXPECT_TRUE(CompareScalars(std::abs(d), std::abs(ct), 1e-13));
  EXPECT_TRUE(CompareScalars(std::abs(d), k / std::sqrt(2.0), 1e-13));
}

TEST(Weights, InverseTimesWeightIsOne) {
  for (double ts : {0.0, 2e-3}) {
    const VectorXd w = grid(ts);
    for (const char* type : {"lowpass1", "lowpass2"}) {
      json spec = {{"type", type}, {"cutoff_rad_s", 50.0}, {"damping", 0.7}, {"gain", 4.0}, {"sample_time", ts}};
      if (std::string(type) == "lowpass1") spec.erase("damping");
      const VectorXcd a = respond(spec, w);
      spec["inverse"] = true;
      const VectorXcd b = respond(spec, w);
      EXPECT_TRUE(CompareMatrices(a.cwiseProduct(b), VectorXcd::Ones(w.size()), 1e-12)) << type << " Ts=" << ts;
    }
  }
}

TEST(Weights, NotchDepthAndWidthFollowEq24And25) {
  const double w1 = 20.0, w2 = 45.0, eb = 0.5, em = 0.05;
  const json spec = {{"type", "notch"}, {"omega_min_rad_s", w1}, {"omega_max_rad_s", w2}, {"eps_bar", eb},
                     {"eps_max", em}};
  const TransferFunction tf = make_weight(spec);
  const double alpha = (w2 - w1) / eb * std::sqrt((1.0 - eb * eb) / (1.0 - em * em));
  const VectorXd num = (VectorXd(3) << 1.0, alpha, w1 * w2).finished();
  const VectorXd den = (VectorXd(3) << 1.0, em * alpha, w1 * w2).finished();
  EXPECT_TRUE(CompareMatrices(tf.num[0][0], num, 1e-15));
  EXPECT_TRUE(CompareMatrices(tf.den[0][0], den, 1e-15));

  const double w0 = std::sqrt(w1 * w2);
  const VectorXd pts = (VectorXd(4) << w1, w0, w2, 1e5).finished();
  const VectorXcd r = evaluate_weight(tf, pts);
  // Depth: |W(jω0)| = 1/ε_max (the notch imposed on S by W·S ≤ γ).
  EXPECT_TRUE(CompareScalars(std::abs(r(1)), 1.0 / em, 1e-13));
  // Width: the band edges ω_min, ω_max (geometric mean ω0) see the same gain, the value implied by eq. (25):
  // |W|² = (1 + ρ)/(1 + ε_max² ρ), ρ = α²/(ω_max-ω_min)² = (1-ε̄²)/(ε̄²(1-ε_max²)).
  const double rho = (1.0 - eb * eb) / (eb * eb * (1.0 - em * em));
  const double edge = std::sqrt((1.0 + rho) / (1.0 + em * em * rho));
  EXPECT_TRUE(CompareScalars(std::abs(r(0)), edge, 1e-13));
  EXPECT_TRUE(CompareScalars(std::abs(r(2)), edge, 1e-13));
  // ... which tends to 1/ε̄ for ε_max ≪ ε̄ (here within ε_max²·(1/ε̄² - 1)/2 relative).
  EXPECT_TRUE(CompareScalars(edge, 1.0 / eb, 0.5 * em * em * (1.0 / (eb * eb) - 1.0) * 1.01));
  EXPECT_TRUE(CompareScalars(std::abs(r(3)), 1.0, 1e-6));

  // Discretised (prewarped at ω0): the depth is kept exactly.
  json dspec = spec;
  dspec["sample_time"] = 1e-3;
  const VectorXcd rd = respond(dspec, VectorXd::Constant(1, w0));
  EXPECT_TRUE(CompareScalars(std::abs(rd(0)), 1.0 / em, 1e-11));
}

TEST(Weights, ProductIsProductOfFactors) {
  const double ts = 1e-3;
  const VectorXd w = grid(ts);
  const json a = {{"type", "lowpass1"}, {"cutoff_rad_s", 80.0}, {"gain", 2.0}};
  const json b = {{"type", "integrator"}};
  const json c = {{"type", "notch"}, {"omega_min_rad_s", 100.0}, {"omega_max_rad_s", 200.0}, {"eps_bar", 0.3},
                  {"eps_max", 0.1}};
  const json prod = {{"type", "product"}, {"factors", {a, b, c}}, {"sample_time", ts}};
  json as = a, bs = b, cs = c;
  as["sample_time"] = ts;
  bs["sample_time"] = ts;
  cs["sample_time"] = ts;
  const VectorXcd expected = respond(as, w).cwiseProduct(respond(bs, w)).cwiseProduct(respond(cs, w));
  // The expanded polynomials of a product with a pole at z = 1 are ill-conditioned at θ = ωTs → 0 (here
  // θ = 1e-5 next to lightly scaled factors: ~eps/(θ·|r(1)|) ≈ 1e-7); the error falls as 1/θ.
  EXPECT_TRUE(CompareMatrices(respond(prod, w), expected, 1e-6));
  EXPECT_TRUE(CompareMatrices(respond(prod, w).tail(w.size() - 2), expected.tail(w.size() - 2), 1e-9));
}

TEST(Weights, TransferFunctionKinds) {
  const VectorXd wc = grid();
  const json s_tf = {{"type", "tf"}, {"num", {2.0, 3.0}}, {"den", {1.0, 0.5, 4.0}}};
  EXPECT_TRUE(CompareMatrices(respond(s_tf, wc),
                              closed_form(wc, 0.0, [](cd s) { return (2.0 * s + 3.0) / (s * s + 0.5 * s + 4.0); }),
                              1e-14));
  const double ts = 0.01;
  const VectorXd wd = grid(ts);
  const json z_tf = {{"type", "tf"}, {"num", {1.0, -0.5}}, {"den", {1.0, -1.2, 0.5}}, {"sample_time", ts}};
  EXPECT_TRUE(CompareMatrices(respond(z_tf, wd),
                              closed_form(wd, ts, [](cd z) { return (z - 0.5) / (z * z - 1.2 * z + 0.5); }), 1e-13));
  // Continuous coefficients with a sample time: plain Tustin s = (2/Ts)(z-1)/(z+1).
  json s_d = s_tf;
  s_d["sample_time"] = ts;
  s_d["domain"] = "s";
  EXPECT_TRUE(CompareMatrices(respond(s_d, wd), closed_form(wd, ts,
                                                            [&](cd z) {
                                                              const cd s = 2.0 / ts * (z - 1.0) / (z + 1.0);
                                                              return (2.0 * s + 3.0) / (s * s + 0.5 * s + 4.0);
                                                            }),
                              1e-12));
}

std::string error_of(const json& spec, const std::string& field = "weights.T") {
  try {
    make_weight(spec, field);
  } catch (const std::invalid_argument& e) {
    return e.what();
  }
  return "<no exception>";
}

TEST(Weights, Rejections) {
  const json lp = {{"type", "lowpass1"}, {"cutoff_rad_s", 10.0}};
  EXPECT_THAT(error_of(json::array()), HasSubstr("weights.T: must be an object"));
  EXPECT_THAT(error_of(json{{"gain", 1.0}}), HasSubstr("weights.T.type: is required"));
  EXPECT_THAT(error_of(json{{"type", 3}}), HasSubstr("weights.T.type: must be a string, got 3"));
  EXPECT_THAT(error_of(json{{"type", "bandpass"}}), HasSubstr("weights.T.type: unknown weight type \"bandpass\""));
  EXPECT_THAT(error_of(json{{"type", "constant"}, {"gain", 1.0}, {"gian", 2.0}}),
              HasSubstr("weights.T.gian: unknown key for a weight of type \"constant\""));
  EXPECT_THAT(error_of(json{{"type", "constant"}}), HasSubstr("weights.T.gain: is required"));
  EXPECT_THAT(error_of(json{{"type", "constant"}, {"gain", "2"}}), HasSubstr("weights.T.gain: must be a number"));
  EXPECT_THAT(error_of(json{{"type", "product"},
                            {"factors", {json{{"type", "constant"}, {"gain", 1.0}},
                                         json{{"type", "lowpass1"}, {"cutoff_rad_s", -3}}}}}),
              HasSubstr("weights.T.factors[1].cutoff_rad_s: must be positive, got -3"));
  EXPECT_THAT(error_of(json{{"type", "lowpass2"}, {"cutoff_rad_s", 10.0}, {"damping", 0.0}}),
              HasSubstr("weights.T.damping: must be positive, got 0"));
  EXPECT_THAT(error_of(json{{"type", "lowpass2"}, {"cutoff_rad_s", 10.0}}), HasSubstr("weights.T.damping: is required"));
  json g0 = lp;
  g0["gain"] = 0.0;
  EXPECT_THAT(error_of(g0), HasSubstr("weights.T.gain: must be nonzero, got 0"));
  json inv = lp;
  inv["inverse"] = "yes";
  EXPECT_THAT(error_of(inv), HasSubstr("weights.T.inverse: must be true or false, got \"yes\""));
  json nyq = lp;
  nyq["sample_time"] = 0.5;
  EXPECT_THAT(error_of(nyq), HasSubstr("weights.T.cutoff_rad_s: must be below the Nyquist frequency"));
  json neg_ts = lp;
  neg_ts["sample_time"] = -1.0;
  EXPECT_THAT(error_of(neg_ts), HasSubstr("weights.T.sample_time: must be ≥ 0 (0 = continuous), got -1"));
  EXPECT_THAT(error_of(json{{"type", "integrator"}}),
              HasSubstr("weights.T.sample_time: a weight of type \"integrator\" (z/(z-1)) is discrete and needs "
                        "sample_time > 0, got 0"));
  EXPECT_THAT(error_of(json{{"type", "double_integrator"}, {"sample_time", 0.0}}),
              HasSubstr("weights.T.sample_time: a weight of type \"double_integrator\""));
  const json notch = {{"type", "notch"}, {"omega_min_rad_s", 20.0}, {"omega_max_rad_s", 45.0}, {"eps_bar", 0.5},
                      {"eps_max", 0.05}};
  json n1 = notch;
  n1["omega_max_rad_s"] = 20.0;
  EXPECT_THAT(error_of(n1), HasSubstr("weights.T.omega_max_rad_s: must exceed omega_min_rad_s = 20, got 20"));
  json n2 = notch;
  n2["eps_bar"] = 1.0;
  EXPECT_THAT(error_of(n2), HasSubstr("weights.T.eps_bar: must be in (0, 1), got 1"));
  json n3 = notch;
  n3["eps_max"] = 0.6;
  EXPECT_THAT(error_of(n3), HasSubstr("weights.T.eps_max: must be below eps_bar = 0.5 (eq. 25), got 0.6"));
  json n4 = notch;
  n4["eps_max"] = 0.0;
  EXPECT_THAT(error_of(n4), HasSubstr("weights.T.eps_max: must be positive, got 0"));
  json n5 = notch;
  n5.erase("omega_min_rad_s");
  EXPECT_THAT(error_of(n5), HasSubstr("weights.T.omega_min_rad_s: is required"));
  json n6 = notch;
  n6["sample_time"] = 0.1;
  EXPECT_THAT(error_of(n6), HasSubstr("weights.T.omega_max_rad_s: must be below the Nyquist frequency"));
  EXPECT_THAT(error_of(json{{"type", "product"}, {"factors", json::array()}}),
              HasSubstr("weights.T.factors: must be a non-empty array of weights"));
  EXPECT_THAT(error_of(json{{"type", "product"}}), HasSubstr("weights.T.factors: is required"));
  EXPECT_THAT(error_of(json{{"type", "product"},
                            {"factors", {json{{"type", "integrator"}, {"sample_time", 0.01}}, lp}}}),
              HasSubstr("weights.T.factors[1].sample_time: is 0 but factors[0] has 0.01"));
  EXPECT_THAT(error_of(json{{"type", "tf"}, {"num", json::array()}, {"den", {1.0}}}),
              HasSubstr("weights.T.num: must be a non-empty array of numbers"));
  EXPECT_THAT(error_of(json{{"type", "tf"}, {"num", {1.0, "x"}}, {"den", {1.0}}}),
              HasSubstr("weights.T.num[1]: must be a number, got \"x\""));
  EXPECT_THAT(error_of(json{{"type", "tf"}, {"num", {1.0}}}), HasSubstr("weights.T.den: is required"));
  EXPECT_THAT(error_of(json{{"type", "tf"}, {"num", {1.0}}, {"den", {0.0, 0.0}}}),
              HasSubstr("weights.T.den: must not be identically zero"));
  EXPECT_THAT(error_of(json{{"type", "tf"}, {"num", {1.0}}, {"den", {1.0}}, {"domain", "w"}}),
              HasSubstr("weights.T.domain: must be \"s\" or \"z\", got \"w\""));
  EXPECT_THAT(error_of(json{{"type", "tf"}, {"num", {1.0}}, {"den", {1.0}}, {"domain", "z"}}),
              HasSubstr("weights.T.sample_time: a weight of type \"tf\" (coefficients in z) is discrete"));
  EXPECT_THAT(error_of(json{{"type", "tf"}, {"num", {1.0, 0.0, 0.0}}, {"den", {1.0, 0.5}}, {"sample_time", 0.1}}),
              HasSubstr("weights.T.num: degree 2 exceeds the degree 1 of den (non-causal in z)"));

  // evaluate_weight: grid above Nyquist and a non-SISO weight.
  const TransferFunction d = make_weight(json{{"type", "integrator"}, {"sample_time", 0.1}});
  try {
    evaluate_weight(d, VectorXd::Constant(1, 40.0));
    ADD_FAILURE() << "no exception";
  } catch (const std::invalid_argument& e) {
    EXPECT_THAT(std::string(e.what()), HasSubstr("frequencies[0]: frequency 40 is above the Nyquist frequency"));
  }
  TransferFunction mimo = d;
  mimo.num[0].push_back(mimo.num[0][0]);
  mimo.den[0].push_back(mimo.den[0][0]);
  try {
    evaluate_weight(mimo, VectorXd::Constant(1, 1.0));
    ADD_FAILURE() << "no exception";
  } catch (const std::invalid_argument& e) {
    EXPECT_THAT(std::string(e.what()), HasSubstr("weight: must be SISO, got 1x2"));
  }
}

}  // namespace
}  // namespace fdtune
