#pragma once
// JSON codecs of a design (docs/DESIGN_SPEC.md): the `fdtune.design/1` result and the
// `fdtune.lpv/1` factor pair.

#include "fdtune/engine/synthesis/design.h"

#include <nlohmann/json.hpp>

namespace fdtune::synthesis {

/// `fdtune.design/1` JSON (checked for non-finite numbers on dump).
nlohmann::json to_json(const DesignResult& result);
/// One record of the design's `history` (stage, step, solver_status, objective, convex_bound,
/// hinf_worst, min_gamma, solver_iterations, time_s, accepted, near_optimal, solver_gap,
/// certify_rounds, added_samples, hinf_measured).
nlohmann::json to_json(const StepRecord& step);
/// The result's `certification` object (enabled, certified, tolerance, worst_ratio, stage, point,
/// channel, frequency_rad_s, rounds, added_frequencies_rad_s, feedback_added_rad_s).
nlohmann::json to_json(const CertificationReport& certification);
/// `fdtune.lpv/1` JSON of factors (schema, sample_time, scheduling map, A, B, C_X, C_Y, D1, D2).
nlohmann::json to_json(const LpvFactors& factors);
/// Inverse of to_json(LpvFactors); throws std::invalid_argument naming the field.
LpvFactors lpv_factors_from_json(const nlohmann::json& j);

}  // namespace fdtune::synthesis
