// PID tuning on plants with open-loop unstable poles, which their FRFs cannot show: the tuner's
// verdict against the closed-loop eigenvalues of the parametric plant with the tuned controller.
#include "fdtune/engine/discretize.h"
#include "fdtune/engine/interconnect.h"
#include "fdtune/engine/loop_analysis.h"
#include "fdtune/engine/synthesis/pid_tune.h"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <numbers>
#include <string>
#include <vector>

namespace fdtune::synthesis {
namespace {

constexpr double kTs = 1e-3;

/// 400 log-spaced frequencies from 0.1 rad/s to the Nyquist frequency.
VectorXd grid() {
  VectorXd w(400);
  const double hi = std::numbers::pi / kTs;
  for (Eigen::Index i = 0; i < w.size(); ++i) w(i) = 0.1 * std::pow(hi / 0.1, static_cast<double>(i) / (w.size() - 1));
  w(w.size() - 1) = hi;
  return w;
}

/// FRF set of the sampled models, one operating point each, on grid().
FrequencyResponseSet frf_of(const std::vector<StateSpace>& models) {
  const VectorXd w = grid();
  FrequencyResponseSet set;
  set.sample_time = kTs;
  set.frequencies.assign(w.data(), w.data() + w.size());
  for (Eigen::Index i = 0; i < models.front().inputs(); ++i) set.inputs.push_back("u" + std::to_string(i + 1));
  for (Eigen::Index i = 0; i < models.front().outputs(); ++i) set.outputs.push_back("y" + std::to_string(i + 1));
  for (std::size_t p = 0; p < models.size(); ++p) {
    OperatingPointResponse op;
    op.point.name = "p" + std::to_string(p);
    op.response = frequency_response(models[p], w).data;
    set.operating_points.push_back(std::move(op));
  }
  return set;
}

/// Closed-loop eigenvalues of feedback(P K, I) (negative feedback) all inside the unit circle.
bool closed_loop_stable(const StateSpace& plant, const StateSpace& controller, double* radius = nullptr) {
  const Eigen::Index n = plant.outputs();
  const StateSpace closed = feedback(series(controller, plant), StateSpace::gain(MatrixXd::Identity(n, n), kTs));
  const VectorXcd poles = closed.poles();
  double r = 0;
  for (Eigen::Index i = 0; i < poles.size(); ++i) r = std::max(r, std::abs(poles(i)));
  if (radius) *radius = r;
  return r < 1.0;
}

/// Zero-order-hold samples of g/(s − a) for the given a (a > 0: one unstable pole each).
std::vector<StateSpace> first_order_family(const std::vector<double>& poles, double g) {
  std::vector<StateSpace> out;
  for (double a : poles)
    out.push_back(discretize(StateSpace(MatrixXd::Constant(1, 1, a), MatrixXd::Constant(1, 1, 1.0),
                                        MatrixXd::Constant(1, 1, g), MatrixXd::Zero(1, 1)),
                             kTs));
  return out;
}

/// Coupled 2×2 plant: axis 1 is g/(s − a) (unstable), axis 2 is g/(s + 5); each input also drives
/// the other axis's state with weight 0.2.
std::vector<StateSpace> coupled_family(const std::vector<double>& poles, double g) {
  std::vector<StateSpace> out;
  for (double a : poles) {
    MatrixXd am(2, 2), b(2, 2);
    am << a, 0, 0, -5;
    b << 1, 0.2, 0.2, 1;
    out.push_back(discretize(StateSpace(am, b, g * MatrixXd::Identity(2, 2), MatrixXd::Zero(2, 2)), kTs));
  }
  return out;
}

struct UnstableCase {
  std::string name;
  std::vector<StateSpace> models;
};

// A PI(D) tuned for a 30 rad/s crossover stabilises g/(s − a) for a ≤ 4 rad/s (the loop gain is
// far above one where the unstable pole acts). The Nyquist count is then one counter-clockwise
// encirclement per unstable plant pole; a verdict that does not count the plant's pole rejects
// this controller and accepts a detuned one that no longer stabilises.
TEST(PidTune, UnstablePlantPolesEnterTheStabilityVerdict) {
  const std::vector<UnstableCase> cases{{"siso", first_order_family({1.0, 2.0, 4.0}, 1.0)},
                                        {"coupled 2x2", coupled_family({1.0, 2.0, 4.0}, 1.0)}};
  for (const UnstableCase& c : cases) {
    const FrequencyResponseSet frf = frf_of(c.models);
    const PidTuneResult pid = tune_pid(frf, 30.0, 60.0, PlantPoles{.unstable = 1, .integrators = 0});
    std::printf("%s: stable %d, kp_scale %g, gain_scale %g, kp %g ki %g kd %g\n", c.name.c_str(), pid.stable,
                pid.kp_scale, pid.gain_scale, pid.axes[0].kp, pid.axes[0].ki, pid.axes[0].kd);
    for (std::size_t p = 0; p < c.models.size(); ++p) {
      double radius = 0;
      const bool eig = closed_loop_stable(c.models[p], pid.controller, &radius);
      EXPECT_TRUE(eig) << c.name << " point " << p << ": closed-loop spectral radius " << radius;
    }
    EXPECT_TRUE(pid.stable) << c.name;
    // The controller as tuned already stabilises: no detuning.
    EXPECT_EQ(pid.kp_scale, 1.0) << c.name;
    EXPECT_EQ(pid.gain_scale, 1.0) << c.name;
  }
}


// An unstable pole above the crossover: the PI(D) for 30 rad/s that stabilises the stable-sign
// plant g/(s + a) does not stabilise g/(s − a), and no detuning of it does (lower gain only moves
// the crossover further below the pole). The tuner must say so, and the eigenvalues agree.
TEST(PidTune, UnstablePoleAboveTheCrossoverIsNotStabilised) {
  for (double a : {60.0, 100.0, 200.0}) {
    const std::vector<StateSpace> stable_sign = first_order_family({-a}, 1.0);
    const PidTuneResult ok = tune_pid(frf_of(stable_sign), 30.0, 60.0);
    EXPECT_TRUE(ok.stable) << "a " << a;
    EXPECT_TRUE(closed_loop_stable(stable_sign[0], ok.controller)) << "a " << a;

    const std::vector<StateSpace> unstable = first_order_family({a}, 1.0);
    const PidTuneResult pid = tune_pid(frf_of(unstable), 30.0, 60.0, PlantPoles{.unstable = 1});
    double radius = 0;
    const bool eig = closed_loop_stable(unstable[0], pid.controller, &radius);
    std::printf("a %g: stable-sign plant stable %d; unstable plant: verdict %d, eigenvalues %d (radius %.6f), kp %g ki %g kd %g\n",
                a, ok.stable, pid.stable, eig, radius, pid.axes[0].kp, pid.axes[0].ki, pid.axes[0].kd);
    EXPECT_EQ(pid.stable, eig) << "a " << a << ": spectral radius " << radius;
  }
}

}  // namespace
}  // namespace fdtune::synthesis
