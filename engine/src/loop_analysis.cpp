// One analysis of the loop L = P K: Nyquist verdict, margins and sensitivity peaks.
#include "fdtune/engine/loop_analysis.h"

#include "fdtune/engine/types.h"
#include "loop_checks.h"

#include <algorithm>
#include <limits>
#include <string>

namespace fdtune {
namespace {

void check_options(const LoopOptions& options) {
  if (options.plant.unstable < 0)
    throw_invalid("options.plant.unstable", "must be ≥ 0, got " + std::to_string(options.plant.unstable));
  if (options.plant.integrators < 0)
    throw_invalid("options.plant.integrators", "must be ≥ 0, got " + std::to_string(options.plant.integrators));
}

/// The loop at one point from the plant's and the controller's responses on the same grid.
LoopReport analyze_point(const FrequencyResponse& plant, const FrequencyResponse& controller, const PoleCount& poles,
                         const LoopOptions& options) {
  LoopReport r;
  r.open_loop_unstable = options.plant.unstable + poles.unstable;
  r.integrators = options.plant.integrators + poles.integrators;
  r.controller_boundary_poles = poles.other_boundary;
  FrequencyResponse loop;
  loop.frequencies = plant.frequencies;
  loop.sample_time = plant.sample_time;
  loop.data.resize(plant.data.size());
  for (std::size_t k = 0; k < plant.data.size(); ++k) loop.data[k].noalias() = plant.data[k] * controller.data[k];
  if (poles.other_boundary == 0)
    r.nyquist = nyquist_stability(loop, r.open_loop_unstable, r.integrators);
  else
    r.nyquist.closed_loop_unstable = -1;
  if (options.stability_only) return r;
  const bool siso = plant.outputs() == 1 && plant.inputs() == 1;
  r.margins = siso ? std::vector<Margins>{margins(loop)} : loop_at_a_time_margins(plant, controller);
  r.peaks = sensitivity_peaks(plant, controller);
  return r;
}

}  // namespace

namespace detail {

void check_controller_closes_loop(const StateSpace& controller, Eigen::Index plant_outputs, Eigen::Index plant_inputs,
                                  double sample_time) {
  controller.validate("controller");
  if (controller.sample_time != sample_time)
    throw_invalid("controller.sample_time", "must equal the plant's, got " + format_number(controller.sample_time) +
                                                " vs " + format_number(sample_time));
  if (controller.inputs() != plant_outputs || controller.outputs() != plant_inputs)
    throw_invalid("controller", "is " + std::to_string(controller.outputs()) + "x" +
                                    std::to_string(controller.inputs()) + ", expected " +
                                    std::to_string(plant_inputs) + "x" + std::to_string(plant_outputs));
}

}  // namespace detail

double LoopReport::min_phase_margin_deg() const {
  double v = std::numeric_limits<double>::infinity();
  for (const Margins& m : margins) v = std::min(v, m.phase_margin_deg);
  return v;
}

LoopReport analyze_loop(const FrequencyResponse& plant, const StateSpace& controller, const LoopOptions& options) {
  check_options(options);
  plant.validate("plant");
  detail::check_controller_closes_loop(controller, plant.outputs(), plant.inputs(), plant.sample_time);
  return analyze_point(plant, frequency_response(controller, plant.frequencies), count_poles(controller), options);
}

std::vector<LoopReport> analyze_loop(const FrequencyResponseSet& plant, const StateSpace& controller,
                                     const LoopOptions& options) {
  check_options(options);
  plant.validate();
  detail::check_controller_closes_loop(controller, plant.ny(), plant.nu(), plant.sample_time);
  const FrequencyResponse kf = frequency_response(controller, plant.frequencies_rad_s());
  const PoleCount poles = count_poles(controller);
  std::vector<LoopReport> out;
  out.reserve(plant.operating_points.size());
  for (std::size_t p = 0; p < plant.operating_points.size(); ++p)
    out.push_back(analyze_point(plant.response(p), kf, poles, options));
  return out;
}

}  // namespace fdtune
