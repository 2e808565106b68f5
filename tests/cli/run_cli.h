#pragma once
// run_cli in-process with its status and both streams captured (the CLI tests' common helper).
#include "commands.h"

#include <gtest/gtest.h>

#include <unistd.h>

#include <filesystem>

#include <sstream>
#include <string>
#include <vector>

namespace fdtune {

struct Result {
  int code = -1;
  std::string out, err;
};

inline Result RunCli(const std::vector<std::string>& args) {
  std::ostringstream out, err;
  Result r;
  r.code = run_cli(args, out, err);
  r.out = out.str();
  r.err = err.str();
  return r;
}

/// A fixture with a fresh directory per test (removed afterwards) for the files a command writes.
class CliDirectoryTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = std::filesystem::temp_directory_path() / ("fdtune_cli_" + std::to_string(::getpid()) + "_" +
                                                     ::testing::UnitTest::GetInstance()->current_test_info()->test_suite_name() +
                                                     "_" + ::testing::UnitTest::GetInstance()->current_test_info()->name());
    std::filesystem::remove_all(dir_);
    std::filesystem::create_directories(dir_);
  }
  void TearDown() override { std::filesystem::remove_all(dir_); }
  std::string file(const std::string& name) const { return (dir_ / name).string(); }
  std::filesystem::path dir_;
};

}  // namespace fdtune
