// Gray-box fit of the flexible parameters (elastic-joint eq. 15-16) and the additive uncertainty
// with its overbounding weight (Section III-D), on synthetic data with known answers.
#include "fdtune/engine/discretize.h"
#include "fdtune/engine/identification/elastic_joint.h"
#include "fdtune/engine/identification/uncertainty.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>
#include <iostream>
#include <numbers>
#include <random>
#include <stdexcept>
#include <string>

namespace fdtune::identification {
namespace {

using ::testing::HasSubstr;
constexpr double kTs = 4e-3;
constexpr double kPi = std::numbers::pi;

// A two-joint rest point with plausible rigid values (kg·m², N·m/rad); `bend` changes the
// configuration-dependent terms like a different arm pose.
ElasticJointLinearModel two_joint_model(double bend = 0.0) {
  ElasticJointLinearModel m;
  const double c = std::cos(bend);
  m.link_inertia = (MatrixXd(2, 2) << 0.55 + 0.3 * c, 0.09 + 0.15 * c, 0.09 + 0.15 * c, 0.092).finished();
  m.gravity_stiffness = (MatrixXd(2, 2) << -2.0 * c, -0.8, -0.8, -0.6 * c).finished();
  m.motor_inertia = (VectorXd(2) << 1.0, 0.1).finished();
  m.command_gain = m.link_inertia;
  m.command_gain.diagonal() += m.motor_inertia;
  m.inner_stiffness = (MatrixXd(2, 2) << -1.5 * c, -0.7, -0.7, -0.5 * c).finished();
  m.sample_time = kTs;
  return m;
}

FlexibleParameters paper_values() {
  return {(VectorXd(2) << 699.7, 645.0).finished(), (VectorXd(2) << 1.79, 0.42).finished(),
          (VectorXd(2) << 41.44, 5.41).finished()};
}

// The odd bins of a 4096-sample period at 4 ms over 0.5-50 Hz (rad/s).
VectorXd odd_grid() {
  std::vector<double> w;
  const double step = 2 * kPi / (4096 * kTs);
  for (int l = 1; l < 2048; l += 2)
    if (l * step >= 2 * kPi * 0.5 && l * step <= 2 * kPi * 50) w.push_back(l * step);
  return Eigen::Map<VectorXd>(w.data(), static_cast<Eigen::Index>(w.size()));
}

double worst_relative_error(const FlexibleParameters& a, const FlexibleParameters& b) {
  const auto rel = [](const VectorXd& x, const VectorXd& y) { return ((x - y).array() / y.array()).abs().maxCoeff(); };
  return std::max({rel(a.stiffness, b.stiffness), rel(a.joint_friction, b.joint_friction), rel(a.motor_friction, b.motor_friction)});
}

// The discrete model is Σ: with a rigid joint (K → ∞), no friction and an exact inner loop, it is
// the ZOH double integrator per joint (with the sample delay of G(z) = C(zI−A)⁻¹B).
TEST(ElasticJointSystem, StiffLimitIsTheSampledDoubleIntegrator) {
  ElasticJointLinearModel m = two_joint_model();
  m.gravity_stiffness.setZero();
  m.inner_stiffness.setZero();
  const FlexibleParameters p{(VectorXd(2) << 1e9, 1e9).finished(), (VectorXd(2) << 1e-9, 1e-9).finished(),
                             (VectorXd(2) << 1e-9, 1e-9).finished()};
  const VectorXd w = (VectorXd(3) << 1.0, 5.0, 20.0).finished();
  const std::vector<MatrixXcd> g = elastic_joint_response(m, p, w);
  for (Eigen::Index k = 0; k < w.size(); ++k) {
    const cd z = std::exp(cd(0.0, w[k] * kTs));
    const cd di = kTs * kTs * (z + 1.0) / (2.0 * (z - 1.0) * (z - 1.0));  // ZOH of 1/s²
    EXPECT_LT(std::abs(g[static_cast<std::size_t>(k)](0, 0) / di - 1.0), 1e-4) << w[k];
    EXPECT_LT(std::abs(g[static_cast<std::size_t>(k)](1, 1) / di - 1.0), 1e-4) << w[k];
    EXPECT_LT(std::abs(g[static_cast<std::size_t>(k)](0, 1) / di), 1e-4) << w[k];
  }
}

// Noise-free synthetic data from the model itself: the fit returns the parameters (all three
// weightings; variances given as a smooth function of |G| so the weights vary over 4 decades).
TEST(GrayBoxFit, RecoversTheParametersFromNoiseFreeData) {
  const FlexibleParameters truth = paper_values();
  GrayBoxData d;
  d.model = two_joint_model();
  d.frequencies = odd_grid();
  d.response = elastic_joint_response(d.model, truth, d.frequencies);
  for (const MatrixXcd& g : d.response) d.variance.push_back(1e-4 * g.cwiseAbs2() + MatrixXd::Constant(2, 2, 1e-16));
  const FlexibleParameters start{truth.stiffness * 1.25, truth.joint_friction * 0.6, truth.motor_friction * 1.5};
  for (GrayBoxWeighting weighting :
       {GrayBoxWeighting::InverseStandardDeviation, GrayBoxWeighting::InverseLogVariance, GrayBoxWeighting::Uniform}) {
    GrayBoxFitOptions o;
    o.weighting = weighting;
    const GrayBoxFitResult r = fit_flexible_parameters({d}, start, o);
    const double err = worst_relative_error(r.parameters, truth);
    std::cout << "weighting " << static_cast<int>(weighting) << ": " << to_string(r.status) << " after " << r.iterations
              << " iterations, cost " << r.initial_cost << " -> " << r.cost << ", worst relative parameter error " << err << "\n";
    EXPECT_NE(r.status, GrayBoxFitStatus::MaxIterations);
    EXPECT_LT(err, 1e-6);
    EXPECT_LT(r.cost, 1e-12 * r.initial_cost);
    EXPECT_EQ(r.residuals, 4u * static_cast<std::size_t>(d.frequencies.size()));
  }
}

// Several rest points share the parameters; the continuous-inner-loop variant fits as well.
TEST(GrayBoxFit, FitsSeveralPointsJointlyWithAContinuousInnerLoop) {
  const FlexibleParameters truth = paper_values();
  std::vector<GrayBoxData> data;
  for (double bend : {0.0, 1.0}) {
    GrayBoxData d;
    d.model = two_joint_model(bend);
    d.model.inner_loop = InnerLoopSampling::Continuous;
    d.frequencies = odd_grid();
    d.response = elastic_joint_response(d.model, truth, d.frequencies);
    data.push_back(d);
  }
  GrayBoxFitOptions o;
  o.off_diagonal = false;
  const FlexibleParameters start{truth.stiffness * 0.8, truth.joint_friction * 1.4, truth.motor_friction * 0.7};
  const GrayBoxFitResult r = fit_flexible_parameters(data, start, o);
  EXPECT_LT(worst_relative_error(r.parameters, truth), 1e-6);
  EXPECT_EQ(r.residuals, 2u * 2u * static_cast<std::size_t>(data[0].frequencies.size()));
}

TEST(GrayBoxFit, RejectsBadInputNamingTheField) {
  GrayBoxData d;
  d.model = two_joint_model();
  d.frequencies = odd_grid();
  d.response = elastic_joint_response(d.model, paper_values(), d.frequencies);
  const auto message = [](auto&& f) {
    try {
      f();
    } catch (const std::invalid_argument& e) {
      return std::string(e.what());
    }
    return std::string("<nothing thrown>");
  };
  FlexibleParameters bad = paper_values();
  bad.stiffness[1] = -1.0;
  EXPECT_THAT(message([&] { fit_flexible_parameters({d}, bad); }), HasSubstr("initial.stiffness[1]"));
  GrayBoxData short_data = d;
  short_data.response.pop_back();
  EXPECT_THAT(message([&] { fit_flexible_parameters({short_data}, paper_values()); }), HasSubstr("data[0].response"));
  GrayBoxData bad_model = d;
  bad_model.model.motor_inertia[0] = 0.0;
  EXPECT_THAT(message([&] { fit_flexible_parameters({bad_model}, paper_values()); }), HasSubstr("data[0].model: motor_inertia[0]"));
  EXPECT_THAT(message([&] { fit_flexible_parameters({}, paper_values()); }), HasSubstr("data: "));
}

// ---------------------------------------------------------------------------------------------

// A FRF set of the synthetic two-joint model at several bends (point 0: the nominal one).
FrequencyResponseSet configuration_set(const std::vector<double>& bends) {
  FrequencyResponseSet s;
  s.sample_time = kTs;
  const VectorXd w = odd_grid();
  s.frequencies.assign(w.data(), w.data() + w.size());
  s.inputs = {"u1", "u2"};
  s.outputs = {"theta1", "theta2"};
  for (std::size_t i = 0; i < bends.size(); ++i) {
    OperatingPointResponse p;
    p.point = {"bend" + std::to_string(i), {{"bend", bends[i]}}};
    p.response = elastic_joint_response(two_joint_model(bends[i]), paper_values(), w);
    s.operating_points.push_back(p);
  }
  return s;
}

TEST(AdditiveUncertainty, IsTheEntryWiseMaximumOverTheOtherPoints) {
  const FrequencyResponseSet s = configuration_set({0.0, 0.8, -0.8, 1.5});
  const AdditiveUncertainty all = additive_uncertainty(s, "bend0");
  const AdditiveUncertainty two = additive_uncertainty(s, "bend0", {"bend1", "bend3"});
  EXPECT_EQ(all.others.size(), 3u);
  ASSERT_EQ(all.bound.size(), s.frequencies.size());
  for (std::size_t k = 0; k < s.frequencies.size(); k += 37)
    for (Eigen::Index i = 0; i < 2; ++i)
      for (Eigen::Index j = 0; j < 2; ++j) {
        const cd g0 = s.operating_points[0].response[k](i, j);
        double expect_all = 0.0;
        for (std::size_t p = 1; p < 4; ++p) expect_all = std::max(expect_all, std::abs(g0 - s.operating_points[p].response[k](i, j)));
        const double expect_two = std::max(std::abs(g0 - s.operating_points[1].response[k](i, j)),
                                           std::abs(g0 - s.operating_points[3].response[k](i, j)));
        EXPECT_DOUBLE_EQ(all.bound[k](i, j), expect_all);
        EXPECT_DOUBLE_EQ(two.bound[k](i, j), expect_two);
      }
  // Around a given G0 over every point: with G0 = Ĝ at bend0 it is the same bound (bend0 adds
  // zeros); with G0 = 1.1·Ĝ(bend0) every entry is at least 0.1·|Ĝ(bend0)|.
  const AdditiveUncertainty same = additive_uncertainty(s, s.operating_points[0].response, "G0");
  std::vector<MatrixXcd> scaled = s.operating_points[0].response;
  for (MatrixXcd& g : scaled) g *= 1.1;
  const AdditiveUncertainty around = additive_uncertainty(s, scaled, "1.1 G0");
  EXPECT_EQ(same.others.size(), 4u);
  EXPECT_EQ(around.nominal, "1.1 G0");
  for (std::size_t k = 0; k < s.frequencies.size(); ++k) {
    EXPECT_EQ(same.bound[k], all.bound[k]);
    EXPECT_TRUE((around.bound[k].array() >= 0.1 * s.operating_points[0].response[k].cwiseAbs().array() * (1 - 1e-12)).all());
  }
  scaled.pop_back();
  EXPECT_THROW(additive_uncertainty(s, scaled, "short"), std::invalid_argument);
  EXPECT_THROW(additive_uncertainty(s, "nominal"), std::invalid_argument);
  EXPECT_THROW(additive_uncertainty(s, "bend0", {"bend0"}), std::invalid_argument);
}

// W_Δ of every order overbounds Δ_G of each joint at every sample, is stable and minimum phase
// with the requested number of poles and zeros, and stays so after Tustin discretisation.
TEST(UncertaintyWeight, OverboundsTheUncertaintyAndIsStableMinimumPhase) {
  const FrequencyResponseSet s = configuration_set({0.0, 0.8, -0.8, 1.5});
  const AdditiveUncertainty du = additive_uncertainty(s, "bend0");
  for (Eigen::Index joint = 0; joint < 2; ++joint) {
    const VectorXd bound = du.entry(joint, joint);
    for (int order : {1, 2, 3, 5}) {
      UncertaintyWeightOptions o;
      o.order = order;
      const UncertaintyWeight wd = fit_uncertainty_weight(du.frequencies, bound, o);
      ASSERT_EQ(wd.poles.size(), order);
      ASSERT_EQ(wd.zeros.size(), order);
      for (const cd& p : wd.poles) EXPECT_LT(p.real(), 0.0) << "pole " << p;
      for (const cd& z : wd.zeros) EXPECT_LT(z.real(), 0.0) << "zero " << z;
      double worst = 1e300;
      for (Eigen::Index k = 0; k < bound.size(); ++k) {
        const double mag = std::abs(wd.weight.evaluate(cd(0.0, du.frequencies[k]))(0, 0));
        EXPECT_GE(mag, bound[k]) << "joint " << joint << " order " << order << " at " << du.frequencies[k] << " rad/s";
        worst = std::min(worst, mag / bound[k]);
      }
      std::cout << "joint " << joint + 1 << ", order " << order << ": min |W|/Δ " << worst << ", max " << wd.max_ratio
                << ", log RMS " << wd.log_rms << " (" << wd.iterations << " iterations)\n";
      EXPECT_GE(wd.min_ratio, 1.0);
      EXPECT_NEAR(wd.min_ratio, worst, 1e-9);
      const StateSpace discrete = discretize(to_state_space(wd.weight), kTs, {DiscretizationMethod::Tustin, 0.0});
      EXPECT_TRUE(discrete.is_stable());
      EXPECT_EQ(discrete.states(), order);
    }
  }
}

// On a bound that is itself a stable minimum-phase second-order weight the fit of order 2 is
// tight (the conservatism comes only from the model class).
TEST(UncertaintyWeight, IsTightOnABoundOfItsOwnClass) {
  const VectorXd w = odd_grid();
  const TransferFunction truth((VectorXd(3) << 0.5, 3.0, 200.0).finished(), (VectorXd(3) << 1.0, 8.0, 400.0).finished());
  VectorXd bound(w.size());
  for (Eigen::Index k = 0; k < w.size(); ++k) bound[k] = std::abs(truth.evaluate(cd(0.0, w[k]))(0, 0));
  const UncertaintyWeight wd = fit_uncertainty_weight(w, bound, {});
  std::cout << "own class: max |W|/Δ " << wd.max_ratio << ", log RMS " << wd.log_rms << "\n";
  EXPECT_GE(wd.min_ratio, 1.0);
  EXPECT_LT(wd.max_ratio, 1.0 + 1e-4);
}

TEST(UncertaintyWeight, RejectsBadInputNamingTheField) {
  const VectorXd w = (VectorXd(3) << 1.0, 2.0, 3.0).finished();
  UncertaintyWeightOptions o;
  o.order = 0;
  EXPECT_THROW(fit_uncertainty_weight(w, VectorXd::Ones(3), o), std::invalid_argument);
  try {
    fit_uncertainty_weight(w, (VectorXd(3) << 1.0, -1.0, 1.0).finished());
    ADD_FAILURE() << "no exception";
  } catch (const std::invalid_argument& e) {
    EXPECT_THAT(e.what(), HasSubstr("bound[1]"));
  }
  EXPECT_THROW(fit_uncertainty_weight(w, VectorXd::Zero(3)), std::invalid_argument);
  EXPECT_THROW(fit_uncertainty_weight(w, VectorXd::Ones(2)), std::invalid_argument);
}

}  // namespace
}  // namespace fdtune::identification
