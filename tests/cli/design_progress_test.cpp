// The progress printer of `fdtune design`: a redrawn line per step on a terminal, only the step
// summaries otherwise, the full per-iteration log with --verbose or into a log stream.
#include "design_progress.h"

#include "fdtune/engine/sdp/solver.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <algorithm>
#include <sstream>
#include <string>
#include <vector>

namespace fdtune {
namespace {
using synthesis::DesignProgress;
using synthesis::StepRecord;
using ::testing::HasSubstr;
using ::testing::Not;

/// A design's events: the fit stage, then `steps` feedback steps of `iterations` solver iterations each.
void feed(DesignProgressPrinter& printer, int steps, int iterations) {
  printer(DesignProgress{"fit", 0, 0, nullptr, nullptr, 0});
  for (int s = 1; s <= steps; ++s) {
    for (int i = 1; i <= iterations; ++i) {
      sdp::IterationInfo info;
      info.iteration = i;
      info.gap = 1.0 / (i * 10);
      info.primal_objective = 2.0 + 1.0 / i;
      printer(DesignProgress{"feedback", s, steps, &info, nullptr, 0});
    }
    StepRecord rec;
    rec.stage = "feedback";
    rec.step = s;
    rec.solver_status = sdp::Status::Optimal;
    rec.objective = 1.5 / s;
    rec.solver_iterations = iterations;
    rec.accepted = true;
    printer(DesignProgress{"feedback", s, steps, nullptr, &rec, rec.objective});
  }
  printer.finish();
}

long count(const std::string& s, char c) { return std::count(s.begin(), s.end(), c); }

TEST(DesignProgressPrinter, TerminalRedrawsOneLinePerStepAndKeepsTheSummaries) {
  std::ostringstream err;
  DesignProgressPrinter printer(err, DesignProgressPrinter::Mode::Terminal);
  feed(printer, 2, 5);
  const std::string text = err.str();
  EXPECT_EQ(count(text, '\n'), 2) << "one finished line per step:\n" << text;
  EXPECT_GE(count(text, '\r'), 1 + 2 * 5) << "every event redraws the line";
  EXPECT_THAT(text, HasSubstr("\rfdtune design: feedback step 2/2, iteration 5, gap 2.00e-02, objective 2.2,"));
  EXPECT_THAT(text, HasSubstr("fdtune design: feedback step 1/2: optimal, objective 1.5, 5 iterations"));
  EXPECT_THAT(text, HasSubstr("fdtune design: feedback step 2/2: optimal, objective 0.75, 5 iterations"));
  EXPECT_THAT(text, Not(HasSubstr("solver iteration")));
}

TEST(DesignProgressPrinter, PlainPrintsOnlyTheSummariesAndTheLogGetsEveryIteration) {
  std::ostringstream err, log;
  DesignProgressPrinter printer(err, DesignProgressPrinter::Mode::Plain, &log);
  feed(printer, 3, 4);
  EXPECT_EQ(count(err.str(), '\n'), 3) << err.str();
  EXPECT_EQ(count(err.str(), '\r'), 0) << "no terminal control in plain output";
  EXPECT_EQ(err.str().find('\033'), std::string::npos);
  EXPECT_EQ(count(log.str(), '\n'), 1 + 3 * 4) << log.str();
  EXPECT_THAT(log.str(), HasSubstr("fdtune design: feedback step 3/3, solver iteration 4, objective 2.25, gap 2.50e-02"));
  EXPECT_THAT(log.str(), HasSubstr("fdtune design: fit\n"));
}

TEST(DesignProgressPrinter, VerbosePrintsTheFullLog) {
  std::ostringstream err;
  DesignProgressPrinter printer(err, DesignProgressPrinter::Mode::Verbose);
  feed(printer, 2, 3);
  EXPECT_EQ(count(err.str(), '\n'), 1 + 2 * 3) << err.str();
  EXPECT_THAT(err.str(), HasSubstr("fdtune design: feedback step 1/2, solver iteration 1, objective 3, gap 1.00e-01"));
}

TEST(DesignProgressPrinter, ShowsTheCertificationRoundsAndTheMeasuredRatio) {
  std::ostringstream err, log;
  DesignProgressPrinter printer(err, DesignProgressPrinter::Mode::Terminal, &log);
  sdp::IterationInfo info;
  info.iteration = 3;
  info.gap = 0.01;
  info.primal_objective = 2;
  printer(DesignProgress{"feedback", 1, 2, &info, nullptr, 0, 2});
  StepRecord rec;
  rec.stage = "feedback";
  rec.step = 1;
  rec.solver_status = sdp::Status::Optimal;
  rec.objective = 1.5;
  rec.solver_iterations = 30;
  rec.accepted = true;
  rec.solver_gap = 1e-7;
  rec.certify_rounds = 2;
  rec.hinf_measured = 0.9999871;
  printer(DesignProgress{"feedback", 1, 2, nullptr, &rec, rec.objective});
  printer.finish();
  EXPECT_THAT(err.str(), HasSubstr("\rfdtune design: feedback step 1/2, certification round 2, iteration 3,"));
  EXPECT_THAT(err.str(), HasSubstr("gap 1.0e-07, measured H-inf ratio 0.999987 after 2 certification round(s),"));
  EXPECT_THAT(log.str(), HasSubstr("fdtune design: feedback step 1/2, certification round 2, solver iteration 3,"));
}

}  // namespace
}  // namespace fdtune
