// The progress printer of `fdtune design` (design_progress.h).
#include "design_progress.h"

#include "fdtune/engine/sdp/solver.h"

#include <cmath>
#include <cstdio>

namespace fdtune {

DesignProgressPrinter::DesignProgressPrinter(std::ostream& err, Mode mode, std::ostream* log)
    : err_(err), mode_(mode), log_(log), start_(std::chrono::steady_clock::now()) {}

namespace {
/// ", certification round R" while a step is solved again with added samples, else "".
std::string round_text(const synthesis::DesignProgress& p) {
  return p.round > 0 ? ", certification round " + std::to_string(p.round) : std::string();
}
}  // namespace

std::string DesignProgressPrinter::log_line(const synthesis::DesignProgress& p) {
  char line[256];
  if (p.solver)
    std::snprintf(line, sizeof line, "fdtune design: %s step %d/%d%s, solver iteration %d, objective %.6g, gap %.2e, %.1f s\n",
                  p.stage.c_str(), p.step, p.max_steps, round_text(p).c_str(), p.solver->iteration, p.solver->primal_objective,
                  p.solver->gap, p.solver->elapsed_s);
  else
    std::snprintf(line, sizeof line, "fdtune design: %s\n", p.stage.c_str());
  return line;
}

std::string DesignProgressPrinter::summary_line(const synthesis::DesignProgress& p) {
  const synthesis::StepRecord& s = *p.finished;
  char cert[128] = "";
  if (!std::isnan(s.hinf_measured))
    std::snprintf(cert, sizeof cert, ", measured H-inf ratio %.6f after %d certification round(s)", s.hinf_measured, s.certify_rounds);
  char line[448];
  std::snprintf(line, sizeof line, "fdtune design: %s step %d/%d: %s%s, objective %.8g, %d iterations, gap %.1e%s, %.3f s, %s\n",
                s.stage.c_str(), s.step, p.max_steps, sdp::to_string(s.solver_status).c_str(), s.near_optimal ? " (near optimal)" : "",
                s.objective, s.solver_iterations, s.solver_gap, cert, s.time_s, s.accepted ? "accepted" : "rejected");
  return line;
}

std::string DesignProgressPrinter::progress_line(const synthesis::DesignProgress& p) const {
  const double elapsed = std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count();
  char line[256];
  if (p.solver)
    std::snprintf(line, sizeof line, "fdtune design: %s step %d/%d%s, iteration %d, gap %.2e, objective %.6g, %.1f s", p.stage.c_str(),
                  p.step, p.max_steps, round_text(p).c_str(), p.solver->iteration, p.solver->gap, p.solver->primal_objective, elapsed);
  else
    std::snprintf(line, sizeof line, "fdtune design: %s, %.1f s", p.stage.c_str(), elapsed);
  return line;
}

void DesignProgressPrinter::draw(const std::string& line) {
  err_ << "\r" << line << "\033[K" << std::flush;  // (erase to the end of the line)
  line_open_ = true;
}

void DesignProgressPrinter::operator()(const synthesis::DesignProgress& p) {
  if (log_ && !p.finished) *log_ << log_line(p) << std::flush;
  switch (mode_) {
    case Mode::Verbose:
      if (!p.finished) err_ << log_line(p) << std::flush;
      break;
    case Mode::Plain:
      if (p.finished) err_ << summary_line(p) << std::flush;
      break;
    case Mode::Terminal:
      if (p.finished) {
        std::string line = summary_line(p);
        line.pop_back();  // (the newline goes after the erase)
        err_ << "\r" << line << "\033[K\n" << std::flush;
        line_open_ = false;
      } else {
        draw(progress_line(p));
      }
      break;
  }
}

void DesignProgressPrinter::finish() {
  if (line_open_) err_ << "\r\033[K" << std::flush;
  line_open_ = false;
}

}  // namespace fdtune
