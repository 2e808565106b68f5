// Native JSON codecs: fdtune.frf/1 (FRF sets) and fdtune.ss/1 (state space). See docs/FORMATS.md.
#include "fdtune/engine/codecs.h"

#include <nlohmann/json.hpp>

#include <cmath>
#include <stdexcept>

namespace fdtune {
namespace {

using nlohmann::json;

std::string at(const std::string& path, const std::string& key) { return path.empty() ? key : path + "." + key; }
std::string at(const std::string& path, std::size_t i) { return path + "[" + std::to_string(i) + "]"; }
std::string where(const std::string& path) { return path.empty() ? "(root)" : path; }

const char* type_name(const json& j) {
  if (j.is_number()) return "number";
  return j.type_name();
}

const json& require(const json& obj, const std::string& key, const std::string& path) {
  if (!obj.is_object()) throw_invalid(where(path), std::string("expected an object, got ") + type_name(obj));
  const auto it = obj.find(key);
  if (it == obj.end()) throw_invalid(at(path, key), "missing");
  return *it;
}

double number(const json& j, const std::string& path) {
  if (!j.is_number()) throw_invalid(where(path), std::string("expected a number, got ") + type_name(j));
  return j.get<double>();
}

std::string string(const json& j, const std::string& path) {
  if (!j.is_string()) throw_invalid(where(path), std::string("expected a string, got ") + type_name(j));
  return j.get<std::string>();
}

const json& array(const json& j, const std::string& path) {
  if (!j.is_array()) throw_invalid(where(path), std::string("expected an array, got ") + type_name(j));
  return j;
}

/// Array of exactly `n` entries; `what` says what the entries are ("frequencies", "outputs", ...).
const json& array_of(const json& j, std::size_t n, const char* what, const std::string& path) {
  array(j, path);
  if (j.size() != n)
    throw_invalid(where(path), "expected " + std::to_string(n) + " entries (" + what + "), got " +
                                   std::to_string(j.size()));
  return j;
}

std::vector<std::string> string_list(const json& j, const std::string& path) {
  array(j, path);
  std::vector<std::string> out;
  out.reserve(j.size());
  for (std::size_t i = 0; i < j.size(); ++i) out.push_back(string(j[i], at(path, i)));
  return out;
}

/// Reads an [nf][ny][nu] array of numbers.
std::vector<MatrixXd> read_cube(const json& j, std::size_t nf, std::size_t ny, std::size_t nu, const std::string& path) {
  array_of(j, nf, "frequencies", path);
  std::vector<MatrixXd> out(nf, MatrixXd(static_cast<Eigen::Index>(ny), static_cast<Eigen::Index>(nu)));
  for (std::size_t k = 0; k < nf; ++k) {
    const std::string pk = at(path, k);
    array_of(j[k], ny, "outputs", pk);
    for (std::size_t i = 0; i < ny; ++i) {
      const std::string pi = at(pk, i);
      array_of(j[k][i], nu, "inputs", pi);
      for (std::size_t c = 0; c < nu; ++c)
        out[k](static_cast<Eigen::Index>(i), static_cast<Eigen::Index>(c)) = number(j[k][i][c], at(pi, c));
    }
  }
  return out;
}

template <typename Get>
json write_cube(std::size_t nf, Eigen::Index ny, Eigen::Index nu, Get get) {
  json cube = json::array();
  for (std::size_t k = 0; k < nf; ++k) {
    json rows = json::array();
    for (Eigen::Index i = 0; i < ny; ++i) {
      json row = json::array();
      for (Eigen::Index c = 0; c < nu; ++c) row.push_back(get(k, i, c));
      rows.push_back(std::move(row));
    }
    cube.push_back(std::move(rows));
  }
  return cube;
}

json write_matrix(const MatrixXd& m) {
  json rows = json::array();
  for (Eigen::Index i = 0; i < m.rows(); ++i) {
    json row = json::array();
    for (Eigen::Index c = 0; c < m.cols(); ++c) row.push_back(m(i, c));
    rows.push_back(std::move(row));
  }
  return rows;
}

/// Reads a rows×cols matrix written as an array of rows.
MatrixXd read_matrix(const json& j, Eigen::Index rows, Eigen::Index cols, const char* row_what, const char* col_what,
                     const std::string& path) {
  array_of(j, static_cast<std::size_t>(rows), row_what, path);
  MatrixXd m(rows, cols);
  for (Eigen::Index i = 0; i < rows; ++i) {
    const std::string pi = at(path, static_cast<std::size_t>(i));
    const json& row = j[static_cast<std::size_t>(i)];
    array_of(row, static_cast<std::size_t>(cols), col_what, pi);
    for (Eigen::Index c = 0; c < cols; ++c)
      m(i, c) = number(row[static_cast<std::size_t>(c)], at(pi, static_cast<std::size_t>(c)));
  }
  return m;
}

Eigen::Index dimension(const json& j, const std::string& path) {
  const double v = number(j, path);
  if (!(v >= 0.0) || v != std::floor(v) || v > 1e6)
    throw_invalid(path, "expected a non-negative integer, got " + format_number(v));
  return static_cast<Eigen::Index>(v);
}

/// Size of a JSON array (for inferring dimensions), 0 if it is not an array (the read reports it).
Eigen::Index length(const json& j) { return j.is_array() ? static_cast<Eigen::Index>(j.size()) : 0; }

void check_finite_json(const json& j, const std::string& path) {
  switch (j.type()) {
    case json::value_t::number_float:
      if (!std::isfinite(j.get<double>()))
        throw_invalid(where(path), "number is not finite (" + format_number(j.get<double>()) + "); JSON cannot hold it");
      break;
    case json::value_t::array:
      for (std::size_t i = 0; i < j.size(); ++i) check_finite_json(j[i], at(path, i));
      break;
    case json::value_t::object:
      for (const auto& [key, value] : j.items()) check_finite_json(value, at(path, key));
      break;
    default:
      break;
  }
}

}  // namespace

json to_json(const FrequencyResponseSet& set) {
  set.validate();
  json j;
  j["schema"] = FrequencyResponseSet::kSchema;
  j["sample_time"] = set.sample_time;
  j["frequency_unit"] = to_string(set.frequency_unit);
  j["frequencies"] = set.frequencies;
  j["inputs"] = set.inputs;
  j["outputs"] = set.outputs;
  json points = json::array();
  for (const auto& op : set.operating_points) {
    json p;
    p["name"] = op.point.name;
    p["scheduling"] = json::object();
    for (const auto& [key, value] : op.point.scheduling) p["scheduling"][key] = value;
    const Eigen::Index ny = set.ny(), nu = set.nu();
    const std::size_t n = op.response.size();
    p["response"]["re"] = write_cube(n, ny, nu, [&](std::size_t k, Eigen::Index i, Eigen::Index c) {
      return op.response[k](i, c).real();
    });
    p["response"]["im"] = write_cube(n, ny, nu, [&](std::size_t k, Eigen::Index i, Eigen::Index c) {
      return op.response[k](i, c).imag();
    });
    if (!op.variance.empty())
      p["variance"] = write_cube(n, ny, nu, [&](std::size_t k, Eigen::Index i, Eigen::Index c) { return op.variance[k](i, c); });
    points.push_back(std::move(p));
  }
  j["operating_points"] = std::move(points);
  return j;
}

FrequencyResponseSet frf_set_from_json(const json& j) {
  if (!j.is_object()) throw_invalid("(root)", std::string("expected an object, got ") + type_name(j));
  const std::string schema = string(require(j, "schema", ""), "schema");
  if (schema != FrequencyResponseSet::kSchema)
    throw_invalid("schema", "expected \"" + std::string(FrequencyResponseSet::kSchema) + "\", got \"" + schema + "\"");

  FrequencyResponseSet set;
  set.sample_time = number(require(j, "sample_time", ""), "sample_time");
  set.frequency_unit = parse_frequency_unit(string(require(j, "frequency_unit", ""), "frequency_unit"));
  const json& freqs = array(require(j, "frequencies", ""), "frequencies");
  for (std::size_t k = 0; k < freqs.size(); ++k) set.frequencies.push_back(number(freqs[k], at("frequencies", k)));
  set.inputs = string_list(require(j, "inputs", ""), "inputs");
  set.outputs = string_list(require(j, "outputs", ""), "outputs");
  const std::size_t nf = set.frequencies.size(), ny = set.outputs.size(), nu = set.inputs.size();

  const json& points = array(require(j, "operating_points", ""), "operating_points");
  for (std::size_t p = 0; p < points.size(); ++p) {
    const std::string base = at("operating_points", p);
    const json& jp = points[p];
    OperatingPointResponse op;
    op.point.name = string(require(jp, "name", base), at(base, "name"));
    if (const auto it = jp.find("scheduling"); it != jp.end()) {
      const std::string ps = at(base, "scheduling");
      if (!it->is_object()) throw_invalid(ps, std::string("expected an object, got ") + type_name(*it));
      for (const auto& [key, value] : it->items()) op.point.scheduling[key] = number(value, at(ps, key));
    }
    const std::string pr = at(base, "response");
    const json& response = require(jp, "response", base);
    const std::vector<MatrixXd> re = read_cube(require(response, "re", pr), nf, ny, nu, at(pr, "re"));
    const std::vector<MatrixXd> im = read_cube(require(response, "im", pr), nf, ny, nu, at(pr, "im"));
    op.response.resize(nf);
    for (std::size_t k = 0; k < nf; ++k) {
      op.response[k].resize(static_cast<Eigen::Index>(ny), static_cast<Eigen::Index>(nu));
      op.response[k].real() = re[k];
      op.response[k].imag() = im[k];
    }
    if (const auto it = jp.find("variance"); it != jp.end() && !it->is_null())
      op.variance = read_cube(*it, nf, ny, nu, at(base, "variance"));
    set.operating_points.push_back(std::move(op));
  }
  set.validate();
  return set;
}

json matrix_to_json(const MatrixXd& m) { return write_matrix(m); }

json to_json(const StateSpace& sys) {
  sys.validate();
  json j;
  j["schema"] = StateSpace::kSchema;
  j["sample_time"] = sys.sample_time;
  j["states"] = sys.states();
  j["inputs"] = sys.inputs();
  j["outputs"] = sys.outputs();
  j["A"] = write_matrix(sys.A);
  j["B"] = write_matrix(sys.B);
  j["C"] = write_matrix(sys.C);
  j["D"] = write_matrix(sys.D);
  return j;
}

StateSpace state_space_from_json(const json& j) {
  if (!j.is_object()) throw_invalid("(root)", std::string("expected an object, got ") + type_name(j));
  const std::string schema = string(require(j, "schema", ""), "schema");
  if (schema != StateSpace::kSchema)
    throw_invalid("schema", "expected \"" + std::string(StateSpace::kSchema) + "\", got \"" + schema + "\"");
  const double ts = number(require(j, "sample_time", ""), "sample_time");
  const json& ja = require(j, "A", "");
  const json& jb = require(j, "B", "");
  const json& jc = require(j, "C", "");
  const json& jd = require(j, "D", "");
  // Dimensions: explicit "states"/"inputs"/"outputs" when present (needed for empty shapes),
  // otherwise inferred from A (nx) and D (ny×nu), or B/C when D has no rows.
  const Eigen::Index nx = j.contains("states") ? dimension(j["states"], "states") : length(ja);
  const Eigen::Index ny = j.contains("outputs") ? dimension(j["outputs"], "outputs") : length(jd);
  Eigen::Index nu = 0;
  if (j.contains("inputs"))
    nu = dimension(j["inputs"], "inputs");
  else if (length(jd) > 0)
    nu = length(jd[0]);
  else if (length(jb) > 0)
    nu = length(jb[0]);
  MatrixXd a = read_matrix(ja, nx, nx, "states", "states", "A");
  MatrixXd b = read_matrix(jb, nx, nu, "states", "inputs", "B");
  MatrixXd c = read_matrix(jc, ny, nx, "outputs", "states", "C");
  MatrixXd d = read_matrix(jd, ny, nu, "outputs", "inputs", "D");
  return StateSpace(std::move(a), std::move(b), std::move(c), std::move(d), ts);
}

json parse_json(const std::string& text, const std::string& source, int max_depth) {
  const json::parser_callback_t limit = [&](int depth, json::parse_event_t event, json&) {
    // `depth` counts the containers enclosing the one being opened.
    if ((event == json::parse_event_t::object_start || event == json::parse_event_t::array_start) &&
        depth >= max_depth)
      throw_invalid(source, "JSON nesting deeper than " + std::to_string(max_depth) + " levels");
    return true;
  };
  try {
    return json::parse(text, limit);
  } catch (const json::parse_error& e) {
    std::string what = e.what();
    // Drop nlohmann's "[json.exception.parse_error.101] " prefix; keep its line/column text.
    if (const auto pos = what.find("] "); pos != std::string::npos) what = what.substr(pos + 2);
    throw_invalid(source, "invalid JSON at byte " + std::to_string(e.byte) + ": " + what);
  } catch (const json::exception& e) {  // e.g. out_of_range 406: a number too large for a double
    std::string what = e.what();
    if (const auto pos = what.find("] "); pos != std::string::npos) what = what.substr(pos + 2);
    throw_invalid(source, "invalid JSON: " + what);
  }
}

std::string dump_json_checked(const json& j, int indent) {
  check_finite_json(j, "");
  try {
    return j.dump(indent);
  } catch (const json::type_error& e) {
    throw_invalid("json", std::string("cannot serialise: ") + e.what());
  }
}

}  // namespace fdtune
