#include "fdtune/engine/frequency_response.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <numbers>

namespace fdtune {
namespace {

using ::testing::HasSubstr;

FrequencyResponseSet valid_set() {
  FrequencyResponseSet s;
  s.sample_time = 1e-3;
  s.frequency_unit = FrequencyUnit::RadPerSecond;
  s.frequencies = {1.0, 10.0, 100.0};
  s.inputs = {"u_r", "u_theta"};
  s.outputs = {"r", "theta"};
  for (int p = 0; p < 2; ++p) {
    OperatingPointResponse op;
    op.point.name = "p" + std::to_string(p);
    op.point.scheduling = {{"r", 0.15 + 0.1 * p}, {"h", 0.0}};
    for (int k = 0; k < 3; ++k) op.response.push_back(MatrixXcd::Constant(2, 2, cd(1.0 + k, -0.5 * p)));
    s.operating_points.push_back(op);
  }
  return s;
}

std::string rejection(const FrequencyResponseSet& s) {
  try {
    s.validate();
  } catch (const std::invalid_argument& e) {
    return e.what();
  }
  return "accepted";
}

TEST(FrequencyResponseSet, ValidSetIsAccepted) { EXPECT_EQ(rejection(valid_set()), "accepted"); }

TEST(FrequencyResponseSet, HugeFiniteEntriesAreAccepted) {
  // |max + j·max| overflows to inf, but both parts are finite numbers.
  auto s = valid_set();
  const double big = std::numeric_limits<double>::max();
  s.operating_points[0].response[0](0, 0) = cd(big, big);
  EXPECT_EQ(rejection(s), "accepted");
}

TEST(FrequencyResponseSet, ConvertsHertzToRadPerSecond) {
  FrequencyResponseSet s = valid_set();
  s.frequency_unit = FrequencyUnit::Hertz;
  const VectorXd w = s.frequencies_rad_s();
  EXPECT_DOUBLE_EQ(w[1], 20.0 * std::numbers::pi);
  EXPECT_EQ(s.response(1).data[2](0, 0), cd(3.0, -0.5));
  EXPECT_EQ(s.find("p1"), 1u);
  EXPECT_THROW(s.find("nope"), std::invalid_argument);
}

TEST(FrequencyResponseSet, RejectionsNameTheField) {
  {
    auto s = valid_set();
    s.frequencies[1] = NAN;
    EXPECT_THAT(rejection(s), HasSubstr("frequencies[1]: frequency is not finite"));
  }
  {
    auto s = valid_set();
    s.frequencies[2] = 10.0;
    EXPECT_THAT(rejection(s), HasSubstr("frequencies[2]: duplicate frequency 10"));
  }
  {
    auto s = valid_set();
    s.frequencies = {1.0, 100.0, 10.0};
    EXPECT_THAT(rejection(s), HasSubstr("frequencies[2]: frequencies must be strictly increasing: 10 after 100"));
  }
  {
    auto s = valid_set();
    s.frequencies[0] = 0.0;
    EXPECT_THAT(rejection(s), HasSubstr("frequencies[0]: frequency must be positive, got 0"));
  }
  {
    auto s = valid_set();
    s.frequencies[2] = 4000.0;  // π/1e-3 ≈ 3141.6 rad/s
    EXPECT_THAT(rejection(s), HasSubstr("frequencies[2]: frequency 4000 is above the Nyquist frequency 3141.59"));
  }
  {
    auto s = valid_set();
    s.frequency_unit = FrequencyUnit::Hertz;
    s.frequencies[2] = 500.0;  // exactly Nyquist in Hz: accepted
    EXPECT_EQ(rejection(s), "accepted");
    s.frequencies[2] = 501.0;
    EXPECT_THAT(rejection(s), HasSubstr("above the Nyquist frequency 500"));
  }
  {
    auto s = valid_set();
    s.frequencies.clear();
    EXPECT_THAT(rejection(s), HasSubstr("frequencies: frequency grid is empty"));
  }
  {
    auto s = valid_set();
    s.sample_time = -1;
    EXPECT_THAT(rejection(s), HasSubstr("sample_time: must be finite and ≥ 0"));
  }
  {
    auto s = valid_set();
    s.operating_points[1].response[2](1, 0) = cd(0.0, INFINITY);
    EXPECT_THAT(rejection(s), HasSubstr("operating_points[1].response[2]: entry (1,0) is not finite"));
  }
  {
    auto s = valid_set();
    s.operating_points[0].response[1] = MatrixXcd::Zero(2, 3);
    EXPECT_THAT(rejection(s), HasSubstr("operating_points[0].response[1]: is 2x3, expected 2x2"));
  }
  {
    auto s = valid_set();
    s.operating_points[0].response.pop_back();
    EXPECT_THAT(rejection(s), HasSubstr("operating_points[0].response: has 2 frequencies, expected 3"));
  }
  {
    auto s = valid_set();
    s.operating_points[1].variance = {MatrixXd::Ones(2, 2), MatrixXd::Ones(2, 2)};
    EXPECT_THAT(rejection(s), HasSubstr("operating_points[1].variance: has 2 frequencies, expected 3"));
    s.operating_points[1].variance.push_back(-MatrixXd::Ones(2, 2));
    EXPECT_THAT(rejection(s), HasSubstr("operating_points[1].variance[2]: variance must be ≥ 0"));
  }
  {
    auto s = valid_set();
    s.operating_points[1].point.name = "p0";
    EXPECT_THAT(rejection(s), HasSubstr("operating_points[1].name: duplicate name \"p0\""));
  }
  {
    auto s = valid_set();
    s.operating_points[0].point.scheduling["r"] = NAN;
    EXPECT_THAT(rejection(s), HasSubstr("operating_points[0].scheduling.r: is not finite"));
  }
  {
    auto s = valid_set();
    s.inputs = {"u", "u"};
    EXPECT_THAT(rejection(s), HasSubstr("inputs[1]: duplicate name \"u\""));
  }
  {
    auto s = valid_set();
    s.operating_points.clear();
    EXPECT_THAT(rejection(s), HasSubstr("operating_points: at least one operating point is required"));
  }
}

TEST(FrequencyUnit, ParsesTheContractStrings) {
  EXPECT_EQ(parse_frequency_unit("Hz"), FrequencyUnit::Hertz);
  EXPECT_EQ(parse_frequency_unit("rad/s"), FrequencyUnit::RadPerSecond);
  EXPECT_EQ(to_string(FrequencyUnit::Hertz), "Hz");
  try {
    parse_frequency_unit("rpm");
    FAIL() << "accepted rpm";
  } catch (const std::invalid_argument& e) {
    EXPECT_THAT(e.what(), HasSubstr("frequency_unit: unknown frequency unit \"rpm\""));
  }
}

TEST(FrequencyResponse, ValidateChecksDataAgainstGrid) {
  FrequencyResponse r;
  r.frequencies = VectorXd::LinSpaced(3, 1.0, 3.0);
  r.data = {MatrixXcd::Ones(1, 1), MatrixXcd::Ones(1, 1)};
  try {
    r.validate("loop");
    FAIL();
  } catch (const std::invalid_argument& e) {
    EXPECT_THAT(e.what(), HasSubstr("loop.data: has 2 matrices for 3 frequencies"));
  }
}

}  // namespace
}  // namespace fdtune
