// fdtune sdp solve: output on a small file, JSON, the per-iteration print, usage errors.
#include "fdtune/engine/sdp/sdpa_format.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include <filesystem>
#include <fstream>
#include <sstream>

namespace fdtune {
int run_sdp_command(const std::vector<std::string>& args, std::ostream& out, std::ostream& err);
}

namespace {

using ::testing::HasSubstr;

/// A small SDPA file, one per test (ctest runs the tests as parallel processes: a shared path
/// was rewritten under another test's reader).
std::string tiny_file() {
  const std::string name = ::testing::UnitTest::GetInstance()->current_test_info()->name();
  const std::string path = (std::filesystem::temp_directory_path() / ("fdtune_sdp_cli_tiny_" + name + ".dat-s")).string();
  std::ofstream(path) << "\"min x1 s.t. [x1 1; 1 x2] >= 0, x2 <= 2\n2\n2\n2 -1\n1 0\n0 1 1 2 1\n0 2 1 1 -2\n"
                         "1 1 1 1 1\n2 1 2 2 1\n2 2 1 1 -1\n";
  return path;
}

TEST(SdpCli, SolvePrintsStatusObjectiveAndIterations) {
  std::ostringstream out, err;
  ASSERT_EQ(fdtune::run_sdp_command({"solve", tiny_file()}, out, err), 0) << err.str();
  EXPECT_THAT(out.str(), HasSubstr("status: optimal"));
  EXPECT_THAT(out.str(), HasSubstr("objective: 0.5"));
  EXPECT_THAT(out.str(), HasSubstr("iterations:"));
}

TEST(SdpCli, JsonOutputHasTheOptimum) {
  std::ostringstream out, err;
  ASSERT_EQ(fdtune::run_sdp_command({"solve", tiny_file(), "--json", "--threads", "2"}, out, err), 0) << err.str();
  const nlohmann::json j = nlohmann::json::parse(out.str());
  EXPECT_EQ(j["status"], "optimal");
  EXPECT_NEAR(j["objective"].get<double>(), 0.5, 1e-8);
  EXPECT_NEAR(j["x"][1].get<double>(), 2.0, 1e-6);
}

TEST(SdpCli, IteratesPrintsOneFullPrecisionLinePerIteration) {
  std::ostringstream out, err;
  ASSERT_EQ(fdtune::run_sdp_command({"solve", tiny_file(), "--iterates", "--json"}, out, err), 0) << err.str();
  std::istringstream lines(out.str());
  std::string line, json_text, last;
  int count = 0;
  while (std::getline(lines, line)) {
    if (line.rfind("it ", 0) == 0) {
      ++count;
      EXPECT_EQ(line.rfind("it " + std::to_string(count) + " p ", 0), 0u) << line;
      last = line;
    } else {
      json_text += line + "\n";
    }
  }
  const nlohmann::json j = nlohmann::json::parse(json_text);
  EXPECT_EQ(count, j["iterations"].get<int>());
  // the last iterate's primal objective, at full precision, is the result's
  std::istringstream fields(last);
  std::string it, n, p;
  double objective = 0;
  fields >> it >> n >> p >> objective;
  EXPECT_EQ(objective, j["objective"].get<double>());
}

TEST(SdpCli, UsageErrorsExitTwoWithOneLine) {
  std::ostringstream out, err;
  EXPECT_EQ(fdtune::run_sdp_command({"solve"}, out, err), 2);
  EXPECT_THAT(err.str(), HasSubstr("fdtune: sdp: missing FILE.dat-s"));
  err.str("");
  EXPECT_EQ(fdtune::run_sdp_command({"solve", "/nonexistent.dat-s"}, out, err), 2);
  EXPECT_THAT(err.str(), HasSubstr("cannot open '/nonexistent.dat-s'"));
  err.str("");
  EXPECT_EQ(fdtune::run_sdp_command({"solve", tiny_file(), "--threads", "x"}, out, err), 2);
  EXPECT_THAT(err.str(), HasSubstr("--threads: expected a positive integer, got 'x'"));
  err.str("");
  EXPECT_EQ(fdtune::run_sdp_command({"frobnicate"}, out, err), 2);
  EXPECT_THAT(err.str(), HasSubstr("unknown subcommand 'frobnicate'"));
}

}  // namespace
