// The gang-of-four channels with left and right weights, stacked H∞ blocks and the minimum-γ
// objective: each channel's σ̄ as the design computes it against the closed loop formed by
// state-space interconnection of the exact plant and the designed controller, bounds on every
// measured sample, the four-block problem of the elastic-joint paper (eq. 17-25) and spec errors.
#include "fdtune/engine/analysis.h"
#include "fdtune/engine/codecs.h"
#include "fdtune/engine/interconnect.h"
#include "fdtune/engine/synthesis/design.h"
#include "fdtune/engine/synthesis/design_json.h"
#include "fdtune/engine/synthesis/spec.h"
#include "fdtune/engine/weights.h"
#include "fdtune/testing/plant_family.h"

#include <Eigen/SVD>
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <string>
#include <vector>

namespace fdtune::synthesis {
namespace {
using nlohmann::json;

double sigma_max(const MatrixXcd& m) { return Eigen::JacobiSVD<MatrixXcd>(m).singularValues()(0); }

std::string error_of(const json& j, double ts) {
  try {
    parse_design_spec(j, ts);
  } catch (const std::invalid_argument& e) {
    return e.what();
  }
  return "(no error)";
}

void print_history(const DesignResult& r, const std::string& label) {
  std::printf("%s: status %s (%s), objective %.6g, gamma %.6g, worst Hinf on the measured grid %.6f at %s\n", label.c_str(),
              to_string(r.status).c_str(), r.message.c_str(), r.objective, r.gamma, r.worst_hinf_check, r.worst_hinf_where.c_str());
  for (const StepRecord& s : r.history)
    std::printf("  %s step %d: %s, objective %.8g, bound %.8g, hinf %.6f, %d its%s\n", s.stage.c_str(), s.step,
                sdp::to_string(s.solver_status).c_str(), s.objective, s.convex_bound, s.hinf_worst, s.solver_iterations,
                s.accepted ? "" : " (rejected)");
}

bool has_controller(const DesignResult& r) { return r.feedback.D1.size() > 0; }

// ---- 2×2 members of the parametric family (plant_family.h) ----

PlantFamilyOptions family2() {
  PlantFamilyOptions o;
  o.outputs = 2;
  o.damping = 0.05;
  return o;
}
const std::vector<double> kSigma2{-1.0, 1.0};

const FrequencyResponseSet& frf2() {
  static const FrequencyResponseSet set = plant_family_frf(family2(), kSigma2, 240);
  return set;
}

json lowpass(double wc, double gain, bool inverse = false) {
  return {{"type", "lowpass1"}, {"cutoff_rad_s", wc}, {"gain", gain}, {"inverse", inverse}};
}
json constant(double k) { return {{"type", "constant"}, {"gain", k}}; }

/// H2 on S, H∞ on S G (diagonal left weight, full right weight) and on K S G (scalar left
/// weight, diagonal right weight), H∞ on T with a right weight.
json gang_spec() {
  return {{"schema", "fdtune.design_spec/1"},
          {"frf", "family2.json"},
          {"grid", {{"type", "log"}, {"points", 60}, {"peak_points", 3}}},
          {"scheduling", {{"variable", "r"}, {"degree", 1}, {"min", 0.15}, {"max", 0.55}}},
          {"controller", {{"order_per_output", 3}}},
          {"objectives",
           {{{"channel", "S"}, {"norm", "H2"}, {"weight", {{"type", "integrator"}}}},
            {{"channel", "SG"},
             {"norm", "Hinf"},
             {"weight", {constant(0.02), lowpass(300.0, 0.03)}},
             {"right_weight", {{constant(1.0), constant(0.3)}, {constant(0.0), constant(0.8)}}}},
            {{"channel", "KSG"}, {"norm", "Hinf"}, {"weight", lowpass(2000.0, 0.05)}, {"right_weight", {constant(1.0), constant(0.5)}}},
            {{"channel", "T"}, {"norm", "Hinf"}, {"weight", constant(0.5)}, {"right_weight", constant(0.9)}}}},
          {"initial_controller", {{"type", "pid"}, {"bandwidth_rad_s", 30.0}, {"phase_margin_deg", 60.0}}},
          {"iterations", {{"max", 3}, {"relative_tolerance", 1e-4}}}};
}

const DesignResult& gang_design() {
  static const DesignResult r = [] {
    const DesignResult res = design(frf2(), parse_design_spec(gang_spec(), frf2().sample_time));
    print_history(res, "gang of four");
    return res;
  }();
  return r;
}

/// C (zI − A)⁻¹ B + D at z = e^{jωTs} by an LU solve in long double: the reference values. (The
/// closed-loop interconnections below have lightly damped poles next to near-cancellations, where
/// the double-precision Hessenberg evaluation of frequency_response loses up to 1e-7 relative.)
std::vector<MatrixXcd> response_long_double(const StateSpace& sys, const VectorXd& om) {
  using cld = std::complex<long double>;
  using ML = Eigen::Matrix<cld, Eigen::Dynamic, Eigen::Dynamic>;
  const ML A = sys.A.cast<long double>().cast<cld>(), B = sys.B.cast<long double>().cast<cld>();
  const ML C = sys.C.cast<long double>().cast<cld>(), D = sys.D.cast<long double>().cast<cld>();
  std::vector<MatrixXcd> out;
  for (Eigen::Index k = 0; k < om.size(); ++k) {
    const long double w = static_cast<long double>(om(k)) * sys.sample_time;
    const cld z(std::cos(w), std::sin(w));
    const ML G = D + C * (ML::Identity(A.rows(), A.cols()) * z - A).partialPivLu().solve(B);
    MatrixXcd g(G.rows(), G.cols());
    for (Eigen::Index i = 0; i < G.rows(); ++i)
      for (Eigen::Index j = 0; j < G.cols(); ++j) g(i, j) = cd(static_cast<double>(G(i, j).real()), static_cast<double>(G(i, j).imag()));
    out.push_back(g);
  }
  return out;
}

/// W_L T W_R of one channel at each frequency from the state-space closed loop of the exact
/// plant and the controller: S = feedback(I, P K), S G = feedback(P, K), K S G = T_u = feedback(K P, I),
/// T = feedback(P K, I), K S = feedback(K, P).
std::vector<MatrixXcd> closed_loop(const std::string& ch, const StateSpace& P, const StateSpace& K, const VectorXd& om) {
  const Eigen::Index ny = P.outputs();
  const Eigen::Index nu = P.inputs();
  const StateSpace I(MatrixXd(0, 0), MatrixXd(0, ny), MatrixXd(ny, 0), MatrixXd::Identity(ny, ny), P.sample_time);
  const StateSpace Iu(MatrixXd(0, 0), MatrixXd(0, nu), MatrixXd(nu, 0), MatrixXd::Identity(nu, nu), P.sample_time);
  StateSpace cl;
  if (ch == "T_yd") cl = feedback(I, series(K, P));
  else if (ch == "SG") cl = feedback(P, K);
  else if (ch == "KSG") cl = feedback(series(P, K), Iu);  // T_u = (I + K P)⁻¹ K P (elastic-joint eq. 19)
  else if (ch == "T_yv") cl = feedback(series(K, P), I);
  else cl = feedback(K, P);
  return response_long_double(cl, om);
}

/// The weighted values gain · W_L(jω) T W_R(jω) of a term at the frequencies.
std::vector<MatrixXcd> weighted(const ChannelTerm& t, const std::vector<MatrixXcd>& T, int n_out, int n_in, const VectorXd& om) {
  const std::vector<MatrixXcd> wl = evaluate_weight_matrix(t.left, n_out, om), wr = evaluate_weight_matrix(t.right, n_in, om);
  std::vector<MatrixXcd> out;
  for (size_t k = 0; k < T.size(); ++k) out.push_back(t.gain * wl[k] * T[k] * wr[k]);
  return out;
}

int out_dim(const std::string& ch, int ny, int nu) { return ch == "T_ud" || ch == "KSG" ? nu : ny; }
int in_dim(const std::string& ch, int ny, int nu) { return ch == "SG" || ch == "KSG" ? nu : ny; }

/// σ̄ of an objective's weighted (stacked) block matrix at every frequency, formed independently.
std::vector<double> independent_sigma(const Objective& ob, const StateSpace& P, const StateSpace& K, const VectorXd& om) {
  const int ny = static_cast<int>(P.outputs()), nu = static_cast<int>(P.inputs());
  std::vector<std::vector<std::vector<MatrixXcd>>> blocks;
  for (const auto& row : ob.blocks) {
    std::vector<std::vector<MatrixXcd>> r;
    for (const ChannelTerm& t : row)
      r.push_back(weighted(t, closed_loop(t.channel, P, K, om), out_dim(t.channel, ny, nu), in_dim(t.channel, ny, nu), om));
    blocks.push_back(std::move(r));
  }
  std::vector<double> out;
  for (Eigen::Index k = 0; k < om.size(); ++k) {
    const size_t kk = static_cast<size_t>(k);
    Eigen::Index rows = 0, cols = 0;
    for (const auto& r : blocks) rows += r[0][kk].rows();
    for (const auto& c : blocks[0]) cols += c[kk].cols();
    MatrixXcd M(rows, cols);
    Eigen::Index i = 0;
    for (const auto& r : blocks) {
      Eigen::Index j = 0;
      for (const auto& b : r) {
        M.block(i, j, b[kk].rows(), b[kk].cols()) = b[kk];
        j += b[kk].cols();
      }
      i += r[0][kk].rows();
    }
    out.push_back(sigma_max(M));
  }
  return out;
}

TEST(Channels, GangOfFourWithRightWeightsMatchesTheStateSpaceClosedLoop) {
  const DesignResult& r = gang_design();
  ASSERT_TRUE(has_controller(r)) << r.message;
  const DesignSpec spec = parse_design_spec(gang_spec(), frf2().sample_time);
  double worst_design = 0, worst_rel = 0;
  for (size_t p = 0; p < kSigma2.size(); ++p) {
    const StateSpace P = plant_at(family2(), kSigma2[p]);
    const StateSpace K = r.feedback.at_value(family_value(kSigma2[p]));
    EXPECT_TRUE(closed_loop_stability(P, K).stable) << "sigma " << kSigma2[p];
    const PointReport& pr = r.points[p];
    for (size_t o = 0; o < spec.objectives.size(); ++o) {
      const Objective& ob = spec.objectives[o];
      const ChannelResponse& cr = pr.check_grid[o];
      // (the report's controller: the minimal realisation of K(σ_p))
      const std::vector<double> sv = independent_sigma(ob, P, pr.controller, r.check_frequencies);
      for (size_t k = 0; k < sv.size(); ++k) {
        const double mine = cr.singular_values(static_cast<Eigen::Index>(k), 0) / cr.bound(static_cast<Eigen::Index>(k));
        const double rel = std::abs(mine - sv[k]) / sv[k];
        worst_rel = std::max(worst_rel, rel);
        if (rel > 1e-9) std::printf("  %s at %.6g rad/s: relative %.3g\n", ob.channel.c_str(), r.check_frequencies(static_cast<Eigen::Index>(k)), rel);
        EXPECT_LE(rel, 1e-9) << ob.channel << " at " << r.check_frequencies(static_cast<Eigen::Index>(k)) << " rad/s: design " << mine
                             << ", closed loop " << sv[k];
      }
      if (ob.norm == Norm::Hinf) {
        const std::vector<double> dv = independent_sigma(ob, P, K, r.design_frequencies);
        for (double v : dv) worst_design = std::max(worst_design, v);
      }
    }
  }
  // The convex step's own evaluation (from the factors X, Y on the design samples) of the accepted controller.
  double step_hinf = -1;
  for (const StepRecord& s : r.history)
    if (s.stage == "feedback" && s.accepted) step_hinf = s.hinf_worst;
  std::printf("worst relative difference to the closed loop %.3g; worst H-inf on the design grid %.9f (design %.9f)\n", worst_rel,
              worst_design, step_hinf);
  EXPECT_NEAR(step_hinf, worst_design, 1e-9 * worst_design);
  EXPECT_LE(worst_design, 1.0 + 1e-6);
}

TEST(Channels, BadWeightsAndBlocksNameTheirField) {
  const double ts = frf2().sample_time;
  auto starts = [](const std::string& msg, const std::string& field) { return msg.rfind(field + ":", 0) == 0; };
  json j = gang_spec();
  EXPECT_NO_THROW(parse_design_spec(j, ts));
  j["objectives"][1]["weight"] = 3;
  EXPECT_TRUE(starts(error_of(j, ts), "objectives[1].weight")) << error_of(j, ts);
  j = gang_spec();
  j["objectives"][1]["right_weight"][1] = {constant(1.0)};
  EXPECT_TRUE(starts(error_of(j, ts), "objectives[1].right_weight[1]")) << error_of(j, ts);
  j = gang_spec();
  j["objectives"][1]["weight"][0]["cutoff_rad_s"] = 1.0;
  EXPECT_TRUE(starts(error_of(j, ts), "objectives[1].weight[0].cutoff_rad_s")) << error_of(j, ts);
  j = gang_spec();
  j["objectives"][2]["channel"] = "KSP";
  EXPECT_TRUE(starts(error_of(j, ts), "objectives[2].channel")) << error_of(j, ts);
  j = gang_spec();
  j["objectives"][2]["gain"] = 2;
  EXPECT_TRUE(starts(error_of(j, ts), "objectives[2].gain")) << error_of(j, ts);
  j = gang_spec();
  j["minimize"] = "hinf2";
  EXPECT_TRUE(starts(error_of(j, ts), "minimize")) << error_of(j, ts);
  j = gang_spec();
  j["minimize"] = "hinf";
  j["objectives"] = json::array({j["objectives"][0]});
  EXPECT_TRUE(starts(error_of(j, ts), "minimize")) << error_of(j, ts);
  // Stacked blocks: one left side per row, one right side per column, rank-one gains.
  const json s = {{"channel", "S"}, {"weight", constant(2.0)}};
  const json sg = {{"channel", "SG"}, {"weight", constant(2.0)}, {"gain", -1.0}};
  const json ks = {{"channel", "KS"}, {"weight", constant(0.1)}};
  const json ksg = {{"channel", "KSG"}, {"weight", constant(0.1)}, {"gain", -1.0}};
  j = gang_spec();
  j["objectives"][1] = {{"norm", "Hinf"}, {"blocks", {{s, sg}, {ks, ksg}}}};
  EXPECT_NO_THROW(parse_design_spec(j, ts));
  j["objectives"][1]["blocks"][0][1]["weight"] = constant(3.0);
  EXPECT_TRUE(starts(error_of(j, ts), "objectives[1].blocks[0][1]")) << error_of(j, ts);
  j["objectives"][1]["blocks"] = {{s, sg}, {ks, s}};
  EXPECT_TRUE(starts(error_of(j, ts), "objectives[1].blocks[1][1]")) << error_of(j, ts);
  j["objectives"][1]["blocks"] = {{s, sg}, {ks, ks}};
  j["objectives"][1]["blocks"][1][1]["channel"] = "KSG";
  EXPECT_TRUE(starts(error_of(j, ts), "objectives[1].blocks[1][1].gain")) << error_of(j, ts);
  j["objectives"][1]["blocks"] = {{s, sg}, {ks}};
  EXPECT_TRUE(starts(error_of(j, ts), "objectives[1].blocks[1]")) << error_of(j, ts);
  j["objectives"][1]["blocks"] = {{s, sg}, {ks, ksg}};
  j["objectives"][1]["channel"] = "S";
  EXPECT_TRUE(starts(error_of(j, ts), "objectives[1].channel")) << error_of(j, ts);
  // Dimensions are checked against the plant when the design starts.
  j = gang_spec();
  j["objectives"][1]["weight"] = {constant(1.0), constant(1.0), constant(1.0)};
  try {
    design(frf2(), parse_design_spec(j, ts));
    ADD_FAILURE() << "a 3-entry diagonal weight on a 2-output channel was accepted";
  } catch (const std::invalid_argument& e) {
    EXPECT_TRUE(starts(e.what(), "objectives[1].weight")) << e.what();
  }
}

}  // namespace
}  // namespace fdtune::synthesis
