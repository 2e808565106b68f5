#pragma once
// The progress printer of `fdtune design` (a DesignOptions::progress callback).
#include "fdtune/engine/synthesis/design.h"

#include <chrono>
#include <ostream>
#include <string>

namespace fdtune {

/// Prints a design's progress. Terminal: one line per step redrawn in place (carriage return) at
/// every solver iteration — stage, step k/n, iteration, relative gap, primal objective, elapsed
/// time since the design started — replaced by the step's one-line summary when it finishes.
/// Plain (not a terminal): only the summaries. Verbose: the full log, one line per solver
/// iteration and one per stage ("fdtune design: ..."), no summaries. `log`, if given, also gets
/// the full log whatever the mode.
class DesignProgressPrinter {
 public:
  enum class Mode { Terminal, Plain, Verbose };
  DesignProgressPrinter(std::ostream& err, Mode mode, std::ostream* log = nullptr);
  void operator()(const synthesis::DesignProgress& p);
  /// Clears a progress line left on the terminal (call when the design returns).
  void finish();

  /// The full log's line for one event ("fdtune design: feedback step 2/5, solver iteration ...").
  static std::string log_line(const synthesis::DesignProgress& p);
  /// A finished step's summary ("fdtune design: feedback step 2/5: optimal, objective ..., accepted").
  static std::string summary_line(const synthesis::DesignProgress& p);

 private:
  std::string progress_line(const synthesis::DesignProgress& p) const;
  void draw(const std::string& line);

  std::ostream& err_;
  Mode mode_;
  std::ostream* log_;
  std::chrono::steady_clock::time_point start_;
  bool line_open_ = false;  ///< a progress line is on the terminal
};

}  // namespace fdtune
