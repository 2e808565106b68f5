// Golden comparison against GNU Octave 7.3 / control 3.4 (tests/golden/octave_golden.json, produced
// by scripts/golden/make_golden.m). Responses must agree to 1e-8 relative, margins to 1e-6.
// scripts/golden/check_golden.py verifies the golden data themselves against 40-digit recomputation
// (Octave is within 8e-10 on responses and 7e-10 on margins, so the tolerances test fdtune).
//
// Conventions on the Octave side (see the script header):
//  - freqresp/sigma evaluate C (sI - A)^{-1} B + D at s = jω or z = exp(jωTs), like fdtune.
//  - margin returns the gain margin as an absolute gain and the phase margin in degrees;
//    w_gain is the phase crossover (∠L = -180°), w_phase the gain crossover (|L| = 1).
//  - balred is not implemented in control 3.4; the data come from
//    btamodred(G, nr, 'method', 'sr', 'alpha', -1e-8 (or 1 - 1e-8), 'equil', false):
//    square-root balanced truncation of the alpha-stable part, unstable part kept — the same
//    definition as fdtune::balanced_truncation with margin 1e-8.
//  - hsvd uses its default 'offset' 1e-8 (Hankel singular values of the stable part).
//  - feedback(G, K, sign): y = G (u + sign·K y), like fdtune::feedback.
//  - lft(P, K, nu, ny) closes the last nu inputs and last ny outputs of P with positive feedback,
//    nu = K outputs, ny = K inputs: F_l(P, K) = P11 + P12 K (I - P22 K)^{-1} P21 = fdtune::lower_lft.

#include "fdtune/engine/analysis.h"
#include "fdtune/engine/discretize.h"
#include "fdtune/engine/interconnect.h"
#include "fdtune/engine/lti.h"
#include "fdtune/engine/reduction.h"
#include "test_utilities.h"

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <limits>
#include <numbers>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>

namespace {

using fdtune::cd;
using fdtune::FrequencyResponse;
using fdtune::MatrixXcd;
using fdtune::MatrixXd;
using fdtune::StateSpace;
using fdtune::VectorXd;
using fdtune::test::CompareMatrices;
using fdtune::test::CompareScalars;
using fdtune::test::Tolerance;
using json = nlohmann::json;

constexpr double kResponseTol = 1e-8;
constexpr double kMarginTol = 1e-6;

const json& golden() {
  static const json data = [] {
    const std::string path = std::string(FDTUNE_SOURCE_DIR) + "/tests/golden/octave_golden.json";
    std::ifstream in(path);
    if (!in) throw std::runtime_error("cannot open golden data " + path);
    return json::parse(in);
  }();
  return data;
}

/// A JSON number, or the strings "Inf", "-Inf", "NaN" the script writes for non-finite values.
double number(const json& v) {
  if (v.is_number()) return v.get<double>();
  const std::string s = v.get<std::string>();
  if (s == "Inf") return std::numeric_limits<double>::infinity();
  if (s == "-Inf") return -std::numeric_limits<double>::infinity();
  if (s == "NaN") return std::numeric_limits<double>::quiet_NaN();
  throw std::runtime_error("golden data: not a number: " + s);
}

VectorXd vector(const json& v) {
  VectorXd out(static_cast<Eigen::Index>(v.size()));
  for (Eigen::Index i = 0; i < out.size(); ++i) out(i) = number(v[static_cast<std::size_t>(i)]);
  return out;
}

/// Array of rows → rows×cols matrix (rows may be an empty array when rows == 0).
MatrixXd matrix(const json& v, Eigen::Index rows, Eigen::Index cols) {
  MatrixXd out(rows, cols);
  if (static_cast<Eigen::Index>(v.size()) != rows) throw std::runtime_error("golden data: row count mismatch");
  for (Eigen::Index i = 0; i < rows; ++i) {
    const json& row = v[static_cast<std::size_t>(i)];
    if (static_cast<Eigen::Index>(row.size()) != cols) throw std::runtime_error("golden data: column count mismatch");
    for (Eigen::Index j = 0; j < cols; ++j) out(i, j) = number(row[static_cast<std::size_t>(j)]);
  }
  return out;
}

StateSpace system(const std::string& name) {
  const json& s = golden().at("systems").at(name);
  const Eigen::Index nx = s.at("nx").get<Eigen::Index>();
  const Eigen::Index nu = s.at("nu").get<Eigen::Index>();
  const Eigen::Index ny = s.at("ny").get<Eigen::Index>();
  return StateSpace(matrix(s.at("A"), nx, nx), matrix(s.at("B"), nx, nu), matrix(s.at("C"), ny, nx),
                    matrix(s.at("D"), ny, nu), number(s.at("Ts")));
}

/// {"re": nf×ny×nu, "im": nf×ny×nu} → nf complex matrices.
std::vector<MatrixXcd> response(const json& h) {
  const json& re = h.at("re");
  const json& im = h.at("im");
  std::vector<MatrixXcd> out;
  for (std::size_t k = 0; k < re.size(); ++k) {
    const Eigen::Index ny = static_cast<Eigen::Index>(re[k].size());
    const Eigen::Index nu = ny == 0 ? 0 : static_cast<Eigen::Index>(re[k][0].size());
    const MatrixXd r = matrix(re[k], ny, nu);
    const MatrixXd i = matrix(im[k], ny, nu);
    MatrixXcd m(ny, nu);
    m.real() = r;
    m.imag() = i;
    out.push_back(m);
  }
  return out;
}

/// Largest error of a function family and the case where it occurs (for the summary line).
struct Worst {
  double value = 0.0;
  std::string where;
  void update(double err, const std::string& name) {
    if (!(err <= value)) {
      value = err;
      where = name;
    }
  }
};

/// Norm-wise relative error per frequency: ‖G_k - H_k‖_F ≤ tol·‖H_k‖_F for every k (absolute if
/// H_k = 0). On failure prints the worst frequency with both matrices. `worst` records the largest
/// error seen, attributed to `name`.
::testing::AssertionResult CompareResponses(const FrequencyResponse& actual, const VectorXd& w,
                                            const std::vector<MatrixXcd>& expected, double tol, Worst& worst,
                                            const std::string& name) {
  if (actual.size() != w.size() || actual.data.size() != expected.size()) {
    return ::testing::AssertionFailure() << "grid size " << actual.size() << " vs " << w.size();
  }
  double local = 0.0;
  std::size_t at = 0;
  for (std::size_t k = 0; k < expected.size(); ++k) {
    if (actual.data[k].rows() != expected[k].rows() || actual.data[k].cols() != expected[k].cols()) {
      return ::testing::AssertionFailure() << "size " << actual.data[k].rows() << "x" << actual.data[k].cols()
                                           << " vs " << expected[k].rows() << "x" << expected[k].cols();
    }
    const double scale = expected[k].norm();
    const double err = (actual.data[k] - expected[k]).norm() / (scale > 0.0 ? scale : 1.0);
    if (!(err <= local)) {  // NaN counts as worst
      local = err;
      at = k;
    }
  }
  std::ostringstream where;
  where << name << " at w = " << w(static_cast<Eigen::Index>(at));
  worst.update(local, where.str());
  if (local <= tol) return ::testing::AssertionSuccess();
  std::ostringstream os;
  os.precision(17);
  os << "worst relative error " << local << " > " << tol << " at w[" << at << "] = " << w(static_cast<Eigen::Index>(at))
     << " rad/s\nfdtune =\n"
     << actual.data[at] << "\noctave =\n"
     << expected[at];
  return ::testing::AssertionFailure() << os.str();
}

std::string name_of(const json& item, const char* key = "system") { return item.at(key).get<std::string>(); }

void report(const char* family, const Worst& worst, double tol) {
  std::printf("[golden] %-22s worst error %.3e (tol %.0e): %s\n", family, worst.value, tol, worst.where.c_str());
}

TEST(GoldenOctave, DataCoverSisoMimoContinuousDiscrete) {
  const json& g = golden();
  EXPECT_EQ(g.at("schema").get<std::string>(), "fdtune.golden.octave/1");
  EXPECT_FALSE(g.at("octave_version").get<std::string>().empty());
  EXPECT_FALSE(g.at("control_version").get<std::string>().empty());
  int siso_c = 0, siso_d = 0, mimo_c = 0, mimo_d = 0;
  Eigen::Index max_order = 0, min_order = 1000;
  for (const json& item : g.at("freqresp")) {
    const StateSpace sys = system(name_of(item));
    const bool siso = sys.inputs() == 1 && sys.outputs() == 1;
    const bool mimo = sys.inputs() == 3 && sys.outputs() == 3;
    if (siso) ++(sys.is_discrete() ? siso_d : siso_c);
    if (mimo) ++(sys.is_discrete() ? mimo_d : mimo_c);
    max_order = std::max(max_order, sys.states());
    min_order = std::min(min_order, sys.states());
  }
  EXPECT_GE(siso_c + siso_d + mimo_c + mimo_d, 20);
  EXPECT_GE(siso_c, 3);
  EXPECT_GE(siso_d, 3);
  EXPECT_GE(mimo_c, 3);
  EXPECT_GE(mimo_d, 3);
  EXPECT_EQ(min_order, 1);
  EXPECT_EQ(max_order, 12);
}

TEST(GoldenOctave, FrequencyResponseMatchesFreqresp) {
  Worst worst;
  for (const json& item : golden().at("freqresp")) {
    const std::string label = name_of(item);
    SCOPED_TRACE(label);
    const VectorXd w = vector(item.at("w"));
    const FrequencyResponse fr = fdtune::frequency_response(system(label), w);
    EXPECT_TRUE(CompareResponses(fr, w, response(item.at("H")), kResponseTol, worst, label));
  }
  report("frequency_response", worst, kResponseTol);
}

TEST(GoldenOctave, SingularValuesMatchSigma) {
  Worst worst;
  for (const json& item : golden().at("sigma")) {
    const std::string label = name_of(item);
    SCOPED_TRACE(label);
    const VectorXd w = vector(item.at("w"));
    const MatrixXd sv = fdtune::singular_values(fdtune::frequency_response(system(label), w));
    const json& expected = item.at("sv");
    ASSERT_EQ(sv.cols(), static_cast<Eigen::Index>(expected.size()));
    for (Eigen::Index k = 0; k < sv.cols(); ++k) {
      const VectorXd e = vector(expected[static_cast<std::size_t>(k)]);
      ASSERT_EQ(sv.rows(), e.size());
      // Singular values are accurate relative to the largest one at that frequency.
      const VectorXd a = sv.col(k) / e(0);
      const VectorXd b = e / e(0);
      const double err = (a - b).cwiseAbs().maxCoeff();
      worst.update(err, label + " at w = " + std::to_string(w(k)));
      EXPECT_TRUE(CompareMatrices(a, b, kResponseTol, Tolerance::Absolute)) << "w = " << w(k) << " rad/s, sigma_1 = " << e(0);
    }
  }
  report("singular_values", worst, kResponseTol);
}

TEST(GoldenOctave, MarginsMatchOctaveMargin) {
  Worst worst;
  std::string label;
  auto track = [&](double a, double b, const char* what) {
    worst.update(std::abs(a - b) / std::max(std::abs(a), std::abs(b)), label + " " + what);
    return CompareScalars(a, b, kMarginTol);
  };
  for (const json& item : golden().at("margin")) {
    label = name_of(item);
    SCOPED_TRACE(label);
    const StateSpace loop = system(label);
    const fdtune::Margins m = fdtune::margins(loop);
    const double gm = number(item.at("gain_margin"));
    const double pm = number(item.at("phase_margin_deg"));
    const double w_gain = number(item.at("w_gain"));
    const double w_phase = number(item.at("w_phase"));
    EXPECT_TRUE(track(m.gain_margin, gm, "GM")) << "gain margin (absolute)";
    EXPECT_TRUE(track(m.gain_margin_db, 20.0 * std::log10(gm), "GM dB")) << "gain margin (dB)";
    EXPECT_TRUE(track(m.phase_crossover_rad_s, w_gain, "w_pc")) << "phase crossover frequency";
    EXPECT_TRUE(track(m.phase_margin_deg, pm, "PM")) << "phase margin (deg)";
    EXPECT_TRUE(track(m.crossover_rad_s, w_phase, "w_gc")) << "gain crossover frequency";
    // Octave has no delay margin; derived from its values: PM (rad) / crossover (s, or samples).
    const double delay = pm * std::numbers::pi / 180.0 / w_phase;
    EXPECT_TRUE(track(m.delay_margin_s, delay, "DM")) << "delay margin (s) from PM/w_c";
    if (loop.is_discrete()) {
      EXPECT_TRUE(track(m.delay_margin_samples, delay / loop.sample_time, "DM samples")) << "delay margin (samples)";
    }
  }
  report("margins", worst, kMarginTol);
}

TEST(GoldenOctave, MinimalRealizationMatchesMinreal) {
  Worst worst;
  for (const json& item : golden().at("minreal")) {
    const std::string label = name_of(item);
    SCOPED_TRACE(label);
    const StateSpace sys = system(label);
    const StateSpace r = fdtune::minimal_realization(sys);
    EXPECT_EQ(r.states(), item.at("order").get<Eigen::Index>()) << "Octave minreal order";
    EXPECT_EQ(r.states(), item.at("expected_order").get<Eigen::Index>()) << "order by construction";
    EXPECT_EQ(r.sample_time, sys.sample_time);
    const VectorXd w = vector(item.at("w"));
    EXPECT_TRUE(
        CompareResponses(fdtune::frequency_response(r, w), w, response(item.at("H")), kResponseTol, worst, label));
  }
  report("minimal_realization", worst, kResponseTol);
}

TEST(GoldenOctave, HankelSingularValuesMatchHsvd) {
  Worst worst;
  for (const json& item : golden().at("hsvd")) {
    const std::string label = name_of(item);
    SCOPED_TRACE(label);
    const VectorXd hsv = fdtune::hankel_singular_values(system(label));
    const VectorXd expected = vector(item.at("hsv"));
    ASSERT_EQ(hsv.size(), expected.size()) << "stable order";
    // Relative to each value, with a floor of 1e-4·σ_1 for the smallest ones (whose accuracy is
    // limited to about eps·σ_1·cond by any algorithm).
    for (Eigen::Index i = 0; i < hsv.size(); ++i) {
      const double scale = std::max(expected(i), 1e-4 * expected(0));
      worst.update(std::abs(hsv(i) - expected(i)) / scale, label + " sigma_" + std::to_string(i + 1));
      EXPECT_TRUE(CompareScalars(hsv(i), expected(i), kResponseTol, kResponseTol * 1e-4 * expected(0)))
          << "sigma_" << i + 1;
    }
  }
  report("hankel_singular_values", worst, kResponseTol);
}

TEST(GoldenOctave, BalancedTruncationMatchesBtamodredSquareRoot) {
  Worst worst;
  for (const json& item : golden().at("balred")) {
    const std::string label = name_of(item);
    SCOPED_TRACE(label);
    const StateSpace sys = system(label);
    const Eigen::Index order = item.at("order").get<Eigen::Index>();
    const fdtune::BalancedTruncationResult r = fdtune::balanced_truncation(sys, order);
    EXPECT_EQ(r.reduced.states(), order);
    EXPECT_EQ(r.unstable_states, item.at("unstable_order").get<Eigen::Index>());
    const VectorXd hsv = vector(item.at("hsv"));
    ASSERT_EQ(r.hankel_singular_values.size(), hsv.size());
    EXPECT_TRUE(CompareMatrices(r.hankel_singular_values / hsv(0), hsv / hsv(0), kResponseTol, Tolerance::Absolute));
    const Eigen::Index kept = order - r.unstable_states;
    EXPECT_TRUE(CompareScalars(r.error_bound, 2.0 * hsv.tail(hsv.size() - kept).sum(), 1e-8));
    const VectorXd w = vector(item.at("w"));
    EXPECT_TRUE(
        CompareResponses(fdtune::frequency_response(r.reduced, w), w, response(item.at("H")), kResponseTol, worst, label));
  }
  report("balanced_truncation", worst, kResponseTol);
}

TEST(GoldenOctave, DiscretizeMatchesC2d) {
  Worst worst;
  for (const json& item : golden().at("c2d")) {
    const std::string method = item.at("method").get<std::string>();
    const double ts = number(item.at("Ts"));
    std::ostringstream label;
    label << name_of(item) << " " << method << " Ts=" << ts;
    SCOPED_TRACE(label.str());
    fdtune::DiscretizationOptions options;
    if (method == "zoh") {
      options.method = fdtune::DiscretizationMethod::ZeroOrderHold;
    } else {
      ASSERT_TRUE(method == "tustin" || method == "prewarp") << method;
      options.method = fdtune::DiscretizationMethod::Tustin;
      options.prewarp_rad_s = number(item.at("prewarp_rad_s"));
    }
    const StateSpace d = fdtune::discretize(system(name_of(item)), ts, options);
    EXPECT_EQ(d.sample_time, ts);
    const VectorXd w = vector(item.at("w"));
    EXPECT_TRUE(CompareResponses(fdtune::frequency_response(d, w), w, response(item.at("H")), kResponseTol, worst,
                                 label.str()));
  }
  report("discretize", worst, kResponseTol);
}

TEST(GoldenOctave, FeedbackMatchesFeedback) {
  Worst worst;
  for (const json& item : golden().at("feedback")) {
    const int sign = item.at("sign").get<int>();
    const std::string label =
        name_of(item, "plant") + " / " + name_of(item, "controller") + " sign " + std::to_string(sign);
    SCOPED_TRACE(label);
    const StateSpace cl =
        fdtune::feedback(system(name_of(item, "plant")), system(name_of(item, "controller")), sign);
    const VectorXd w = vector(item.at("w"));
    EXPECT_TRUE(
        CompareResponses(fdtune::frequency_response(cl, w), w, response(item.at("H")), kResponseTol, worst, label));
  }
  report("feedback", worst, kResponseTol);
}

TEST(GoldenOctave, LowerLftMatchesLft) {
  Worst worst;
  for (const json& item : golden().at("lft")) {
    const std::string label = name_of(item, "plant") + " / " + name_of(item, "controller");
    SCOPED_TRACE(label);
    const StateSpace p = system(name_of(item, "plant"));
    const StateSpace k = system(name_of(item, "controller"));
    // Octave's lft(P, K, nu, ny) closes nu = K outputs and ny = K inputs, as fdtune::lower_lft.
    ASSERT_EQ(item.at("nu").get<Eigen::Index>(), k.outputs());
    ASSERT_EQ(item.at("ny").get<Eigen::Index>(), k.inputs());
    const StateSpace cl = fdtune::lower_lft(p, k);
    EXPECT_EQ(cl.inputs(), p.inputs() - k.outputs());
    EXPECT_EQ(cl.outputs(), p.outputs() - k.inputs());
    const VectorXd w = vector(item.at("w"));
    EXPECT_TRUE(
        CompareResponses(fdtune::frequency_response(cl, w), w, response(item.at("H")), kResponseTol, worst, label));
  }
  report("lower_lft", worst, kResponseTol);
}

}  // namespace
