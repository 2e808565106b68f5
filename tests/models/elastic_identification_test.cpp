// Closed-loop identification of the simulated elastic arm (elastic-joint paper, Section III):
// the FRF u → θ from the campaign agrees with the arm's linearisation, the gray-box fit recovers
// the simulator's K, F_v, F_vm, and the uncertainty weight overbounds Δ_G.
#include "fdtune/models/elastic_identification.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <chrono>
#include <cmath>
#include <iostream>
#include <numbers>
#include <stdexcept>
#include <string>

namespace fdtune::models {
namespace {

using ::testing::HasSubstr;
using identification::FlexibleParameters;

const std::string kModelPath = std::string(FDTUNE_SOURCE_DIR) + "/models/elastic_arm.json";
constexpr double kPi = std::numbers::pi;

double seconds_since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

// A quick campaign: short periods, two realisations, the given configurations.
ElasticIdentificationOptions quick_options(std::vector<Vector2> configurations) {
  ElasticIdentificationOptions o;
  o.configurations = std::move(configurations);
  o.period_samples = 1024;
  o.realisations = 2;
  return o;
}

// With r = 0 the PD loop holds the rest point (θ stays within an encoder count of θ0).
TEST(ElasticArmClosedLoop, HoldsTheRestPointWithoutReference) {
  const ElasticArmParameters p = load_elastic_arm(kModelPath);
  ElasticArmClosedLoop loop(p, p, {}, {});
  loop.reset(Eigen::Vector2d(0.3, -0.5));
  const Eigen::VectorXd theta0 = loop.output();
  double drift = 0.0;
  for (int k = 0; k < 500; ++k) drift = std::max(drift, (loop.step(Eigen::Vector2d::Zero()) - theta0).cwiseAbs().maxCoeff());
  EXPECT_LE(drift, 2.0 * 2.0 * kPi / p.joints[0].encoder_counts);
  EXPECT_FALSE(loop.saturated());
  EXPECT_THROW(loop.step(Eigen::VectorXd::Zero(3)), std::invalid_argument);
}

// Ideal encoders, small excitation: the estimated FRF at a bent configuration is the
// linearised sampled model with the simulator's true flexible parameters (the joint input-output
// estimate from closed-loop data has no feedback bias).
TEST(ElasticIdentification, FrfMatchesTheLinearisedModel) {
  const ElasticArmParameters p = load_elastic_arm(kModelPath);
  const auto worst_error = [&](double peak) {
    ElasticIdentificationOptions o = quick_options({{0.4, -0.7}});
    o.plant.quantize = false;
    o.reference_peak = {peak, peak};
    const auto t0 = std::chrono::steady_clock::now();
    const ElasticIdentification id = identify_elastic_arm(p, p, o);
    EXPECT_EQ(id.frf.operating_points.size(), 1u);
    EXPECT_EQ(id.frf.operating_points[0].point.scheduling.at("q1"), 0.4);
    EXPECT_EQ(id.frf.operating_points[0].point.scheduling.at("q2"), -0.7);
    EXPECT_FALSE(id.saturated);
    const VectorXd w = id.frf.frequencies_rad_s();
    EXPECT_NEAR(w[0], 2 * kPi * 0.5, 2 * kPi / (1024 * 4e-3));
    EXPECT_LE(w[w.size() - 1], 2 * kPi * 50.0);
    const std::vector<MatrixXcd> model = identification::elastic_joint_response(id.models[0], flexible_parameters(p), w);
    double worst = 0.0;
    Eigen::Index at = 0;
    for (Eigen::Index k = 0; k < w.size(); ++k) {
      const MatrixXcd& g = id.frf.operating_points[0].response[static_cast<std::size_t>(k)];
      const MatrixXcd& m = model[static_cast<std::size_t>(k)];
      const double e = (g - m).norm() / m.norm();
      if (e > worst) worst = e, at = k;
    }
    std::cout << "reference peak " << peak << " rad/s²: max excursion " << id.max_excursion << " rad, worst relative FRF error "
              << worst << " at " << w[at] / (2 * kPi) << " Hz over " << w.size() << " bins (" << seconds_since(t0) << " s wall)\n";
    return worst;
  };
  const double e1 = worst_error(5.0), e2 = worst_error(2.5);
  // What is left is the nonlinearity: it shrinks with the amplitude, faster than linearly since
  // on the odd bins of an odd multisine only odd-order distortions appear (O(amplitude²)).
  EXPECT_LT(e1, 1e-3);
  EXPECT_GT(e1 / e2, 1.6);
}

// Acceptance (the paper's settings at the nominal configuration: N_p = 2^12, 6 realisations per
// joint, 0.5-50 Hz odd bins, quantised encoders, seeded): the fit of eq. 15-16 weighted by 1/σ̂
// from a start 30-40 % off gives K within 5 % and F_v, F_vm within 30 % of the simulator's values.
TEST(ElasticIdentification, GrayBoxFitRecoversTheSimulatorsFlexibleParameters) {
  const ElasticArmParameters p = load_elastic_arm(kModelPath);
  ElasticIdentificationOptions o;
  o.configurations = {{0.0, 0.0}};
  o.seed = 11;
  const auto t0 = std::chrono::steady_clock::now();
  const ElasticIdentification id = identify_elastic_arm(p, p, o);
  std::cout << "campaign: " << seconds_since(t0) << " s wall, max excursion " << id.max_excursion << " rad, "
            << id.frf.nf() << " bins\n";
  ASSERT_FALSE(id.saturated);
  const FlexibleParameters truth = flexible_parameters(p);
  const FlexibleParameters start{truth.stiffness * 1.3, truth.joint_friction * 0.6, truth.motor_friction * 1.4};
  const identification::GrayBoxFitResult fit = fit_elastic_arm(id, 0, start);
  std::cout << "fit: " << identification::to_string(fit.status) << " after " << fit.iterations << " iterations, cost "
            << fit.initial_cost << " -> " << fit.cost << " over " << fit.residuals << " terms\n";
  EXPECT_NE(fit.status, identification::GrayBoxFitStatus::MaxIterations);
  const char* names[] = {"K", "F_v", "F_vm"};
  const VectorXd* fitted[] = {&fit.parameters.stiffness, &fit.parameters.joint_friction, &fit.parameters.motor_friction};
  const VectorXd* expected[] = {&truth.stiffness, &truth.joint_friction, &truth.motor_friction};
  const double tolerance[] = {0.05, 0.30, 0.30};
  for (int k = 0; k < 3; ++k)
    for (Eigen::Index j = 0; j < 2; ++j) {
      const double rel = (*fitted[k])[j] / (*expected[k])[j] - 1.0;
      std::cout << names[k] << "_" << j + 1 << ": fitted " << (*fitted[k])[j] << ", true " << (*expected[k])[j] << " ("
                << 100 * rel << " %)\n";
      EXPECT_LT(std::abs(rel), tolerance[k]) << names[k] << "_" << j + 1;
    }
}

// Δ_G around the nominal configuration from a quick three-configuration campaign, and W_Δ of
// order 4 per joint overbounding it on every measured sample, stable and minimum phase.
TEST(ElasticIdentification, UncertaintyWeightOverboundsTheMeasuredVariation) {
  const ElasticArmParameters p = load_elastic_arm(kModelPath);
  const ElasticIdentificationOptions o = quick_options({{0.0, 0.0}, {kPi / 2, 0.0}, {0.0, -kPi / 2}});
  const ElasticIdentification id = identify_elastic_arm(p, p, o);
  ASSERT_EQ(id.frf.operating_points.size(), 3u);
  for (const OperatingPointResponse& op : id.frf.operating_points) ASSERT_EQ(op.variance.size(), op.response.size());
  const identification::AdditiveUncertainty du = identification::additive_uncertainty(id.frf, configuration_name({0.0, 0.0}));
  EXPECT_EQ(du.others.size(), 2u);
  for (Eigen::Index j = 0; j < 2; ++j) {
    const VectorXd bound = du.entry(j, j);
    identification::UncertaintyWeightOptions wo;
    wo.order = 4;
    const identification::UncertaintyWeight wd = identification::fit_uncertainty_weight(du.frequencies, bound, wo);
    std::cout << "joint " << j + 1 << ": max Δ_G " << bound.maxCoeff() << ", W_Δ/Δ_G in [" << wd.min_ratio << ", " << wd.max_ratio
              << "], log RMS " << wd.log_rms << "\n";
    ASSERT_EQ(wd.poles.size(), 4);
    ASSERT_EQ(wd.zeros.size(), 4);
    for (const cd& s : wd.poles) EXPECT_LT(s.real(), 0.0);
    for (const cd& s : wd.zeros) EXPECT_LT(s.real(), 0.0);
    for (Eigen::Index k = 0; k < bound.size(); ++k)
      EXPECT_GE(std::abs(wd.weight.evaluate(cd(0.0, du.frequencies[k]))(0, 0)), bound[k]) << "joint " << j + 1 << ", bin " << k;
  }
}

TEST(ElasticIdentification, RejectsBadOptionsNamingThem) {
  const ElasticArmParameters p = load_elastic_arm(kModelPath);
  const auto message = [&](const ElasticIdentificationOptions& o) {
    try {
      identify_elastic_arm(p, p, o);
    } catch (const std::invalid_argument& e) {
      return std::string(e.what());
    }
    return std::string("<nothing thrown>");
  };
  ElasticIdentificationOptions o = quick_options({{0.0, 0.0}});
  o.realisations = 1;
  EXPECT_THAT(message(o), HasSubstr("realisations"));
  o = quick_options({});
  EXPECT_THAT(message(o), HasSubstr("configurations"));
  o = quick_options({{0.0, 0.0}});
  o.max_frequency_hz = 130.0;
  EXPECT_THAT(message(o), HasSubstr("max_frequency_hz"));
  o = quick_options({{0.0, 0.0}});
  o.reference_peak[1] = 0.0;
  EXPECT_THAT(message(o), HasSubstr("reference_peak[1]"));
}

}  // namespace
}  // namespace fdtune::models
