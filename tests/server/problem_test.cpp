#include "fdtune/server/problem.h"

#include <gtest/gtest.h>

#include <stdexcept>

namespace fdtune::server {
namespace {

TEST(Problem, InvalidArgumentBecomes400WithTheField) {
  const Problem p = problem_from_exception(std::invalid_argument("operating_points[2].name: is empty"), "/api/frf");
  EXPECT_EQ(p.status, 400);
  EXPECT_EQ(p.extensions.at("field"), "operating_points[2].name");
  const auto j = nlohmann::json::parse(to_problem_json(p));
  EXPECT_EQ(j.at("status"), 400);
  EXPECT_EQ(j.at("detail"), "operating_points[2].name: is empty");
  EXPECT_EQ(j.at("instance"), "/api/frf");
  EXPECT_EQ(j.at("type"), "about:blank");
}

TEST(Problem, OtherErrorsBecome500WithoutLeakingTheMessage) {
  const Problem p = problem_from_exception(std::runtime_error("secret path /root/x"), "/api/design");
  EXPECT_EQ(p.status, 500);
  EXPECT_EQ(p.detail.find("secret"), std::string::npos);
}

TEST(Problem, InvalidUtf8IsReplacedNotThrown) {
  Problem p;
  p.status = 400;
  p.title = "Invalid input";
  p.detail = std::string("bad byte \xff here");
  EXPECT_NO_THROW(nlohmann::json::parse(to_problem_json(p)));
}

}  // namespace
}  // namespace fdtune::server
