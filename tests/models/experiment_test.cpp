#include "fdtune/models/experiment.h"
#include "fdtune/models/kinematic_compensation.h"

#include "test_utilities.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <chrono>
#include <cmath>
#include <complex>
#include <iostream>
#include <stdexcept>
#include <string>

namespace fdtune::models {
namespace {

using ::testing::HasSubstr;

const std::string kModelPath = std::string(FDTUNE_SOURCE_DIR) + "/models/cylindrical_arm.json";

CylindricalRigOptions fast_noise_free(const CylindricalArmParameters& p) {
  CylindricalRigOptions o;
  o.gains = default_driver_gains(p);
  o.quantize = false;                  // noise-free: the variance is the nonlinear distortion only
  o.simulation.fixed_step = 2.5e-4;    // one RK4 step per driver tick (checked in cylindrical_rig_test)
  o.simulation.dynamics = CylindricalArmSimulation::Dynamics::Compiled;  // Simbody-validated (cylindrical_arm_compiled_test)
  return o;
}

// The multisine FRF agrees with an independent stepped-sine measurement at
// 20 frequencies per channel at 3 operating points, within 3 estimated standard deviations or 1%
// where the (noise-free) variance is about zero. Every entry G(i, j) of the 3×3 FRF is checked;
// "1%" is relative to the largest entry of the stepped-sine column (the excited input), so that
// the weak θ couplings (~1e-4 of the diagonal) are not held to 1% of their own tiny size.
//
// The gears' kinematic error is switched off here: it is a static nonlinearity of the motor angle
// whose best linear approximation depends on the excitation's amplitude and spectrum (at these
// amplitudes it distorts the h channel by a few per cent differently for a multisine and a
// sinusoid), which would test the plant's nonlinearity rather than the estimator. The compensated
// rig is what the campaign measures (fdtune measure calibrates first).
void CompareMultisineWithSteppedSine(const CylindricalArmParameters& p, bool compensate, const std::string& label) {
  CylindricalRigPlant plant(p, fast_noise_free(p));
  if (compensate) {
    KinematicCalibrationOptions cal;
    plant.rig().set_compensation(kinematic_compensation(calibrate_kinematic_error(plant.rig(), cal)));
  }

  MultisineExperimentOptions ms;
  ms.period_samples = 500;  // 0.5 s: bins every 12.57 rad/s
  ms.max_bin = 160;         // up to 2011 rad/s
  // The lightest resonance (h channel near 100 rad/s at r = 0.55 m, ζ ≈ 0.02: decay time ≈ 0.5 s)
  // needs 3 s of discarded transient before leakage drops below the 1% the comparison resolves
  // (with 1.5 s the two methods still differed by 4% of |G| there).
  ms.transient_periods = 6;
  ms.periods = 2;
  ms.realisations = 3;
  ms.peak = Eigen::Vector3d(1e-4, 2e-4, 1e-4);  // m, rad, m: small against the gear's error period
  ms.seed = 11;

  SteppedSineOptions ss;
  ss.period_samples = ms.period_samples;
  ss.transient_periods = 6;
  ss.periods = 1;
  ss.amplitude = ms.peak / 4.0;

  // 20 test bins, roughly log-spaced over the excited band.
  const std::vector<Eigen::Index> bins = {1, 2, 3, 4, 6, 8, 10, 12, 14, 16, 18, 20, 24, 28, 34, 42, 55, 75, 110, 160};
  const std::vector<CampaignPoint> grid = default_cylindrical_grid(p.l1);
  const auto start = std::chrono::steady_clock::now();
  int checked = 0, by_sigma = 0;
  double worst_ratio = 0.0;
  for (std::size_t index : {std::size_t{0}, std::size_t{7}, std::size_t{14}}) {
    const CampaignPoint& point = grid[index];
    const MultisineMeasurement m = measure_multisine(plant, point.u0, ms);
    ASSERT_FALSE(m.saturated) << point.point.name;
    EXPECT_EQ(m.peak_used, ms.peak) << "no back-off expected at these amplitudes";
    ASSERT_EQ(m.estimate.variance.size(), m.estimate.response.size());
    bool saturated = true;
    const std::vector<Eigen::MatrixXcd> stepped = measure_stepped_sine(plant, point.u0, bins, ss, &saturated);
    EXPECT_FALSE(saturated);
    for (std::size_t k = 0; k < bins.size(); ++k) {
      const std::size_t b = static_cast<std::size_t>(bins[k] - 1);  // estimate bins are 1..max_bin
      const Eigen::MatrixXcd& g = m.estimate.response[b];
      const Eigen::MatrixXd& var = m.estimate.variance[b];
      for (Eigen::Index j = 0; j < 3; ++j) {
        const double column = stepped[k].col(j).cwiseAbs().maxCoeff();
        for (Eigen::Index i = 0; i < 3; ++i) {
          const double diff = std::abs(g(i, j) - stepped[k](i, j));
          const double sigma = std::sqrt(var(i, j));
          const double tol = std::max(3.0 * sigma, 0.01 * column);
          if (3.0 * sigma > 0.01 * column) ++by_sigma;
          worst_ratio = std::max(worst_ratio, diff / tol);
          ++checked;
          EXPECT_LE(diff, tol) << point.point.name << " bin " << bins[k] << " (" << m.estimate.frequencies[static_cast<Eigen::Index>(b)]
                               << " rad/s) G(" << i << "," << j << "): multisine " << g(i, j) << " vs stepped sine "
                               << stepped[k](i, j) << ", |diff| " << diff << " > tol " << tol << " (3σ " << 3 * sigma
                               << ", 1% of column " << 0.01 * column << ")";
        }
      }
    }
    // The measurement sees the plant: DC gain ≈ I and a resonance above 100 rad/s.
    EXPECT_NEAR(std::abs(m.estimate.response[0](0, 0)), 1.0, 0.05);
  }
  const double wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  std::cout << label << ": multisine vs stepped sine: " << checked << " entries, worst |diff|/tol " << worst_ratio << " ("
            << by_sigma << " entries with 3σ > 1% of the column); wall " << wall << " s\n";
  EXPECT_EQ(checked, 3 * 20 * 9);
}

TEST(Experiment, MultisineFrfAgreesWithSteppedSine) {
  CylindricalArmParameters p = load_cylindrical_arm(kModelPath);
  for (ArmJointParameters& j : p.joints) j.kinematic_error.clear();
  CompareMultisineWithSteppedSine(p, false, "gears without kinematic error");
}

// The same on the arm as the campaign measures it: with the kinematic error, calibrated and
// compensated first (its residual is ~1% of ε, so the excitation dependence nearly vanishes).
TEST(Experiment, MultisineFrfAgreesWithSteppedSineOnTheCompensatedArm) {
  CompareMultisineWithSteppedSine(load_cylindrical_arm(kModelPath), true, "compensated arm");
}

TEST(Experiment, DefaultGridIsThePapersFifteenPoints) {
  const std::vector<CampaignPoint> grid = default_cylindrical_grid(0.3);
  ASSERT_EQ(grid.size(), 15u);
  EXPECT_EQ(grid.front().point.name, "r150_h200");
  EXPECT_EQ(grid.back().point.name, "r550_h400");
  for (const CampaignPoint& c : grid) {
    EXPECT_EQ(c.u0[1], 0.0);
    EXPECT_EQ(c.point.scheduling.at("r"), c.u0[0]);
    EXPECT_EQ(c.point.scheduling.at("h"), c.u0[2]);
  }
}

// Too large a peak drives the torque limit; the procedure backs off and reports the peak it used.
TEST(Experiment, BacksOffTheMultisineAtTheTorqueLimit) {
  const CylindricalArmParameters p = load_cylindrical_arm(kModelPath);
  CylindricalRigPlant plant(p, fast_noise_free(p));
  MultisineExperimentOptions ms;
  ms.period_samples = 200;
  ms.transient_periods = 0;
  ms.periods = 1;
  ms.realisations = 1;
  ms.peak = Eigen::Vector3d(0.05, 1e-4, 1e-4);  // 50 mm broadband in r: far beyond 2 N·m
  ms.max_retries = 8;
  const MultisineMeasurement m = measure_multisine(plant, Eigen::Vector3d(0.35, 0.0, 0.3), ms);
  EXPECT_FALSE(m.saturated);
  EXPECT_LT(m.peak_used[0], 0.05 * 0.5) << "peak used " << m.peak_used[0];
}

TEST(Experiment, RejectsBadOptions) {
  const CylindricalArmParameters p = load_cylindrical_arm(kModelPath);
  CylindricalRigPlant plant(p, fast_noise_free(p));
  MultisineExperimentOptions ms;
  ms.peak = Eigen::Vector3d(1e-4, 1e-4, -1.0);
  try {
    measure_multisine(plant, Eigen::Vector3d(0.35, 0.0, 0.3), ms);
    FAIL() << "no exception";
  } catch (const std::invalid_argument& e) {
    EXPECT_THAT(e.what(), HasSubstr("peak[2]: must be finite and > 0, got -1"));
  }
  ms.peak = Eigen::Vector3d(1e-4, 1e-4, 1e-4);
  ms.period_samples = 501;
  EXPECT_THROW(measure_multisine(plant, Eigen::Vector3d(0.35, 0.0, 0.3), ms), std::invalid_argument);
  SteppedSineOptions ss;
  ss.amplitude = Eigen::Vector3d(1e-4, 1e-4, 1e-4);
  try {
    measure_stepped_sine(plant, Eigen::Vector2d(0.35, 0.3), {3}, ss);
    FAIL() << "no exception";
  } catch (const std::invalid_argument& e) {
    EXPECT_THAT(e.what(), HasSubstr("u0: expected 3 entries"));
  }
}

}  // namespace
}  // namespace fdtune::models

namespace fdtune::models {
namespace {

// The measured dynamics show what the robotic-arm paper's Fig. 5 shows — DC gain ≈ I,
// lightly damped resonances from about 100 rad/s up whose frequencies shift with r, strong r–h
// coupling and weak coupling with θ. Measured with the campaign itself at 3 reaches (h = l1).
TEST(Experiment, MeasuredFrfShowsThePapersFigure5Features) {
  const CylindricalArmParameters p = load_cylindrical_arm(kModelPath);
  CylindricalRigPlant plant(p, fast_noise_free(p));
  MultisineExperimentOptions ms;
  ms.period_samples = 1000;
  ms.max_bin = 300;  // up to 1885 rad/s
  ms.transient_periods = 3;
  ms.periods = 1;
  ms.realisations = 1;
  ms.peak = Eigen::Vector3d(1e-4, 2e-4, 1e-4);
  std::vector<CampaignPoint> grid;
  for (double r : {0.20, 0.35, 0.55}) {
    CampaignPoint c;
    c.point.name = "r" + std::to_string(static_cast<int>(r * 1000));
    c.point.scheduling = {{"r", r}};
    c.u0 = Eigen::Vector3d(r, 0.0, p.l1);
    grid.push_back(c);
  }
  const FrequencyResponseSet set = measure_campaign(plant, grid, ms, {"u_r", "u_theta", "u_h"}, {"r", "theta", "h"});
  const VectorXd w = set.frequencies_rad_s();
  std::vector<double> first_peak;
  for (std::size_t k = 0; k < set.operating_points.size(); ++k) {
    const auto& g = set.operating_points[k].response;
    // DC gain ≈ I at the lowest bin (6.3 rad/s).
    for (Eigen::Index i = 0; i < 3; ++i)
      for (Eigen::Index j = 0; j < 3; ++j) {
        const double expected = i == j ? 1.0 : 0.0;
        EXPECT_NEAR(std::abs(g[0](i, j)), expected, 0.05) << grid[k].point.name << " G(" << i << "," << j << ") at " << w(0) << " rad/s";
      }
    // Peaks of |G_hh| above 100 rad/s: the first lightly damped one (local max ≥ 2× |G(0)|).
    double peak_w = 0.0, peak = 0.0, rh = 0.0, hh = 0.0, theta_cross = 0.0, theta_diag = 0.0;
    for (Eigen::Index f = 1; f + 1 < w.size(); ++f) {
      const double m = std::abs(g[static_cast<std::size_t>(f)](2, 2));
      if (peak_w == 0.0 && w(f) >= 80.0 && m >= 2.0 && m >= std::abs(g[static_cast<std::size_t>(f - 1)](2, 2)) &&
          m >= std::abs(g[static_cast<std::size_t>(f + 1)](2, 2))) {
        peak_w = w(f);
        peak = m;
      }
    }
    for (const MatrixXcd& m : g) {
      rh = std::max(rh, std::max(std::abs(m(0, 2)), std::abs(m(2, 0))));
      hh = std::max(hh, std::abs(m(2, 2)));
      theta_diag = std::max(theta_diag, std::abs(m(1, 1)));
      theta_cross = std::max({theta_cross, std::abs(m(1, 0)), std::abs(m(1, 2)), std::abs(m(0, 1)), std::abs(m(2, 1))});
    }
    std::cout << grid[k].point.name << ": first h resonance " << peak_w << " rad/s (|G_hh| " << peak << "), max |G_rh| / max |G_hh| "
              << rh / hh << ", max θ coupling / max |G_θθ| " << theta_cross / theta_diag << "\n";
    EXPECT_GT(peak_w, 0.0) << grid[k].point.name << ": no lightly damped resonance above 80 rad/s";
    EXPECT_GT(rh / hh, 0.1) << grid[k].point.name << ": r–h coupling should be strong";
    EXPECT_LT(theta_cross / theta_diag, 0.02) << grid[k].point.name << ": θ coupling should be weak";
    first_peak.push_back(peak_w);
  }
  // The resonance moves with the reach r (more than 10% between r = 0.2 and 0.55 m).
  EXPECT_GT(std::abs(first_peak.front() - first_peak.back()) / first_peak.front(), 0.1)
      << "first h resonance at r = 0.2: " << first_peak.front() << " rad/s, at r = 0.55: " << first_peak.back();
}

}  // namespace
}  // namespace fdtune::models
