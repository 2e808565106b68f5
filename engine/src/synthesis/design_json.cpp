// JSON codecs of a design (design_json.h).
#include "fdtune/engine/synthesis/design_json.h"

#include "fdtune/engine/codecs.h"
#include "fdtune/engine/types.h"

#include <cmath>
#include <string>
#include <vector>

namespace fdtune::synthesis {
namespace {

MatrixXd matrix_from_json(const nlohmann::json& j, const std::string& field) {
  if (!j.is_array()) throw_invalid(field, "expected an array of rows");
  const Eigen::Index r = static_cast<Eigen::Index>(j.size());
  const Eigen::Index c = r == 0 ? 0 : static_cast<Eigen::Index>(j[0].size());
  MatrixXd m(r, c);
  for (Eigen::Index i = 0; i < r; ++i) {
    if (!j[i].is_array() || static_cast<Eigen::Index>(j[i].size()) != c)
      throw_invalid(field + "[" + std::to_string(i) + "]", "expected " + std::to_string(c) + " entries");
    for (Eigen::Index k = 0; k < c; ++k) {
      if (!j[i][k].is_number()) throw_invalid(field + "[" + std::to_string(i) + "][" + std::to_string(k) + "]", "expected a number");
      m(i, k) = j[i][k].get<double>();
    }
  }
  return m;
}
}  // namespace

nlohmann::json to_json(const LpvFactors& f) {
  nlohmann::json j;
  j["schema"] = "fdtune.lpv/1";
  j["sample_time"] = f.sample_time;
  j["scheduling"] = {{"variable", f.scheduling.variable}, {"center", f.scheduling.center}, {"half_range", f.scheduling.half_range}};
  j["degree"] = f.degree();
  j["A"] = matrix_to_json(f.A);
  j["B"] = matrix_to_json(f.B);
  j["C_X"] = nlohmann::json::array();
  j["C_Y"] = nlohmann::json::array();
  for (const MatrixXd& m : f.CX) j["C_X"].push_back(matrix_to_json(m));
  for (const MatrixXd& m : f.CY) j["C_Y"].push_back(matrix_to_json(m));
  j["D1"] = matrix_to_json(f.D1);
  j["D2"] = matrix_to_json(f.D2);
  return j;
}

LpvFactors lpv_factors_from_json(const nlohmann::json& j) {
  if (!j.is_object()) throw_invalid("lpv", "expected an object");
  if (j.value("schema", std::string()) != "fdtune.lpv/1") throw_invalid("schema", "expected \"fdtune.lpv/1\"");
  LpvFactors f;
  f.sample_time = j.at("sample_time").get<double>();
  f.scheduling.variable = j.at("scheduling").at("variable").get<std::string>();
  f.scheduling.center = j.at("scheduling").at("center").get<double>();
  f.scheduling.half_range = j.at("scheduling").at("half_range").get<double>();
  f.A = matrix_from_json(j.at("A"), "A");
  f.B = matrix_from_json(j.at("B"), "B");
  for (size_t i = 0; i < j.at("C_X").size(); ++i) f.CX.push_back(matrix_from_json(j["C_X"][i], "C_X[" + std::to_string(i) + "]"));
  for (size_t i = 0; i < j.at("C_Y").size(); ++i) f.CY.push_back(matrix_from_json(j["C_Y"][i], "C_Y[" + std::to_string(i) + "]"));
  f.D1 = matrix_from_json(j.at("D1"), "D1");
  f.D2 = matrix_from_json(j.at("D2"), "D2");
  if (f.CX.empty() || f.CX.size() != f.CY.size()) throw_invalid("C_X", "C_X and C_Y need the same, nonzero number of terms");
  return f;
}

nlohmann::json to_json(const StepRecord& s) {
  return {{"stage", s.stage}, {"step", s.step}, {"solver_status", sdp::to_string(s.solver_status)},
          {"objective", s.objective}, {"convex_bound", number_or_marker(s.convex_bound)}, {"hinf_worst", s.hinf_worst},
          {"min_gamma", number_or_marker(s.min_gamma)}, {"solver_iterations", s.solver_iterations},
          {"time_s", s.time_s}, {"accepted", s.accepted}, {"near_optimal", s.near_optimal}, {"solver_gap", s.solver_gap},
          {"certify_rounds", s.certify_rounds}, {"added_samples", s.added_samples}, {"hinf_measured", number_or_marker(s.hinf_measured)}};
}

nlohmann::json to_json(const CertificationReport& c) {
  return {{"enabled", c.enabled},
          {"certified", c.certified},
          {"tolerance", c.tolerance},
          {"worst_ratio", number_or_marker(c.worst_ratio)},
          {"stage", c.stage},
          {"point", c.point},
          {"channel", c.channel},
          {"frequency_rad_s", number_or_marker(c.frequency_rad_s)},
          {"rounds", c.rounds},
          {"added_frequencies_rad_s", std::vector<double>(c.added_frequencies.data(), c.added_frequencies.data() + c.added_frequencies.size())},
          {"feedback_added_rad_s", std::vector<double>(c.feedback_added.data(), c.feedback_added.data() + c.feedback_added.size())}};
}

nlohmann::json to_json(const DesignResult& r) {
  using nlohmann::json;
  json j;
  j["schema"] = DesignResult::kSchema;
  j["status"] = to_string(r.status);
  j["status_meaning"] = meaning(r.status);
  j["message"] = r.message;
  j["min_gamma"] = number_or_marker(r.min_gamma);
  j["gamma"] = number_or_marker(r.gamma);
  j["preview_horizon"] = r.preview_horizon;
  j["initial_objective"] = r.initial_objective;
  j["objective"] = r.objective;
  j["feedforward_objective"] = r.feedforward_objective;
  j["total_time_s"] = r.total_time_s;
  j["worst_hinf_check"] = r.worst_hinf_check;
  j["worst_hinf_where"] = r.worst_hinf_where;
  j["certification"] = to_json(r.certification);
  if (r.initial_controller.D.size() > 0) j["initial_controller"] = fdtune::to_json(r.initial_controller);
  j["feedback"] = r.feedback.A.size() || r.feedback.D1.size() ? to_json(r.feedback) : json(nullptr);
  j["feedforward"] = r.feedforward ? to_json(*r.feedforward) : json(nullptr);
  j["history"] = json::array();
  for (const StepRecord& s : r.history) j["history"].push_back(to_json(s));
  auto vec = [](const VectorXd& v) { return json(std::vector<double>(v.data(), v.data() + v.size())); };
  j["design_frequencies_rad_s"] = vec(r.design_frequencies);
  j["check_frequencies_rad_s"] = vec(r.check_frequencies);
  auto channels = [&](const std::vector<ChannelResponse>& cs) {
    json a = json::array();
    for (const ChannelResponse& c : cs)
      a.push_back({{"channel", c.channel}, {"norm", to_string(c.norm)}, {"singular_values", matrix_to_json(c.singular_values)},
                   {"bound", vec(c.bound)}, {"peak_ratio", c.peak_ratio}, {"peak_rad_s", c.peak_frequency}});
    return a;
  };
  j["operating_points"] = json::array();
  for (const PointReport& p : r.points) {
    json pj;
    pj["name"] = p.name;
    pj["scheduling_value"] = p.scheduling_value;
    pj["sigma"] = p.sigma;
    pj["controller"] = fdtune::to_json(p.controller);
    pj["feedforward"] = p.feedforward ? fdtune::to_json(*p.feedforward) : json(nullptr);
    pj["stable"] = p.stable;
    pj["closed_loop_unstable"] = p.closed_loop_unstable;
    pj["max_sensitivity"] = p.max_sensitivity;
    pj["max_complementary"] = p.max_complementary;
    pj["margins"] = json::array();
    for (size_t c = 0; c < p.margins.size(); ++c) {
      const Margins& m = p.margins[c];
      pj["margins"].push_back({{"channel", c + 1}, {"gain_margin_db", number_or_marker(m.gain_margin_db)},
                               {"phase_margin_deg", number_or_marker(m.phase_margin_deg)},
                               {"crossover_rad_s", number_or_marker(m.crossover_rad_s)},
                               {"delay_margin_samples", number_or_marker(m.delay_margin_samples)}});
    }
    pj["design_grid"] = channels(p.design_grid);
    pj["check_grid"] = channels(p.check_grid);
    j["operating_points"].push_back(pj);
  }
  j["reduction"] = json::array();
  for (const ReductionReport& rr : r.reduction)
    j["reduction"].push_back({{"point", rr.point}, {"order_before", rr.order_before}, {"order_after", rr.order_after},
                              {"error_bound", number_or_marker(rr.error_bound)}, {"objective_before", rr.objective_before},
                              {"objective_after", rr.objective_after}, {"hinf_before", rr.hinf_before}, {"hinf_after", rr.hinf_after},
                              {"min_phase_margin_before", number_or_marker(rr.min_phase_margin_before)},
                              {"min_phase_margin_after", number_or_marker(rr.min_phase_margin_after)}, {"stable_after", rr.stable_after}});
  return j;
}

}  // namespace fdtune::synthesis
