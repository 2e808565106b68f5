// fdtune.analysis/1 JSON of loop reports (docs/CLI.md): what `fdtune analyze --json` and the
// server's analyze job write.
#include "fdtune/engine/codecs.h"

#include "fdtune/engine/loop_analysis.h"
#include "fdtune/engine/types.h"

#include <nlohmann/json.hpp>

#include <algorithm>
#include <cmath>
#include <string>

namespace fdtune {
namespace {

using nlohmann::json;

json margins_json(const Margins& m, std::size_t channel, double ts) {
  return {{"channel", channel + 1},
          {"gain_margin_db", number_or_marker(m.gain_margin_db)},
          {"phase_crossover_rad_s", number_or_marker(m.phase_crossover_rad_s)},
          {"phase_margin_deg", number_or_marker(m.phase_margin_deg)},
          {"crossover_rad_s", number_or_marker(m.crossover_rad_s)},
          {"delay_margin_s", number_or_marker(m.delay_margin_s)},
          {"delay_margin_samples", ts > 0.0 ? number_or_marker(m.delay_margin_samples) : json(nullptr)}};
}

}  // namespace

json number_or_marker(double v) {
  if (std::isnan(v)) return nullptr;
  if (std::isinf(v)) return v > 0 ? "inf" : "-inf";
  return v;
}

json analysis_to_json(const FrequencyResponseSet& plant, const std::vector<LoopReport>& loops) {
  if (loops.size() != plant.operating_points.size())
    throw_invalid("loops", "expected one report per operating point (" + std::to_string(plant.operating_points.size()) + "), got " +
                               std::to_string(loops.size()));
  const double ts = plant.sample_time;
  const bool shared_counts = std::all_of(loops.begin(), loops.end(), [&](const LoopReport& l) {
    return l.open_loop_unstable == loops.front().open_loop_unstable && l.integrators == loops.front().integrators;
  });
  json report = {{"schema", "fdtune.analysis/1"},
                 {"sample_time", ts},
                 {"loop", plant.ny() == 1 && plant.nu() == 1 ? "siso" : "loop-at-a-time"},
                 {"operating_points", json::array()}};
  auto counts = [](json& j, const LoopReport& l) {
    j["open_loop_unstable_poles"] = l.open_loop_unstable;
    j["integrators"] = l.integrators;
  };
  if (shared_counts && !loops.empty()) counts(report, loops.front());
  for (std::size_t i = 0; i < loops.size(); ++i) {
    const LoopReport& l = loops[i];
    const OperatingPoint& point = plant.operating_points[i].point;
    json op = {{"name", point.name}, {"scheduling", json::object()}};
    for (const auto& [key, value] : point.scheduling) op["scheduling"][key] = value;
    if (!shared_counts) counts(op, l);
    op["stable"] = l.nyquist.stable;
    op["encirclements"] = l.nyquist.encirclements;
    op["closed_loop_unstable"] = l.nyquist.closed_loop_unstable;
    op["min_distance"] = number_or_marker(l.nyquist.min_distance);
    op["channels"] = json::array();
    for (std::size_t c = 0; c < l.margins.size(); ++c) op["channels"].push_back(margins_json(l.margins[c], c, ts));
    op["max_sensitivity_db"] = number_or_marker(l.peaks.max_sensitivity_db);
    op["max_sensitivity_rad_s"] = number_or_marker(l.peaks.max_sensitivity_rad_s);
    op["max_complementary_db"] = number_or_marker(l.peaks.max_complementary_db);
    op["max_complementary_rad_s"] = number_or_marker(l.peaks.max_complementary_rad_s);
    report["operating_points"].push_back(std::move(op));
  }
  return report;
}

}  // namespace fdtune
