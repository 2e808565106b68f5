// fdtune identify elastic / fdtune measure on the elastic arm, in-process: the files they write
// hold what the output claims, and bad input exits 2 naming the option.
#include "run_cli.h"

#include "fdtune/engine/codecs.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include <complex>
#include <filesystem>
#include <fstream>

namespace fdtune {
namespace {

using ::testing::HasSubstr;
using nlohmann::json;

const std::string kModel = std::string(FDTUNE_SOURCE_DIR) + "/models/elastic_arm.json";

using ElasticCliTest = CliDirectoryTest;

std::complex<double> polyval(const json& p, std::complex<double> s) {
  std::complex<double> v = 0.0;
  for (const json& c : p) v = v * s + c.get<double>();
  return v;
}

// The quick run: the table's fitted values are close to the simulator's, and the written W_Δ
// (numerator/denominator) is ≥ Δ_G at every written frequency.
TEST_F(ElasticCliTest, IdentifyWritesTheFitAndAnOverboundingWeight) {
  const Result r = RunCli({"identify", "elastic", "--out", dir_.string(), "--quick", "--model", kModel, "--seed", "3", "--quiet"});
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_THAT(r.out, HasSubstr("| K (N*m/rad) | 1 |"));
  EXPECT_THAT(r.out, HasSubstr("seed 3"));
  const FrequencyResponseSet set = read_frf_file(file("frf.json"));
  ASSERT_EQ(set.operating_points.size(), 3u);
  EXPECT_EQ(set.inputs, (std::vector<std::string>{"u_1", "u_2"}));
  EXPECT_DOUBLE_EQ(set.operating_points[1].point.scheduling.at("q1"), std::acos(0.0));
  std::ifstream in(file("identification.json"));
  const json doc = json::parse(in);
  EXPECT_EQ(doc.at("schema"), "fdtune.elastic_identification/1");
  ASSERT_EQ(doc.at("fit").at("parameters").size(), 6u);
  for (const json& row : doc.at("fit").at("parameters")) {
    const double tol = row.at("parameter") == "K" ? 0.05 : 0.30;
    EXPECT_LT(std::abs(row.at("relative_error").get<double>()), tol) << row.dump();
  }
  const json& u = doc.at("uncertainty");
  const json& w = u.at("frequencies_rad_s");
  ASSERT_EQ(w.size(), set.frequencies.size());
  for (const json& joint : u.at("joints")) {
    const json& d = joint.at("delta_g");
    const json& num = joint.at("weight").at("numerator");
    const json& den = joint.at("weight").at("denominator");
    EXPECT_EQ(num.size(), 5u);  // order 4
    for (std::size_t k = 0; k < w.size(); ++k) {
      const std::complex<double> s(0.0, w[k].get<double>());
      EXPECT_GE(std::abs(polyval(num, s) / polyval(den, s)), d[k].get<double>()) << "joint " << joint.at("joint") << " bin " << k;
    }
  }
}

TEST_F(ElasticCliTest, MeasureRunsTheClosedLoopCampaign) {
  const Result r = RunCli({"measure", "--model", kModel, "--grid", "default", "--out", file("frf.json"), "--quick", "--quiet"});
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_THAT(r.out, HasSubstr("(3 operating points, 101 frequencies"));
  const FrequencyResponseSet set = read_frf_file(file("frf.json"));
  EXPECT_DOUBLE_EQ(set.sample_time, 4e-3);
  for (const auto& p : set.operating_points) EXPECT_EQ(p.variance.size(), p.response.size());
}

TEST_F(ElasticCliTest, BadInputExitsTwoNamingTheOption) {
  Result r = RunCli({"identify", "elastic", "--help"});
  EXPECT_EQ(r.code, 0);
  EXPECT_THAT(r.out, ::testing::StartsWith("Usage: fdtune identify elastic --out DIR"));
  r = RunCli({"identify", "cylindrical", "--out", dir_.string()});
  EXPECT_EQ(r.code, 2);
  EXPECT_THAT(r.err, HasSubstr("fdtune: identify: expected the target \"elastic\""));
  r = RunCli({"identify", "elastic", "--out", dir_.string(), "--weight-order", "0", "--model", kModel});
  EXPECT_EQ(r.code, 2);
  EXPECT_THAT(r.err, HasSubstr("--weight-order"));
  r = RunCli({"measure", "--model", kModel, "--grid", "grid.json", "--out", file("frf.json")});
  EXPECT_EQ(r.code, 2);
  EXPECT_THAT(r.err, HasSubstr("--grid"));
  r = RunCli({"measure", "--model", kModel, "--grid", "default", "--out", file("frf.json"), "--seed", "x"});
  EXPECT_EQ(r.code, 2);
  EXPECT_THAT(r.err, HasSubstr("--seed"));
}

}  // namespace
}  // namespace fdtune
