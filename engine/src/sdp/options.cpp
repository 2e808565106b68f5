// sdp::Options checked before a solve: each setting out of its range is rejected by name.
#include "fdtune/engine/sdp/solver.h"

#include "fdtune/engine/types.h"

#include <cmath>
#include <string>

namespace fdtune::sdp {

namespace {

void require(bool ok, const char* field, const std::string& rule, const std::string& value) {
  if (!ok) throw_invalid(std::string("options.") + field, rule + ", got " + value);
}
void positive(double v, const char* field) {
  require(std::isfinite(v) && v > 0, field, "must be finite and > 0", format_number(v));
}
void non_negative(double v, const char* field, const std::string& note = "") {
  require(std::isfinite(v) && v >= 0, field, "must be finite and >= 0" + note, format_number(v));
}

}  // namespace

void validate(const Options& o) {
  positive(o.gap_tolerance, "gap_tolerance");
  positive(o.feasibility_tolerance, "feasibility_tolerance");
  non_negative(o.dual_feasibility_tolerance, "dual_feasibility_tolerance", " (0: feasibility_tolerance)");
  positive(o.infeasibility_tolerance, "infeasibility_tolerance");
  require(o.max_iterations >= 1, "max_iterations", "must be >= 1", std::to_string(o.max_iterations));
  require(!std::isnan(o.time_limit_s) && o.time_limit_s > 0, "time_limit_s", "must be > 0 (inf: no limit)",
          format_number(o.time_limit_s));
  require(o.threads >= 0 && o.threads <= kMaxThreads, "threads",
          "must be in 0.." + std::to_string(kMaxThreads) + " (0: one thread)", std::to_string(o.threads));
  require(std::isfinite(o.step_fraction) && o.step_fraction > 0 && o.step_fraction < 1, "step_fraction",
          "must be in (0, 1)", format_number(o.step_fraction));
  non_negative(o.snapshot_gap, "snapshot_gap", " (0: no snapshot)");
}

}  // namespace fdtune::sdp
