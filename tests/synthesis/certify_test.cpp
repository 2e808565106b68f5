// The certification of the H∞ constraints on the measured grid (GridSpec::certify) on parametric
// 3×3 plant families (plant_family.h) with hinf_margin 0: every H∞ constraint's σ̄(W T) ≤ 1 + 1e-6
// at every measured sample of every operating point, computed from the exact parametric plant and
// the designed controller; the design's per-channel singular values against the closed loops
// formed by state-space interconnection; the spec fields' errors; the not-certified status.
#include "fdtune/engine/analysis.h"
#include "fdtune/engine/codecs.h"
#include "fdtune/engine/interconnect.h"
#include "fdtune/engine/weights.h"
#include "fdtune/engine/synthesis/design.h"
#include "fdtune/engine/synthesis/design_json.h"
#include "fdtune/engine/synthesis/spec.h"
#include "fdtune/testing/plant_family.h"

#include <gtest/gtest.h>

#include <Eigen/SVD>

#include <cmath>
#include <cstdio>
#include <map>
#include <string>
#include <vector>

namespace fdtune::synthesis {
namespace {
using nlohmann::json;

constexpr double kTolerance = 1e-6;

std::vector<double> spread(int n) {
  std::vector<double> s;
  for (int i = 0; i < n; ++i) s.push_back(n == 1 ? 0.0 : -1.0 + 2.0 * i / (n - 1));
  return s;
}

json tv_weight() {
  return {{"type", "product"},
          {"factors",
           {{{"type", "lowpass1"}, {"cutoff_rad_s", 125.66}, {"gain", 2.0}, {"inverse", true}},
            {{"type", "lowpass1"}, {"cutoff_rad_s", 1256.6}}}}};
}

/// H2 on T_yd, H∞ on T_yv; LPV degree 1 over the family's scheduling range; no H∞ margin.
json spec_json(int log_points, int peak_points) {
  return {{"schema", "fdtune.design_spec/1"},
          {"frf", "family"},
          {"grid", {{"type", "log"}, {"points", log_points}, {"peak_points", peak_points}, {"hinf_margin", 0.0}}},
          {"scheduling", {{"variable", "r"}, {"degree", 1}, {"min", 0.15}, {"max", 0.55}}},
          {"objectives",
           {{{"channel", "T_yd"}, {"norm", "H2"}, {"weight", {{"type", "integrator"}}}},
            {{"channel", "T_yv"}, {"norm", "Hinf"}, {"weight", tv_weight()}}}},
          {"initial_controller", {{"type", "pid"}, {"bandwidth_rad_s", 30.0}, {"phase_margin_deg", 60.0}}}};
}

void print_design(const DesignResult& r, const std::string& label) {
  const CertificationReport& c = r.certification;
  std::printf("%s: status %s (%s)\n  certification: %s, worst ratio %.9f (%s %s/%s at %.2f rad/s), %d rounds, %d samples added\n",
              label.c_str(), to_string(r.status).c_str(), r.message.c_str(), c.certified ? "certified" : "NOT certified", c.worst_ratio,
              c.stage.c_str(), c.point.c_str(), c.channel.c_str(), c.frequency_rad_s, c.rounds, static_cast<int>(c.added_frequencies.size()));
  for (const StepRecord& s : r.history)
    std::printf("  %s step %d: %s, objective %.8g, hinf design %.6f, measured %.9f, %d certification round(s), %d samples added, %d its, "
                "%.2f s%s\n",
                s.stage.c_str(), s.step, sdp::to_string(s.solver_status).c_str(), s.objective, s.hinf_worst, s.hinf_measured,
                s.certify_rounds, s.added_samples, s.solver_iterations, s.time_s, s.accepted ? "" : " (rejected)");
}

/// A pure delay of n samples (n ≥ 1) on `channels` channels: a shift register.
StateSpace delay(int n, int channels, double ts) {
  const int nx = n * channels;
  MatrixXd A = MatrixXd::Zero(nx, nx), B = MatrixXd::Zero(nx, channels), C = MatrixXd::Zero(channels, nx);
  A.bottomLeftCorner(nx - channels, nx - channels).setIdentity();
  B.topRows(channels).setIdentity();
  C.rightCols(channels).setIdentity();
  return StateSpace(A, B, C, MatrixXd::Zero(channels, channels), ts);
}

StateSpace identity(int n, double ts) {
  return StateSpace(MatrixXd::Zero(0, 0), MatrixXd::Zero(0, n), MatrixXd::Zero(n, 0), MatrixXd::Identity(n, n), ts);
}

/// The closed-loop channel of the loop u = K e, e = r − y, y = P u + d, formed by state-space
/// interconnection (independently of the design's frequency-domain algebra).
StateSpace closed_loop(const std::string& channel, const StateSpace& P, const StateSpace& K, const StateSpace* F, int preview) {
  const int n = static_cast<int>(P.outputs());
  const double ts = P.sample_time;
  const StateSpace I = identity(n, ts);
  const StateSpace L = series(K, P);                    // P K
  if (channel == "T_yd") return feedback(I, L);         // (I + P K)⁻¹
  if (channel == "T_yv") return feedback(L, I);         // P K (I + P K)⁻¹
  if (channel == "T_ud") return feedback(K, P);         // K (I + P K)⁻¹
  // T_yyd: y against r_ahead, u = K (z^{−N_a} r_ahead − y) + F r_ahead: S P (K z^{−N_a} + F)
  const StateSpace Kd = preview > 0 ? series(delay(preview, n, ts), K) : K;
  return series(parallel(Kd, *F), feedback(P, K));     // (I + P K)⁻¹ P = P (I + K P)⁻¹
}

/// C (zI − A)⁻¹ B + D at z = e^{jω Ts} by one LU per frequency (the reference's own evaluation, not
/// the engine's modal FrequencyEvaluator).
std::vector<MatrixXcd> direct_response(const StateSpace& g, const VectorXd& om) {
  std::vector<MatrixXcd> out;
  const Eigen::Index n = g.A.rows();
  for (Eigen::Index k = 0; k < om.size(); ++k) {
    const cd z = std::exp(cd(0, om(k) * g.sample_time));
    const MatrixXcd M = z * MatrixXcd::Identity(n, n) - g.A.cast<cd>();
    out.push_back(g.C.cast<cd>() * M.partialPivLu().solve(g.B.cast<cd>()) + g.D.cast<cd>());
  }
  return out;
}

/// max over the H∞ constraints of `spec`, the points σ and the measured frequencies `om` of
/// σ̄(W T) from the exact plant and the designed controllers (interconnect.h).
double independent_worst(const DesignResult& r, const DesignSpec& spec, const PlantFamilyOptions& fam, const std::vector<double>& sigmas,
                         const VectorXd& om) {
  std::vector<const Objective*> cons;
  for (const Objective& o : spec.objectives)
    if (o.norm == Norm::Hinf) cons.push_back(&o);
  if (r.feedforward)
    for (const Objective& o : spec.feedforward.objectives)
      if (o.norm == Norm::Hinf) cons.push_back(&o);
  double worst = 0;
  for (double s : sigmas) {
    const StateSpace P = plant_at(fam, s), K = r.feedback.at_value(family_value(s));
    std::optional<StateSpace> F;
    if (r.feedforward) F = r.feedforward->at_value(family_value(s));
    for (const Objective* o : cons) {
      const std::vector<MatrixXcd> T = direct_response(closed_loop(o->channel, P, K, F ? &*F : nullptr, r.preview_horizon), om);
      const VectorXcd W = evaluate_weight(o->weight, om);
      for (Eigen::Index k = 0; k < om.size(); ++k)
        worst = std::max(worst, std::abs(W(k)) * Eigen::JacobiSVD<MatrixXcd>(T[static_cast<size_t>(k)]).singularValues()(0));
    }
  }
  return worst;
}

/// Every H∞ constraint's bound holds on the measured grid: by the design's certification, by its
/// report (check grid) and by the independent closed loops of the exact plant.
void expect_certified(const DesignResult& r, const DesignSpec& spec, const FrequencyResponseSet& frf, const PlantFamilyOptions& fam,
                      const std::vector<double>& sigmas, const std::string& label) {
  ASSERT_TRUE(r.status == DesignStatus::Converged || r.status == DesignStatus::IterationLimit || r.status == DesignStatus::ObjectiveRose)
      << label << ": " << to_string(r.status) << " " << r.message;
  const CertificationReport& c = r.certification;
  EXPECT_TRUE(c.enabled);
  EXPECT_TRUE(c.certified) << label;
  EXPECT_LE(c.worst_ratio, 1 + kTolerance) << label << ": " << c.point << "/" << c.channel << " at " << c.frequency_rad_s;
  ASSERT_EQ(r.points.size(), sigmas.size());
  double report = 0;
  for (const PointReport& p : r.points)
    for (const ChannelResponse& ch : p.check_grid)
      if (ch.norm == Norm::Hinf) report = std::max(report, ch.peak_ratio);
  EXPECT_LE(report, 1 + kTolerance) << label << ": the report's measured-grid ratio";
  EXPECT_NEAR(report, c.worst_ratio, 1e-8 * c.worst_ratio) << label << ": report (state space) against certification (factors)";
  const double independent = independent_worst(r, spec, fam, sigmas, frf.frequencies_rad_s());
  std::printf("  %s: worst sigma(W T) on the %d measured samples x %d points: certification %.10f, report %.10f, independent %.10f\n",
              label.c_str(), static_cast<int>(frf.frequencies.size()), static_cast<int>(sigmas.size()), c.worst_ratio, report, independent);
  EXPECT_LE(independent, 1 + kTolerance) << label << ": independent closed loop";
  for (double s : sigmas) {
    const EigenStabilityResult st = closed_loop_stability(plant_at(fam, s), r.feedback.at_value(family_value(s)));
    EXPECT_TRUE(st.stable) << label << ": sigma " << s << " spectral radius " << st.spectral_abscissa;
  }
}

// ---------------------------------------------------------------------------------------------

TEST(Certification, NinePoint3x3Family400SamplesLogGrid120) {
  // The family's default (lightly damped, 0.03) resonances, 9 operating points, 400 measured
  // samples, a 120-point log design grid with the default resonance neighbourhoods, defaults otherwise.
  const PlantFamilyOptions fam;
  const std::vector<double> sigmas = spread(9);
  const FrequencyResponseSet frf = plant_family_frf(fam, sigmas, 400);
  const json j = spec_json(120, 10);
  const DesignSpec spec = parse_design_spec(j, frf.sample_time);
  ASSERT_EQ(spec.grid.hinf_margin, 0.0);
  const DesignResult r = design(frf, spec);
  print_design(r, "9 points x 400 samples, log 120");
  expect_certified(r, spec, frf, fam, sigmas, "9-point family");
  // Without the certification the same design exceeds its bound between the design samples
  // (which is what the certification is for).
  json off = j;
  off["grid"]["certify"] = false;
  off["iterations"] = {{"max", static_cast<int>(r.history.size())}, {"relative_tolerance", spec.relative_tolerance}};
  DesignOptions opt;
  const DesignResult u = design(frf, parse_design_spec(off, frf.sample_time), opt);
  std::printf("  without certification: status %s, worst ratio on the measured grid %.6f at %s\n", to_string(u.status).c_str(),
              u.worst_hinf_check, u.worst_hinf_where.c_str());
  EXPECT_FALSE(u.certification.enabled);
  EXPECT_GT(u.worst_hinf_check, 1 + kTolerance);
}

// Three points of the design tests' family (damping 0.05, 600 measured samples, a 160-point log
// grid with ±4 samples around the resonances), with feedforward: S, T, K S and T_yyd reported.
struct FeedforwardCase {
  PlantFamilyOptions fam;
  std::vector<double> sigmas{-1.0, 0.0, 1.0};
  FrequencyResponseSet frf;
  json j;
  DesignSpec spec;
  DesignResult r;
};

const FeedforwardCase& feedforward_case() {
  static const FeedforwardCase c = [] {
    FeedforwardCase f;
    f.fam.damping = 0.05;
    f.frf = plant_family_frf(f.fam, f.sigmas, 600);
    f.j = spec_json(160, 4);
    f.j["controller"] = {{"order_per_output", 4}};
    f.j["iterations"] = {{"max", 4}, {"relative_tolerance", 1e-4}};
    f.j["objectives"].push_back({{"channel", "T_ud"}, {"norm", "Hinf"}, {"weight", {{"type", "constant"}, {"gain", 1e-3}}}});
    f.j["feedforward"] = {{"controller", {{"order_per_output", 4}}},
                          {"preview_horizon", 3},
                          {"objectives",
                           {{{"channel", "T_eyd"}, {"norm", "H2"}, {"weight", {{"type", "double_integrator"}}}},
                            {{"channel", "T_yyd"}, {"norm", "Hinf"}, {"weight", {{"type", "constant"}, {"gain", 0.8}}}}}}};
    f.spec = parse_design_spec(f.j, f.frf.sample_time);
    f.r = design(f.frf, f.spec);
    return f;
  }();
  return c;
}

TEST(Certification, FeedbackAndFeedforwardBoundsHoldOnTheMeasuredGrid) {
  const FeedforwardCase& c = feedforward_case();
  print_design(c.r, "3 points x 600 samples, log 160, feedforward with preview 3");
  ASSERT_TRUE(c.r.feedforward.has_value()) << c.r.message;
  expect_certified(c.r, c.spec, c.frf, c.fam, c.sigmas, "feedforward case");
  const json doc = to_json(c.r);
  EXPECT_EQ(doc["certification"]["certified"], true);
  EXPECT_EQ(doc["certification"]["rounds"], c.r.certification.rounds);
  EXPECT_EQ(doc["history"][0]["certify_rounds"], c.r.history[0].certify_rounds);
  EXPECT_NO_THROW(dump_json_checked(doc));
}

TEST(Certification, WarmStartBeginsWithTheAddedSamples) {
  const FeedforwardCase& c = feedforward_case();
  const VectorXd& added = c.r.certification.feedback_added;
  ASSERT_GT(added.size(), 0) << "the case's feedback certification added no sample";
  DesignOptions opt;
  opt.warm = &c.r;
  opt.max_iterations = 1;
  opt.analyse = false;
  const DesignResult w = design(c.frf, c.spec, opt);
  print_design(w, "warm start, 1 feedback step");
  ASSERT_FALSE(w.history.empty());
  const VectorXd& again = w.certification.feedback_added;
  ASSERT_GE(again.size(), added.size());
  EXPECT_EQ(again.head(added.size()), added) << "the previous samples first, in their order";
  EXPECT_TRUE(w.certification.certified);
  EXPECT_LE(w.objective, c.r.objective * (1 + 1e-6)) << "warm " << w.objective << " previous " << c.r.objective;
}

TEST(Certification, ChannelSingularValuesEqualTheIndependentClosedLoop) {
  const FeedforwardCase& c = feedforward_case();
  ASSERT_TRUE(c.r.feedforward.has_value()) << c.r.message;
  const VectorXd om = c.frf.frequencies_rad_s();
  std::map<std::string, double> worst;
  for (size_t p = 0; p < c.sigmas.size(); ++p) {
    const double s = c.sigmas[p];
    // the designed controllers at the point as the result gives them (minimal realisations of K(σ_p), F(σ_p))
    const StateSpace P = plant_at(c.fam, s), K = c.r.points[p].controller, F = *c.r.points[p].feedforward;
    for (const ChannelResponse& ch : c.r.points[p].check_grid) {
      if (ch.channel == "T_eyd") continue;  // (its H2 objective; the four others are the ones named)
      const std::vector<MatrixXcd> T = direct_response(closed_loop(ch.channel, P, K, &F, c.r.preview_horizon), om);
      ASSERT_EQ(ch.singular_values.rows(), om.size());
      for (Eigen::Index k = 0; k < om.size(); ++k) {
        const VectorXd sv = Eigen::JacobiSVD<MatrixXcd>(T[static_cast<size_t>(k)]).singularValues();
        // relative to σ̄ at that frequency (the smaller singular values carry the same absolute error)
        const double e = (sv - ch.singular_values.row(k).transpose()).cwiseAbs().maxCoeff() / sv(0);
        worst[ch.channel] = std::max(worst[ch.channel], e);
        EXPECT_LE(e, 1e-9) << c.r.points[p].name << " " << ch.channel << " at " << om(k) << " rad/s";
      }
    }
  }
  ASSERT_EQ(worst.size(), 4u);  // T_yd, T_yv, T_ud, T_yyd
  for (const auto& [channel, e] : worst) std::printf("  %s: max relative difference of the singular values %.3g\n", channel.c_str(), e);
}

TEST(Certification, NotCertifiedWhenTheRoundsAreUsedUp) {
  // A 20-point log grid without resonance neighbourhoods leaves the resonances between design
  // samples; one feedback step with one round does not reach every peak (three do, see
  // the printed rounds of the designs above).
  PlantFamilyOptions fam;
  fam.damping = 0.05;
  const FrequencyResponseSet frf = plant_family_frf(fam, {-1.0, 0.0, 1.0}, 300);
  json j = spec_json(20, 0);
  j["controller"] = {{"order_per_output", 2}};
  j["grid"]["certify_rounds"] = 1;
  j["iterations"] = {{"max", 1}};
  DesignOptions opt;
  opt.analyse = false;
  const DesignResult r = design(frf, parse_design_spec(j, frf.sample_time), opt);
  print_design(r, "20-point log grid, 1 step, 1 round");
  ASSERT_EQ(r.status, DesignStatus::NotCertified) << r.message;
  EXPECT_FALSE(r.certification.certified);
  EXPECT_GT(r.certification.worst_ratio, 1 + kTolerance);
  EXPECT_EQ(r.history.back().certify_rounds, 1);
  EXPECT_GT(r.history.back().added_samples, 0);
  EXPECT_TRUE(r.feedback.D1.size() > 0) << "the first step's controller is kept";
  EXPECT_NE(r.message.find("certification"), std::string::npos) << r.message;
  EXPECT_EQ(to_string(r.status), "not_certified");
  EXPECT_FALSE(meaning(r.status).empty());
  EXPECT_EQ(to_json(r)["status"], "not_certified");
}

// ---------------------------------------------------------------------------------------------

TEST(CertificationSpec, Defaults) {
  const DesignSpec s = parse_design_spec(spec_json(20, 0), 1e-3);
  EXPECT_TRUE(s.grid.certify);
  EXPECT_EQ(s.grid.certify_rounds, 5);
  EXPECT_EQ(s.grid.certify_tolerance, 1e-6);
  json j = spec_json(20, 0);
  j["grid"].erase("hinf_margin");
  EXPECT_EQ(parse_design_spec(j, 1e-3).grid.hinf_margin, 0.0);
  j["grid"]["certify"] = false;
  j["grid"]["certify_rounds"] = 2;
  j["grid"]["certify_tolerance"] = 1e-4;
  const DesignSpec t = parse_design_spec(j, 1e-3);
  EXPECT_FALSE(t.grid.certify);
  EXPECT_EQ(t.grid.certify_rounds, 2);
  EXPECT_EQ(t.grid.certify_tolerance, 1e-4);
}

struct BadField {
  const char* key;
  json value;
};

class CertificationSpecError : public ::testing::TestWithParam<BadField> {};

TEST_P(CertificationSpecError, NamesTheField) {
  json j = spec_json(20, 0);
  j["grid"][GetParam().key] = GetParam().value;
  const std::string field = std::string("grid.") + GetParam().key + ":";
  try {
    parse_design_spec(j, 1e-3);
    ADD_FAILURE() << field << " " << GetParam().value.dump() << " accepted";
  } catch (const std::invalid_argument& e) {
    EXPECT_EQ(std::string(e.what()).rfind(field, 0), 0u) << e.what();
  }
}

INSTANTIATE_TEST_SUITE_P(BadValues, CertificationSpecError,
                         ::testing::Values(BadField{"certify", "yes"}, BadField{"certify", 1}, BadField{"certify_rounds", 0},
                                           BadField{"certify_rounds", -2}, BadField{"certify_rounds", 101}, BadField{"certify_rounds", 2.5},
                                           BadField{"certify_rounds", "5"}, BadField{"certify_tolerance", 0.0},
                                           BadField{"certify_tolerance", -1e-6}, BadField{"certify_tolerance", 0.5},
                                           BadField{"certify_tolerance", "tight"}));

}  // namespace
}  // namespace fdtune::synthesis
