#pragma once
// Readers and writers for FRF sets and state-space models: native JSON, CSV and MATLAB .mat;
// the JSON of a loop analysis. These are the engine's only I/O. All writers write atomically
// (temp file, fsync, rename).

#include "fdtune/engine/frequency_response.h"
#include "fdtune/engine/lti.h"

#include <nlohmann/json_fwd.hpp>
#include <string>
#include <vector>

namespace fdtune {

/// fdtune.frf/1 JSON (see docs/FORMATS.md). Parsing validates the set; errors name the JSON path.
nlohmann::json to_json(const FrequencyResponseSet& set);
FrequencyResponseSet frf_set_from_json(const nlohmann::json& j);
/// fdtune.ss/1 JSON.
nlohmann::json to_json(const StateSpace& sys);
StateSpace state_space_from_json(const nlohmann::json& j);
/// A matrix as a JSON array of rows (the layout of the `fdtune.ss/1` matrices).
nlohmann::json matrix_to_json(const MatrixXd& m);

struct LoopReport;
/// `fdtune.analysis/1` JSON (docs/CLI.md) of `loops`, the reports of analyze_loop at the operating
/// points of `plant` in order: schema, sample_time, loop ("siso" / "loop-at-a-time") and per point
/// its name, scheduling values, Nyquist verdict, margins per channel and sensitivity peaks. The
/// open-loop counts (`open_loop_unstable_poles`, `integrators`) are top-level when every point has
/// the same (always for one controller), else in each point. Throws std::invalid_argument
/// ("loops") unless there is one report per point.
nlohmann::json analysis_to_json(const FrequencyResponseSet& plant, const std::vector<LoopReport>& loops);
/// A possibly non-finite number as the analysis JSON writes it: +inf "inf", −inf "-inf", NaN null.
nlohmann::json number_or_marker(double v);

/// CSV layout documented in docs/FORMATS.md.
std::string to_csv(const FrequencyResponseSet& set);
FrequencyResponseSet frf_set_from_csv(const std::string& text);

/// .mat container: V5 = MAT5 with zlib-compressed variables (what MATLAB's `save -v7` writes),
/// V73 = HDF5-based v7.3, V5Uncompressed = MAT5 without compression (`save -v6`).
enum class MatVersion { V5, V73, V5Uncompressed };
/// MATLAB .mat with MATLAB's frdata layout (ny×nu×nf complex `response`, `frequencies` vector);
/// variables and shapes in docs/FORMATS.md. Reading accepts any of the three containers.
void write_mat(const FrequencyResponseSet& set, const std::string& path, MatVersion version = MatVersion::V5);
FrequencyResponseSet read_mat(const std::string& path);

/// File helpers: format chosen from the extension (.json, .csv, .mat; .mat73 is not an extension —
/// use write_frf_file with an explicit version for v7.3).
FrequencyResponseSet read_frf_file(const std::string& path);
void write_frf_file(const FrequencyResponseSet& set, const std::string& path, MatVersion mat_version = MatVersion::V5);
StateSpace read_state_space_file(const std::string& path);
void write_state_space_file(const StateSpace& sys, const std::string& path);

/// Parses JSON text with a nesting-depth cap; throws std::invalid_argument with the parse position.
nlohmann::json parse_json(const std::string& text, const std::string& source = "input", int max_depth = 64);
/// Serialises after checking every number is finite (nlohmann writes NaN/Inf as null silently);
/// throws std::invalid_argument naming the JSON path of the first non-finite number.
std::string dump_json_checked(const nlohmann::json& j, int indent = -1);
/// Writes `contents` to `path` atomically: temp file in the same directory, fsync, rename.
void write_file_atomic(const std::string& path, const std::string& contents);
std::string read_file(const std::string& path);

}  // namespace fdtune
