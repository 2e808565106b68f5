#pragma once
// Internal: the design's per-point report (controller and feedforward at each operating point,
// the weighted channels on the design and the measured grid, Nyquist stability, margins,
// sensitivity peaks) and the balanced-truncation reduction with its before/after comparison.
// The loop quantities (L = P K, Nyquist, margins, peaks) come from analyze_loop (loop_analysis.h).
#include "convex_step.h"

#include "fdtune/engine/frequency_response.h"
#include "fdtune/engine/synthesis/design.h"
#include "fdtune/engine/synthesis/spec.h"

#include <vector>

namespace fdtune::synthesis::detail {

/// Fills result.points, result.reduction, result.worst_hinf_check/where and appends reduction
/// failures to result.message, from result.feedback (and result.feedforward) at the points `pts`
/// on the measured grid of `frf` (result.check_frequencies) and its design subset `didx`
/// (result.design_frequencies). Points run in parallel on spec.threads threads, merged in order.
/// With a generalized plant, `frf` is its −P22 and `generalized` the whole plant (F_l objectives).
void report_points(const FrequencyResponseSet& frf, const DesignSpec& spec, const std::vector<PointData>& pts,
                   const std::vector<int>& didx, DesignResult& result, const FrequencyResponseSet* generalized = nullptr);

}  // namespace fdtune::synthesis::detail
