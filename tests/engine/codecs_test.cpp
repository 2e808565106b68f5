// Codecs: JSON/CSV/MAT round trips return the data; every rejection names the problem.
#include "fdtune/engine/codecs.h"

#include "test_utilities.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <matio.h>
#include <nlohmann/json.hpp>

#include <signal.h>
#include <sys/resource.h>
#include <unistd.h>

#include <bit>
#include <cmath>
#include <filesystem>
#include <limits>
#include <random>
#include <system_error>

namespace fdtune {
namespace {

namespace fs = std::filesystem;
using ::testing::HasSubstr;
using nlohmann::json;

struct SetOptions {
  std::size_t nf = 7, ny = 2, nu = 3, np = 3;
  FrequencyUnit unit = FrequencyUnit::RadPerSecond;
  double sample_time = 0.0;
  enum class Variance { None, All, Some } variance = Variance::None;
  bool shared_scheduling = true;  ///< same scheduling names at every point (required for MAT)
};

/// Random magnitude over 600 decades with random sign, plus special values mixed in. The largest
/// special is max/2: validate() checks |re + j im| for finiteness, which overflows for max + j max.
double random_value(std::mt19937& rng) {
  static const double specials[] = {0.0, -0.0, std::numeric_limits<double>::denorm_min(),
                                    std::numeric_limits<double>::max() / 2, -std::numeric_limits<double>::min(), 0.1,
                                    1.0 / 3.0};
  std::uniform_int_distribution<int> pick(0, 19);
  const int choice = pick(rng);
  if (choice < 7) return specials[choice];
  std::uniform_real_distribution<double> mantissa(1.0, 10.0), exponent(-300.0, 300.0);
  const double sign = (rng() & 1u) ? -1.0 : 1.0;
  return sign * mantissa(rng) * std::pow(10.0, std::floor(exponent(rng)));
}

FrequencyResponseSet random_set(std::mt19937& rng, const SetOptions& o) {
  FrequencyResponseSet set;
  set.sample_time = o.sample_time;
  set.frequency_unit = o.unit;
  const double scale = to_rad_per_second(o.unit);
  const double top = o.sample_time > 0.0 ? std::acos(-1.0) / o.sample_time / scale : 1e4;
  std::uniform_real_distribution<double> step(0.2, 1.0);
  std::vector<double> raw(o.nf);
  double acc = 0.0;
  for (auto& f : raw) f = (acc += step(rng));
  for (std::size_t k = 0; k < o.nf; ++k) set.frequencies.push_back(top * raw[k] / acc);  // last one at Nyquist
  const char* in_names[] = {"u1", "torque, \"joint 2\"", "µ-axis"};
  const char* out_names[] = {"y1", " padded ", "#hash"};
  for (std::size_t j = 0; j < o.nu; ++j) set.inputs.push_back(in_names[j % 3] + std::string(j >= 3 ? "x" : ""));
  for (std::size_t i = 0; i < o.ny; ++i) set.outputs.push_back(out_names[i % 3] + std::string(i >= 3 ? "x" : ""));
  std::uniform_real_distribution<double> sched(-2.0, 2.0);
  for (std::size_t p = 0; p < o.np; ++p) {
    OperatingPointResponse op;
    op.point.name = p == 1 ? "r=0.5, h=\"low\"" : "p" + std::to_string(p);
    op.point.scheduling["r"] = sched(rng);
    op.point.scheduling["h"] = sched(rng) * 1e-200;
    if (!o.shared_scheduling && p == 2) op.point.scheduling.erase("h");
    for (std::size_t k = 0; k < o.nf; ++k) {
      MatrixXcd m(static_cast<Eigen::Index>(o.ny), static_cast<Eigen::Index>(o.nu));
      for (Eigen::Index i = 0; i < m.rows(); ++i)
        for (Eigen::Index j = 0; j < m.cols(); ++j) m(i, j) = cd(random_value(rng), random_value(rng));
      op.response.push_back(m);
    }
    const bool with_variance =
        o.variance == SetOptions::Variance::All || (o.variance == SetOptions::Variance::Some && p % 2 == 0);
    if (with_variance)
      for (std::size_t k = 0; k < o.nf; ++k) {
        MatrixXd v(static_cast<Eigen::Index>(o.ny), static_cast<Eigen::Index>(o.nu));
        for (Eigen::Index i = 0; i < v.rows(); ++i)
          for (Eigen::Index j = 0; j < v.cols(); ++j) v(i, j) = std::abs(random_value(rng));
        op.variance.push_back(v);
      }
    set.operating_points.push_back(std::move(op));
  }
  set.validate();
  return set;
}

/// Largest relative error |a - b| / |b| (0 when both are equal, incl. both zero); rel_tol = 0 demands
/// identical bits (so -0.0 must stay -0.0).
::testing::AssertionResult SameNumber(double a, double b, double rel_tol, const std::string& what) {
  const bool ok = rel_tol == 0.0 ? std::bit_cast<std::uint64_t>(a) == std::bit_cast<std::uint64_t>(b)
                                 : (a == b || std::abs(a - b) <= rel_tol * std::abs(b));
  if (ok) return ::testing::AssertionSuccess();
  std::ostringstream os;
  os.precision(17);
  os << what << ": " << a << " vs " << b << " (relative error " << std::abs(a - b) / std::abs(b) << ", tol "
     << rel_tol << ")";
  return ::testing::AssertionFailure() << os.str();
}

/// Compares two sets field by field; returns the worst relative error seen in the numbers.
double ExpectSameSet(const FrequencyResponseSet& a, const FrequencyResponseSet& b, double rel_tol) {
  double worst = 0.0;
  const auto num = [&](double x, double y, const std::string& what) {
    EXPECT_TRUE(SameNumber(x, y, rel_tol, what));
    if (x != y) worst = std::max(worst, std::abs(x - y) / std::abs(y));
  };
  num(a.sample_time, b.sample_time, "sample_time");
  EXPECT_EQ(a.frequency_unit, b.frequency_unit);
  EXPECT_EQ(a.inputs, b.inputs);
  EXPECT_EQ(a.outputs, b.outputs);
  EXPECT_EQ(a.frequencies.size(), b.frequencies.size());
  for (std::size_t k = 0; k < std::min(a.frequencies.size(), b.frequencies.size()); ++k)
    num(a.frequencies[k], b.frequencies[k], "frequencies[" + std::to_string(k) + "]");
  EXPECT_EQ(a.operating_points.size(), b.operating_points.size());
  for (std::size_t p = 0; p < std::min(a.operating_points.size(), b.operating_points.size()); ++p) {
    const auto& x = a.operating_points[p];
    const auto& y = b.operating_points[p];
    const std::string base = "operating_points[" + std::to_string(p) + "]";
    EXPECT_EQ(x.point.name, y.point.name);
    EXPECT_EQ(x.point.scheduling.size(), y.point.scheduling.size()) << base;
    for (const auto& [key, value] : y.point.scheduling) {
      EXPECT_TRUE(x.point.scheduling.count(key)) << base << " lacks scheduling " << key;
      if (x.point.scheduling.count(key)) num(x.point.scheduling.at(key), value, base + ".scheduling." + key);
    }
    EXPECT_EQ(x.response.size(), y.response.size()) << base;
    EXPECT_EQ(x.variance.size(), y.variance.size()) << base;
    for (std::size_t k = 0; k < std::min(x.response.size(), y.response.size()); ++k) {
      if (x.response[k].rows() != y.response[k].rows() || x.response[k].cols() != y.response[k].cols()) {
        ADD_FAILURE() << base << ".response[" << k << "] size differs";
        continue;
      }
      for (Eigen::Index i = 0; i < y.response[k].rows(); ++i)
        for (Eigen::Index j = 0; j < y.response[k].cols(); ++j) {
          const std::string at = base + ".response[" + std::to_string(k) + "](" + std::to_string(i) + "," +
                                 std::to_string(j) + ")";
          num(x.response[k](i, j).real(), y.response[k](i, j).real(), at + ".re");
          num(x.response[k](i, j).imag(), y.response[k](i, j).imag(), at + ".im");
          if (k < x.variance.size() && k < y.variance.size()) num(x.variance[k](i, j), y.variance[k](i, j), at + ".var");
        }
    }
  }
  return worst;
}

std::vector<SetOptions> configurations() {
  std::vector<SetOptions> out;
  SetOptions a;  // continuous, rad/s, 2x3, three points, no variance
  out.push_back(a);
  SetOptions b;
  b.unit = FrequencyUnit::Hertz;
  b.sample_time = 1e-3;
  b.variance = SetOptions::Variance::All;
  out.push_back(b);
  SetOptions c;  // SISO, one point, sampled rad/s, variance
  c.ny = c.nu = 1;
  c.np = 1;
  c.nf = 40;
  c.sample_time = 0.004;
  c.variance = SetOptions::Variance::All;
  out.push_back(c);
  SetOptions d;  // variance at some points only, Hz continuous, single frequency
  d.unit = FrequencyUnit::Hertz;
  d.variance = SetOptions::Variance::Some;
  d.nf = 1;
  out.push_back(d);
  return out;
}

class TempDir {
 public:
  TempDir() {
    path_ = fs::temp_directory_path() /
            ("fdtune_codecs_" + std::to_string(::getpid()) + "_" +
             ::testing::UnitTest::GetInstance()->current_test_info()->name());
    fs::remove_all(path_);
    fs::create_directories(path_);
  }
  ~TempDir() { fs::remove_all(path_); }
  std::string file(const std::string& name) const { return (path_ / name).string(); }
  std::size_t entries() const { return static_cast<std::size_t>(std::distance(fs::directory_iterator(path_), {})); }

 private:
  fs::path path_;
};

template <typename Exception = std::invalid_argument, typename F>
std::string ErrorOf(F f) {
  try {
    f();
  } catch (const Exception& e) {
    return e.what();
  }
  return "<no exception>";
}

// ---------------------------------------------------------------- round trips

TEST(CodecsRoundTrip, JsonTextIsBitExact) {
  std::mt19937 rng(1234);
  for (const SetOptions& o : configurations()) {
    const FrequencyResponseSet set = random_set(rng, o);
    const std::string text = dump_json_checked(to_json(set));
    const FrequencyResponseSet back = frf_set_from_json(parse_json(text));
    EXPECT_EQ(ExpectSameSet(back, set, 0.0), 0.0);
  }
}

TEST(CodecsRoundTrip, CsvWithin1e15Relative) {
  std::mt19937 rng(1234);
  double worst = 0.0;
  for (const SetOptions& o : configurations()) {
    const FrequencyResponseSet set = random_set(rng, o);
    const FrequencyResponseSet back = frf_set_from_csv(to_csv(set));
    worst = std::max(worst, ExpectSameSet(back, set, 1e-15));
  }
  // %.17g identifies every double, so the round trip is in fact exact.
  EXPECT_EQ(worst, 0.0);
}

TEST(CodecsRoundTrip, MatAllContainersAreBitExact) {
  std::mt19937 rng(1234);
  TempDir dir;
  for (const MatVersion version : {MatVersion::V5, MatVersion::V5Uncompressed, MatVersion::V73}) {
    for (const SetOptions& o : configurations()) {
      const FrequencyResponseSet set = random_set(rng, o);
      const std::string path = dir.file("set.mat");
      write_mat(set, path, version);
      const FrequencyResponseSet back = read_mat(path);
      EXPECT_EQ(ExpectSameSet(back, set, 0.0), 0.0) << "version " << static_cast<int>(version);
    }
  }
  EXPECT_EQ(dir.entries(), 1u);  // no temp files left behind
}

TEST(CodecsRoundTrip, ChainThroughEveryFormatByExtension) {
  std::mt19937 rng(1234);
  TempDir dir;
  SetOptions o;
  o.variance = SetOptions::Variance::Some;
  o.unit = FrequencyUnit::Hertz;
  o.sample_time = 0.5e-3;
  const FrequencyResponseSet set = random_set(rng, o);
  write_frf_file(set, dir.file("a.json"));
  write_frf_file(read_frf_file(dir.file("a.json")), dir.file("b.csv"));
  write_frf_file(read_frf_file(dir.file("b.csv")), dir.file("c.mat"), MatVersion::V5);
  write_frf_file(read_frf_file(dir.file("c.mat")), dir.file("d.MAT"), MatVersion::V73);
  write_frf_file(read_frf_file(dir.file("d.MAT")), dir.file("e.json"));
  EXPECT_EQ(ExpectSameSet(read_frf_file(dir.file("e.json")), set, 0.0), 0.0);
  EXPECT_EQ(read_file(dir.file("a.json")), read_file(dir.file("e.json")));
}

TEST(CodecsRoundTrip, StateSpaceJsonIncludingEmptyStates) {
  std::mt19937 rng(1234);
  std::normal_distribution<double> n(0.0, 1.0);
  MatrixXd a(3, 3), b(3, 2), c(1, 3), d(1, 2);
  for (MatrixXd* m : {&a, &b, &c, &d})
    for (Eigen::Index i = 0; i < m->size(); ++i) m->data()[i] = n(rng) * std::pow(10.0, 30.0 * n(rng));
  const StateSpace sys(a, b, c, d, 0.01);
  const StateSpace back = state_space_from_json(parse_json(dump_json_checked(to_json(sys))));
  EXPECT_TRUE(test::CompareMatrices(back.A, sys.A, 0.0));
  EXPECT_TRUE(test::CompareMatrices(back.B, sys.B, 0.0));
  EXPECT_TRUE(test::CompareMatrices(back.C, sys.C, 0.0));
  EXPECT_TRUE(test::CompareMatrices(back.D, sys.D, 0.0));
  EXPECT_EQ(back.sample_time, sys.sample_time);

  MatrixXd gain(2, 3);
  gain << 1, 2, 3, 4, 5, 6;
  const StateSpace k = StateSpace::gain(gain);
  const json j = to_json(k);
  EXPECT_EQ(j["states"], 0);
  EXPECT_EQ(j["A"], json::array());
  EXPECT_EQ(j["B"], json::array());
  EXPECT_EQ(j["C"], json::parse("[[],[]]"));
  const StateSpace kb = state_space_from_json(parse_json(j.dump()));
  EXPECT_EQ(kb.states(), 0);
  EXPECT_EQ(kb.inputs(), 3);
  EXPECT_EQ(kb.outputs(), 2);
  EXPECT_TRUE(test::CompareMatrices(kb.D, gain, 0.0));
  // Without the dimension keys the shapes are inferred from A and D.
  const StateSpace inferred = state_space_from_json(
      json::parse(R"({"schema":"fdtune.ss/1","sample_time":0,"A":[],"B":[],"C":[[],[]],"D":[[1,2,3],[4,5,6]]})"));
  EXPECT_TRUE(test::CompareMatrices(inferred.D, gain, 0.0));
  EXPECT_EQ(inferred.B.rows(), 0);
  EXPECT_EQ(inferred.B.cols(), 3);
}

// ---------------------------------------------------------------- JSON rejections

json small_json() {
  std::mt19937 rng(1234);
  SetOptions o;
  o.nf = 4;
  o.ny = 1;
  o.nu = 2;
  o.np = 2;
  return to_json(random_set(rng, o));
}

TEST(CodecsJson, NullVarianceMeansAbsent) {
  json j = small_json();
  j["operating_points"][0]["variance"] = nullptr;
  EXPECT_TRUE(frf_set_from_json(j).operating_points[0].variance.empty());
}

TEST(CodecsJson, RejectsWrongSchema) {
  json j = small_json();
  j["schema"] = "fdtune.frf/2";
  EXPECT_THAT(ErrorOf([&] { frf_set_from_json(j); }),
              HasSubstr("schema: expected \"fdtune.frf/1\", got \"fdtune.frf/2\""));
}

TEST(CodecsJson, RejectsMissingKey) {
  json j = small_json();
  j.erase("frequencies");
  EXPECT_EQ(ErrorOf([&] { frf_set_from_json(j); }), "frequencies: missing");
  json k = small_json();
  k["operating_points"][1]["response"].erase("im");
  EXPECT_EQ(ErrorOf([&] { frf_set_from_json(k); }), "operating_points[1].response.im: missing");
}

TEST(CodecsJson, RejectsWrongType) {
  json j = small_json();
  j["sample_time"] = "0.001";
  EXPECT_EQ(ErrorOf([&] { frf_set_from_json(j); }), "sample_time: expected a number, got string");
  json k = small_json();
  k["operating_points"][0]["scheduling"]["r"] = true;
  EXPECT_EQ(ErrorOf([&] { frf_set_from_json(k); }), "operating_points[0].scheduling.r: expected a number, got boolean");
}

TEST(CodecsJson, RejectsRaggedArrays) {
  json j = small_json();
  j["operating_points"][1]["response"]["re"][3][0].erase(1);
  EXPECT_EQ(ErrorOf([&] { frf_set_from_json(j); }),
            "operating_points[1].response.re[3][0]: expected 2 entries (inputs), got 1");
  json k = small_json();
  k["operating_points"][0]["variance"] = json::array({1.0});
  EXPECT_EQ(ErrorOf([&] { frf_set_from_json(k); }),
            "operating_points[0].variance: expected 4 entries (frequencies), got 1");
}

TEST(CodecsJson, NaNInResponseGivesValidateMessage) {
  json j = small_json();
  j["operating_points"][1]["response"]["im"][2][0][1] = std::numeric_limits<double>::quiet_NaN();
  EXPECT_EQ(ErrorOf([&] { frf_set_from_json(j); }), "operating_points[1].response[2]: entry (0,1) is not finite");
}

TEST(CodecsJson, RejectsBadGrids) {
  json j = small_json();
  j["frequencies"][2] = j["frequencies"][1].get<double>();
  EXPECT_THAT(ErrorOf([&] { frf_set_from_json(j); }), HasSubstr("frequencies[2]: duplicate frequency"));
  j["frequencies"][2] = j["frequencies"][1].get<double>() * 0.5;
  EXPECT_THAT(ErrorOf([&] { frf_set_from_json(j); }), HasSubstr("frequencies[2]: frequencies must be strictly increasing"));
  json k = small_json();
  k["sample_time"] = 0.01;  // Nyquist 314.16 rad/s, grid goes to 1e4
  EXPECT_THAT(ErrorOf([&] { frf_set_from_json(k); }), HasSubstr("is above the Nyquist frequency 314.159"));
}

TEST(CodecsJson, ParseCapsDepthAndReportsBytePosition) {
  const auto nested = [](int depth) { return std::string(static_cast<std::size_t>(depth), '[') + std::string(static_cast<std::size_t>(depth), ']'); };
  EXPECT_NO_THROW(parse_json(nested(64)));
  EXPECT_EQ(ErrorOf([&] { parse_json(nested(65), "deep.json"); }), "deep.json: JSON nesting deeper than 64 levels");
  EXPECT_EQ(ErrorOf([&] { parse_json(nested(1000000)); }), "input: JSON nesting deeper than 64 levels");
  EXPECT_EQ(ErrorOf([&] { parse_json(nested(5), "x", 4); }), "x: JSON nesting deeper than 4 levels");
  // The stray 3 is byte 15 (1-based): a key was expected after the comma.
  EXPECT_THAT(ErrorOf([&] { parse_json(R"({"a": [1, 2], 3})", "bad.json"); }),
              HasSubstr("bad.json: invalid JSON at byte 15: parse error at line 1, column 15"));
  EXPECT_EQ(ErrorOf([&] { parse_json(R"({"sample_time": 1e400})", "big.json"); }),
            "big.json: invalid JSON: number overflow parsing '1e400'");
}

TEST(CodecsJson, DumpRejectsNonFiniteNamingThePath) {
  json j = small_json();
  j["operating_points"][1]["response"]["re"][3][0][1] = std::numeric_limits<double>::infinity();
  EXPECT_EQ(ErrorOf([&] { dump_json_checked(j); }),
            "operating_points[1].response.re[3][0][1]: number is not finite (inf); JSON cannot hold it");
  EXPECT_EQ(ErrorOf([&] { dump_json_checked(json(std::nan(""))); }), "(root): number is not finite (nan); JSON cannot hold it");
}

TEST(CodecsJson, StateSpaceRejections) {
  const json good = json::parse(R"({"schema":"fdtune.ss/1","sample_time":0,"A":[[1,2],[3,4]],"B":[[1],[0]],
                                   "C":[[0,1]],"D":[[0]]})");
  EXPECT_NO_THROW(state_space_from_json(good));
  json j = good;
  j["schema"] = "fdtune.frf/1";
  EXPECT_EQ(ErrorOf([&] { state_space_from_json(j); }), "schema: expected \"fdtune.ss/1\", got \"fdtune.frf/1\"");
  j = good;
  j["A"][1] = json::array({3});
  EXPECT_EQ(ErrorOf([&] { state_space_from_json(j); }), "A[1]: expected 2 entries (states), got 1");
  j = good;
  j["C"] = json::array({json::array({0, 1, 2})});
  EXPECT_EQ(ErrorOf([&] { state_space_from_json(j); }), "C[0]: expected 2 entries (states), got 3");
  j = good;
  j["states"] = 3;
  EXPECT_EQ(ErrorOf([&] { state_space_from_json(j); }), "A: expected 3 entries (states), got 2");
  j = good;
  j.erase("D");
  EXPECT_EQ(ErrorOf([&] { state_space_from_json(j); }), "D: missing");
}

// ---------------------------------------------------------------- CSV layout and rejections

const char* kCsv =
    "# schema,fdtune.frf/1\n"
    "# sample_time,0.001\n"
    "# frequency_unit,Hz\n"
    "# inputs,u\n"
    "# outputs,y\n"
    "# operating_point,p0,r=0.25\n"
    "# operating_point,p1,r=0.5\n"
    "# free text comment\n"
    "operating_point,frequency_Hz,re(y/u),im(y/u),var(y/u)\n"
    "p0,1,0.5,-0.25,0.01\n"
    "p0,2,0.4,-0.3,0.02\n"
    "p1,1,1.5,-1.25,\n"
    "p1,2,1.4,-1.3,\n";

TEST(CodecsCsv, ReadsTheDocumentedLayout) {
  const FrequencyResponseSet set = frf_set_from_csv(kCsv);
  EXPECT_EQ(set.sample_time, 0.001);
  EXPECT_EQ(set.frequency_unit, FrequencyUnit::Hertz);
  ASSERT_EQ(set.operating_points.size(), 2u);
  EXPECT_EQ(set.operating_points[1].point.scheduling.at("r"), 0.5);
  EXPECT_EQ(set.operating_points[1].response[1](0, 0), cd(1.4, -1.3));
  EXPECT_EQ(set.operating_points[0].variance.size(), 2u);
  EXPECT_TRUE(set.operating_points[1].variance.empty());
  // Writing it again gives the same layout (numbers as %.17g).
  EXPECT_THAT(to_csv(set), HasSubstr("operating_point,frequency_Hz,re(y/u),im(y/u),var(y/u)\n"
                                     "p0,1,0.5,-0.25,0.01\n"));
}

std::string replace(std::string text, const std::string& from, const std::string& to) {
  const auto pos = text.find(from);
  EXPECT_NE(pos, std::string::npos) << from;
  if (pos != std::string::npos) text.replace(pos, from.size(), to);
  return text;
}

TEST(CodecsCsv, ErrorsNameLineAndColumn) {
  EXPECT_EQ(ErrorOf([&] { frf_set_from_csv(replace(kCsv, "p0,2,0.4,-0.3", "p0,2,0.4,x")); }),
            "line 11, column 4 (im(y/u)): expected a finite number, got \"x\"");
  EXPECT_EQ(ErrorOf([&] { frf_set_from_csv(replace(kCsv, "p1,1,1.5", "p1,1,nan")); }),
            "line 12, column 3 (re(y/u)): expected a finite number, got \"nan\"");
  EXPECT_EQ(ErrorOf([&] { frf_set_from_csv(replace(kCsv, "re(y/u)", "re(y/v)")); }),
            "line 9, column 3: expected header \"re(y/u)\", got \"re(y/v)\"");
  EXPECT_EQ(ErrorOf([&] { frf_set_from_csv(replace(kCsv, "p1,2,1.4,-1.3,", "p1,2,1.4")); }),
            "line 13: expected 5 columns, got 3");
  EXPECT_EQ(ErrorOf([&] { frf_set_from_csv(replace(kCsv, "p1,2,", "p2,2,")); }),
            "line 13, column 1: operating point \"p2\" is not declared in a '# operating_point' line");
  EXPECT_EQ(ErrorOf([&] { frf_set_from_csv(replace(kCsv, "p1,2,", "p1,3,")); }),
            "line 13, column 2: frequency 3 differs from row 2 of \"p0\" (2); all operating points share one grid");
  EXPECT_EQ(ErrorOf([&] { frf_set_from_csv(replace(kCsv, "# sample_time,0.001\n", "")); }),
            "sample_time: missing '# sample_time,...' line in the CSV header");
  EXPECT_EQ(ErrorOf([&] { frf_set_from_csv(replace(kCsv, "fdtune.frf/1", "other")); }),
            "line 1, column 2 (schema): expected \"fdtune.frf/1\", got \"other\"");
  EXPECT_THAT(ErrorOf([&] { frf_set_from_csv(replace(kCsv, "frequency_unit,Hz", "frequency_unit,rpm")); }),
              HasSubstr("line 3, column 2 (frequency_unit): unknown frequency unit \"rpm\""));
  // Grid problems come from validate(): 600 Hz is above Nyquist for Ts = 1 ms.
  const std::string above = replace(replace(kCsv, "p0,2,", "p0,600,"), "p1,2,", "p1,600,");
  EXPECT_THAT(ErrorOf([&] { frf_set_from_csv(above); }), HasSubstr("frequencies[1]: frequency 600 is above the Nyquist"));
}

// ---------------------------------------------------------------- MAT layout and rejections

TEST(CodecsMat, SchedulingNamesMustAgree) {
  std::mt19937 rng(1234);
  SetOptions o;
  o.shared_scheduling = false;
  const FrequencyResponseSet set = random_set(rng, o);
  TempDir dir;
  EXPECT_EQ(ErrorOf([&] { write_mat(set, dir.file("x.mat")); }),
            "operating_points[2].scheduling: MAT files require every operating point to have the same scheduling "
            "names (operating_points[0] has h, r; this one has r)");
  EXPECT_EQ(dir.entries(), 0u);
}

TEST(CodecsMat, ReadsMatlabStyleFileWithDroppedSingletonDims) {
  // What MATLAB writes for one point at one frequency: `response` is ny×nu (trailing 1s dropped),
  // no schema, no scheduling.
  TempDir dir;
  const std::string path = dir.file("matlab.mat");
  mat_t* mat = Mat_CreateVer(path.c_str(), nullptr, MAT_FT_MAT5);
  ASSERT_NE(mat, nullptr);
  double re[2] = {1.0, 2.0}, im[2] = {-1.0, 0.5}, f = 3.0, ts = 0.0;
  mat_complex_split_t split{re, im};
  size_t d2[2] = {1, 2}, d11[2] = {1, 1};
  const auto put = [&](matvar_t* v) {
    ASSERT_NE(v, nullptr);
    EXPECT_EQ(Mat_VarWrite(mat, v, MAT_COMPRESSION_NONE), 0);
    Mat_VarFree(v);
  };
  put(Mat_VarCreate("response", MAT_C_DOUBLE, MAT_T_DOUBLE, 2, d2, &split, MAT_F_COMPLEX));
  put(Mat_VarCreate("frequencies", MAT_C_DOUBLE, MAT_T_DOUBLE, 2, d11, &f, 0));
  put(Mat_VarCreate("sample_time", MAT_C_DOUBLE, MAT_T_DOUBLE, 2, d11, &ts, 0));
  char unit[] = "rad/s";
  size_t du[2] = {1, 5};
  put(Mat_VarCreate("frequency_unit", MAT_C_CHAR, MAT_T_UINT8, 2, du, unit, 0));
  const auto cell = [&](const char* name, std::vector<std::string> values) {
    size_t dc[2] = {values.size(), 1};
    matvar_t* c = Mat_VarCreate(name, MAT_C_CELL, MAT_T_CELL, 2, dc, nullptr, 0);
    for (std::size_t i = 0; i < values.size(); ++i) {
      size_t ds[2] = {1, values[i].size()};
      Mat_VarSetCell(c, static_cast<int>(i), Mat_VarCreate(nullptr, MAT_C_CHAR, MAT_T_UINT8, 2, ds, values[i].data(), 0));
    }
    put(c);
  };
  cell("inputs", {"u1", "u2"});
  cell("outputs", {"y"});
  cell("operating_points", {"nominal"});
  Mat_Close(mat);

  const FrequencyResponseSet set = read_mat(path);
  ASSERT_EQ(set.operating_points.size(), 1u);
  EXPECT_EQ(set.operating_points[0].point.name, "nominal");
  EXPECT_EQ(set.inputs, (std::vector<std::string>{"u1", "u2"}));
  EXPECT_EQ(set.operating_points[0].response[0](0, 1), cd(2.0, 0.5));

  // Declaring two inputs' worth of names that do not match the response is rejected with the shape.
  mat = Mat_Open(path.c_str(), MAT_ACC_RDWR);
  ASSERT_NE(mat, nullptr);
  Mat_VarDelete(mat, "inputs");
  cell("inputs", {"u1", "u2", "u3"});
  Mat_Close(mat);
  EXPECT_EQ(ErrorOf([&] { read_mat(path); }),
            path + ": response: expected 1x3x1x1 (outputs x inputs x frequencies x operating_points), got 1x2");
}

TEST(CodecsMat, RejectsNonMatFiles) {
  TempDir dir;
  write_file_atomic(dir.file("junk.mat"), "not a mat file at all, just text that is long enough for a header........"
                                          "..........................................................................");
  EXPECT_THAT(ErrorOf([&] { read_mat(dir.file("junk.mat")); }), HasSubstr("junk.mat: not a MAT file (v5 or v7.3)"));
}

// ---------------------------------------------------------------- files

TEST(CodecsFiles, UnknownExtensionListsSupportedOnes) {
  FrequencyResponseSet set;
  EXPECT_EQ(ErrorOf([&] { read_frf_file("data.txt"); }),
            "data.txt: unsupported extension \".txt\" for an FRF file (supported: .json, .csv, .mat)");
  EXPECT_EQ(ErrorOf([&] { write_frf_file(set, "noext"); }),
            "noext: unsupported extension \"\" for an FRF file (supported: .json, .csv, .mat)");
  EXPECT_EQ(ErrorOf([&] { read_state_space_file("k.mat"); }),
            "k.mat: unsupported extension \".mat\" for a state-space file (supported: .json)");
}

TEST(CodecsFiles, UnreadableFileNamesPathAndErrno) {
  TempDir dir;
  const std::string missing = dir.file("missing.json");
  EXPECT_EQ(ErrorOf<std::system_error>([&] { read_file(missing); }),
            "cannot read \"" + missing + "\": No such file or directory");
  EXPECT_EQ(ErrorOf<std::system_error>([&] { read_frf_file(dir.file("missing.mat")); }),
            "cannot read \"" + dir.file("missing.mat") + "\": No such file or directory");
  fs::create_directories(dir.file("sub.json"));
  EXPECT_EQ(ErrorOf<std::system_error>([&] { read_frf_file(dir.file("sub.json")); }),
            "cannot read \"" + dir.file("sub.json") + "\": Is a directory");
}

TEST(CodecsFiles, ParseErrorsInFilesNameTheFile) {
  TempDir dir;
  write_file_atomic(dir.file("a.json"), "{\"schema\": \"fdtune.frf/1\"}");
  EXPECT_EQ(ErrorOf([&] { read_frf_file(dir.file("a.json")); }), dir.file("a.json") + ": sample_time: missing");
  write_file_atomic(dir.file("b.csv"), "# schema,fdtune.frf/1\n");
  EXPECT_EQ(ErrorOf([&] { read_frf_file(dir.file("b.csv")); }),
            dir.file("b.csv") + ": sample_time: missing '# sample_time,...' line in the CSV header");
}

TEST(CodecsFiles, AtomicWriteReplacesContentAndLeavesNoTemp) {
  TempDir dir;
  const std::string path = dir.file("out.txt");
  write_file_atomic(path, "first");
  write_file_atomic(path, "second, longer");
  EXPECT_EQ(read_file(path), "second, longer");
  EXPECT_EQ(dir.entries(), 1u);
}

/// Limits the size of files this process may write, so that writes fail with EFBIG.
class FileSizeLimit {
 public:
  explicit FileSizeLimit(rlim_t bytes) {
    getrlimit(RLIMIT_FSIZE, &saved_);
    old_handler_ = signal(SIGXFSZ, SIG_IGN);
    rlimit limit = saved_;
    limit.rlim_cur = bytes;
    setrlimit(RLIMIT_FSIZE, &limit);
  }
  ~FileSizeLimit() {
    setrlimit(RLIMIT_FSIZE, &saved_);
    signal(SIGXFSZ, old_handler_);
  }

 private:
  rlimit saved_{};
  sighandler_t old_handler_;
};

TEST(CodecsFiles, FailedWriteLeavesExistingFileIntact) {
  TempDir dir;
  std::mt19937 rng(1234);
  SetOptions o;
  o.nf = 2000;
  const FrequencyResponseSet big = random_set(rng, o);
  SetOptions s;
  s.nf = 2;
  s.np = 1;
  const FrequencyResponseSet small = random_set(rng, s);
  for (const std::string name : {"keep.json", "keep.csv", "keep.mat"}) {
    const std::string path = dir.file(name);
    write_frf_file(small, path, MatVersion::V5Uncompressed);
    const std::string before = read_file(path);
    {
      FileSizeLimit limit(64 * 1024);
      const std::string error = ErrorOf<std::exception>([&] { write_frf_file(big, path, MatVersion::V5Uncompressed); });
      EXPECT_THAT(error, HasSubstr(path)) << name;
    }
    EXPECT_EQ(read_file(path), before) << name;
    EXPECT_EQ(ExpectSameSet(read_frf_file(path), small, 0.0), 0.0) << name;
  }
  EXPECT_EQ(dir.entries(), 3u);  // the temp files were removed
}

}  // namespace
}  // namespace fdtune
