#pragma once
// The jobs' work: thin calls of the same engine/models functions the CLI uses, on JSON documents
// the workspace stores, plus the compact plot payloads the REST API and the WebSocket stream send.
// No numerics here: everything numeric lives in engine/ or models/. Parameters are validated and a
// bad one throws std::invalid_argument("field: reason") with the field as a JSON pointer path
// ("/grid/3/r"); numerical outcomes are statuses inside the returned documents.

#include "fdtune/engine/frequency_response.h"

#include <nlohmann/json.hpp>

#include <atomic>
#include <functional>
#include <string>
#include <vector>

namespace fdtune::server {

/// What a running job reports and obeys.
struct JobContext {
  /// Fraction done in [0, 1] and a short stage text ("measuring point 3/15").
  std::function<void(double fraction, const std::string& stage)> progress;
  /// A streamed event of the job, e.g. {"type":"step","stage":"feedback","step":2,"objective":...}
  /// or {"type":"iteration",...}; the App adds the job id and topic.
  std::function<void(const nlohmann::json& event)> event;
  /// Set by DELETE /jobs/{id}, a superseding re-tune, the time limit or shutdown; the work stops
  /// within 1 s of it and returns with status "cancelled".
  const std::atomic<bool>* cancel = nullptr;
  bool cancelled() const { return cancel != nullptr && cancel->load(std::memory_order_relaxed); }
};

/// The simulated arms (GET /models): id, title, parameters (the model file), inputs/outputs,
/// default operating grid.
nlohmann::json model_catalogue();

/// Measure job: {"model": "cylindrical", "grid": "default" | [{"r":..,"h":..,"theta":..}, ...],
/// "compensation": true, "seed": N, ...}. Returns the measured FRF set with variance.
FrequencyResponseSet run_measure(const nlohmann::json& params, JobContext& ctx);

/// What a design job produces; the App stores each piece as its own resource/download.
struct DesignOutput {
  nlohmann::json design;                      ///< the fdtune.design/1 document
  std::string c_header;                       ///< the C header export
  std::vector<nlohmann::json> point_controllers;  ///< fdtune.ss/1 per operating point (K, then F)
  std::string status;                         ///< the DesignStatus string
};

/// Design job: `spec` is a fdtune.design_spec/1 document whose FRF reference has been resolved by
/// the App to `frf`. `warm`, when not null, is a stored fdtune.design/1 to start from (re-tune).
DesignOutput run_design(const nlohmann::json& spec, const FrequencyResponseSet& frf,
                        const nlohmann::json* warm, JobContext& ctx);

/// Applies a re-tune change {"weights": {...}, "bounds": {...}, "order": n, "preview": N_a, ...}
/// to a spec (the parts it names, validated); returns the new spec.
nlohmann::json apply_retune(const nlohmann::json& spec, const nlohmann::json& change);

/// Simulate job: Hilbert run of a design (or "open-loop" / "pid") on a simulated arm:
/// {"model": "cylindrical", "controller": "open-loop"|"pid"|"design", "reference": "hilbert",
/// "hilbert_order": 2, "max_speed": 0.1, ...}. Returns the run document (δ L2/RMS/max, samples).
nlohmann::json run_simulate(const nlohmann::json& params, const nlohmann::json* design,
                            const FrequencyResponseSet* frf, JobContext& ctx);

/// Analyze job: the loop analysis of a controller (fdtune.ss/1 or a design) on an FRF set.
nlohmann::json run_analyze(const nlohmann::json& params, const FrequencyResponseSet& frf,
                           const nlohmann::json& controller, JobContext& ctx);

/// Bode plot payload of an FRF set: {"frequency": [...] (unit), "unit": "rad/s"|"Hz", "points":
/// [{"name", "scheduling"}], "channels": [{"input","output","magnitude_db": [[per point]...],
/// "phase_deg": [[...]], "variance_db"?: ...}]}. Magnitudes in dB, phases in degrees, unwrapped.
nlohmann::json bode_payload(const FrequencyResponseSet& frf, const std::string& unit = "rad/s");

/// Singular-value payload of a design: per designed channel and operating point, σ_i(T) on the
/// measured grid and its bound 1/|W| (robotic-arm paper Figs. 6-8).
nlohmann::json sigma_payload(const nlohmann::json& design, const FrequencyResponseSet& frf);

/// A run's trace decimated to at most `max_points` samples per signal (min/max preserving).
nlohmann::json trace_payload(const nlohmann::json& run, int max_points);

}  // namespace fdtune::server
