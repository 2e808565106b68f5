// Plot payloads: Bode (JSON and float32), singular values of a design's channels, decimated traces.
#include "fdtune/server/workflows.h"

#include "fdtune/engine/codecs.h"
#include "fdtune/engine/lti.h"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <limits>
#include <numbers>
#include <stdexcept>

namespace fdtune::server {
namespace {

using nlohmann::json;

constexpr double kFloorDb = -400.0;  ///< dB of a zero magnitude or variance

double db20(double magnitude) { return magnitude > 0 ? std::max(kFloorDb, 20.0 * std::log10(magnitude)) : kFloorDb; }
double db10(double power) { return power > 0 ? std::max(kFloorDb, 10.0 * std::log10(power)) : kFloorDb; }
double hundredths(double v) { return std::round(v * 100.0) / 100.0; }
double significant6(double v) {
  if (v == 0 || !std::isfinite(v)) return v;
  const double scale = std::pow(10.0, 5 - std::floor(std::log10(std::abs(v))));
  return std::round(v * scale) / scale;
}

double frequency_scale(const std::string& unit) {
  if (unit == "rad/s") return 1.0;
  if (unit == "Hz") return 1.0 / (2.0 * std::numbers::pi);
  throw std::invalid_argument("/unit: expected \"rad/s\" or \"Hz\", got \"" + unit + "\"");
}

json points_json(const FrequencyResponseSet& frf) {
  json points = json::array();
  for (const auto& op : frf.operating_points) {
    json s = json::object();
    for (const auto& [key, value] : op.point.scheduling) s[key] = value;
    points.push_back({{"name", op.point.name}, {"scheduling", s}});
  }
  return points;
}

/// Magnitude (dB), unwrapped phase (deg) and variance (dB) of entry (o, i) at one point, on the grid.
struct EntryCurves {
  std::vector<double> magnitude_db, phase_deg, variance_db;
};

EntryCurves entry_curves(const OperatingPointResponse& op, Eigen::Index o, Eigen::Index i) {
  const std::size_t nf = op.response.size();
  EntryCurves c;
  c.magnitude_db.resize(nf);
  c.phase_deg.resize(nf);
  double previous = 0, offset = 0;
  for (std::size_t k = 0; k < nf; ++k) {
    const std::complex<double> g = op.response[k](o, i);
    c.magnitude_db[k] = db20(std::abs(g));
    const double raw = std::arg(g) * (180.0 / std::numbers::pi);
    if (k > 0) {
      const double jump = raw + offset - previous;
      offset -= 360.0 * std::round(jump / 360.0);
    }
    previous = raw + offset;
    c.phase_deg[k] = previous;
  }
  if (!op.variance.empty()) {
    c.variance_db.resize(nf);
    for (std::size_t k = 0; k < nf; ++k) c.variance_db[k] = db10(op.variance[k](o, i));
  }
  return c;
}

json rounded(const std::vector<double>& v, double (*round)(double)) {
  std::vector<double> r(v.size());
  std::transform(v.begin(), v.end(), r.begin(), round);
  return json(std::move(r));
}

bool has_variance(const FrequencyResponseSet& frf) {
  if (frf.operating_points.empty()) return false;
  for (const auto& op : frf.operating_points)
    if (op.variance.empty()) return false;
  return true;
}

std::vector<double> frequencies_in(const FrequencyResponseSet& frf, const std::string& unit) {
  const double scale = frequency_scale(unit);
  const VectorXd w = frf.frequencies_rad_s();
  std::vector<double> f(static_cast<std::size_t>(w.size()));
  for (Eigen::Index k = 0; k < w.size(); ++k) f[static_cast<std::size_t>(k)] = w(k) * scale;
  return f;
}

void append_float32(std::string& out, const std::vector<double>& values) {
  const std::size_t at = out.size();
  out.resize(at + 4 * values.size());
  char* p = out.data() + at;
  for (double v : values) {
    const float f = static_cast<float>(v);
    std::uint32_t bits;
    std::memcpy(&bits, &f, 4);
    for (int b = 0; b < 4; ++b) *p++ = static_cast<char>((bits >> (8 * b)) & 0xffu);  // little-endian
  }
}

}  // namespace

json bode_payload(const FrequencyResponseSet& frf, const std::string& unit) {
  const std::vector<double> f = frequencies_in(frf, unit);
  const bool variance = has_variance(frf);
  json channels = json::array();
  for (Eigen::Index o = 0; o < frf.ny(); ++o)
    for (Eigen::Index i = 0; i < frf.nu(); ++i) {
      json mag = json::array(), phase = json::array(), var = json::array();
      for (const auto& op : frf.operating_points) {
        const EntryCurves c = entry_curves(op, o, i);
        mag.push_back(rounded(c.magnitude_db, hundredths));
        phase.push_back(rounded(c.phase_deg, hundredths));
        if (variance) var.push_back(rounded(c.variance_db, hundredths));
      }
      json ch = {{"input", frf.inputs[static_cast<std::size_t>(i)]},
                 {"output", frf.outputs[static_cast<std::size_t>(o)]},
                 {"magnitude_db", std::move(mag)},
                 {"phase_deg", std::move(phase)}};
      if (variance) ch["variance_db"] = std::move(var);
      channels.push_back(std::move(ch));
    }
  return {{"kind", "bode"}, {"unit", unit}, {"frequency", rounded(f, significant6)}, {"points", points_json(frf)},
          {"has_variance", variance}, {"channels", std::move(channels)}};
}

BinaryPayload bode_payload_binary(const FrequencyResponseSet& frf, const std::string& unit) {
  const std::vector<double> f = frequencies_in(frf, unit);
  const bool variance = has_variance(frf);
  BinaryPayload out;
  const std::size_t arrays = variance ? 3 : 2;
  out.data.reserve(4 * f.size() * (1 + arrays * frf.operating_points.size() * static_cast<std::size_t>(frf.ny() * frf.nu())));
  append_float32(out.data, f);
  json channels = json::array();
  for (Eigen::Index o = 0; o < frf.ny(); ++o)
    for (Eigen::Index i = 0; i < frf.nu(); ++i) {
      channels.push_back({{"input", frf.inputs[static_cast<std::size_t>(i)]}, {"output", frf.outputs[static_cast<std::size_t>(o)]}});
      for (const auto& op : frf.operating_points) {
        const EntryCurves c = entry_curves(op, o, i);
        append_float32(out.data, c.magnitude_db);
        append_float32(out.data, c.phase_deg);
        if (variance) append_float32(out.data, c.variance_db);
      }
    }
  json layout = json::array({"magnitude_db", "phase_deg"});
  if (variance) layout.push_back("variance_db");
  out.header = {{"kind", "bode"},
                {"format", "float32-le"},
                {"unit", unit},
                {"frequency_count", f.size()},
                {"points", points_json(frf)},
                {"channels", std::move(channels)},
                {"has_variance", variance},
                {"per_point_arrays", std::move(layout)},
                {"byte_length", out.data.size()}};
  return out;
}

json sigma_payload(const json& design, const FrequencyResponseSet& frf) {
  if (!design.is_object() || !design.contains("operating_points") || !design.at("operating_points").is_array())
    throw std::invalid_argument("/operating_points: the design holds no per-point analysis");
  const json& ops = design.at("operating_points");
  if (ops.size() != frf.operating_points.size())
    throw std::invalid_argument("/operating_points: the design has " + std::to_string(ops.size()) + " points, the FRF set " +
                                std::to_string(frf.operating_points.size()));
  const json& grid = design.value("check_frequencies_rad_s", json::array());
  if (static_cast<Eigen::Index>(grid.size()) != frf.nf())
    throw std::invalid_argument("/check_frequencies_rad_s: the design was analysed on " + std::to_string(grid.size()) +
                                " frequencies, the FRF set has " + std::to_string(frf.nf()));
  json points = json::array();
  json channels = json::array();
  for (std::size_t p = 0; p < ops.size(); ++p) {
    const json& op = ops[p];
    const std::string at = "/operating_points/" + std::to_string(p);
    if (op.value("name", std::string()) != frf.operating_points[p].point.name)
      throw std::invalid_argument(at + "/name: \"" + op.value("name", std::string()) + "\" is not the FRF set's point \"" +
                                  frf.operating_points[p].point.name + "\"");
    points.push_back({{"name", op.at("name")}, {"scheduling_value", op.value("scheduling_value", 0.0)}, {"sigma", op.value("sigma", 0.0)}});
    const json& check = op.value("check_grid", json::array());
    if (p == 0) {
      for (const json& c : check) {
        std::vector<double> bound_db;
        for (const json& b : c.at("bound")) bound_db.push_back(hundredths(b.is_number() ? db20(b.get<double>()) : -kFloorDb));
        channels.push_back({{"channel", c.at("channel")}, {"norm", c.at("norm")}, {"bound_db", bound_db}, {"points", json::array()}});
      }
    }
    if (check.size() != channels.size()) throw std::invalid_argument(at + "/check_grid: expected " + std::to_string(channels.size()) + " channels");
    for (std::size_t c = 0; c < check.size(); ++c) {
      const json& sv = check[c].at("singular_values");  // nf rows of min(rows, cols) values
      const json& bound = check[c].at("bound");
      if (sv.size() != grid.size() || bound.size() != grid.size())
        throw std::invalid_argument(at + "/check_grid/" + std::to_string(c) + ": expected " + std::to_string(grid.size()) + " frequencies");
      const std::size_t m = sv.empty() ? 0 : sv[0].size();
      std::vector<std::vector<double>> s(m, std::vector<double>(sv.size())), w(m, std::vector<double>(sv.size()));
      for (std::size_t k = 0; k < sv.size(); ++k)
        for (std::size_t i = 0; i < m; ++i) {
          const double value = sv[k][i].get<double>();
          const double b = bound[k].is_number() ? bound[k].get<double>() : std::numeric_limits<double>::infinity();
          s[i][k] = hundredths(db20(value));
          w[i][k] = hundredths(db20(value / b));  // σ_i(W T) = σ_i(T)·|W| = σ_i(T)/bound (W SISO, times I)
        }
      channels[c]["points"].push_back(
          {{"sigma_db", s}, {"weighted_db", w}, {"peak_ratio", check[c].at("peak_ratio")}, {"peak_rad_s", check[c].at("peak_rad_s")}});
    }
  }
  std::vector<double> f;
  for (const json& v : grid) f.push_back(significant6(v.get<double>()));
  return {{"kind", "sigma"}, {"unit", "rad/s"}, {"frequency", f}, {"points", points}, {"channels", channels}};
}

FrequencyResponseSet design_response(const json& record, const FrequencyResponseSet& frf, const std::string& of) {
  if (of != "controller" && of != "loop") throw std::invalid_argument("/query/of: expected controller or loop, got \"" + of + "\"");
  const json& controllers = record.value("controllers", json::array());
  const json& names = record.value("controller_names", json::array());
  const VectorXd w = frf.frequencies_rad_s();
  FrequencyResponseSet out;
  out.sample_time = frf.sample_time;
  out.frequency_unit = frf.frequency_unit;
  out.frequencies = frf.frequencies;
  out.inputs = frf.outputs;  // the controller's inputs are the errors of the plant's outputs
  out.outputs = of == "loop" ? frf.outputs : frf.inputs;
  for (const auto& op : frf.operating_points) {
    std::size_t k = 0;
    while (k < names.size() && names[k] != "K/" + op.point.name) ++k;
    if (k >= names.size() || k >= controllers.size())
      throw std::invalid_argument("/operating_points: the design has no controller K at the FRF set's point \"" + op.point.name + "\"");
    const StateSpace controller = state_space_from_json(controllers[k]);
    if (controller.inputs() != frf.ny() || controller.outputs() != frf.nu())
      throw std::invalid_argument("/controllers/" + std::to_string(k) + ": K is " + std::to_string(controller.outputs()) + "×" +
                                  std::to_string(controller.inputs()) + ", the plant " + std::to_string(frf.ny()) + "×" +
                                  std::to_string(frf.nu()));
    FrequencyResponse kr = frequency_response(controller, w);
    OperatingPointResponse p{op.point, std::move(kr.data), {}};
    if (of == "loop")
      for (std::size_t f = 0; f < p.response.size(); ++f) p.response[f] = op.response[f] * p.response[f];  // L = G K
    out.operating_points.push_back(std::move(p));
  }
  return out;
}

json trace_payload(const json& run, int max_points) {
  if (max_points < 2) throw std::invalid_argument("/max_points: expected at least 2, got " + std::to_string(max_points));
  if (!run.is_object() || !run.contains("time_s") || !run.at("time_s").is_array())
    throw std::invalid_argument("/time_s: the run holds no samples");
  const json& time = run.at("time_s");
  const std::size_t n = time.size();
  struct Signal {
    const char* name;
    const char* unit;
    const char* key;
    int column;  ///< -1: a vector
  };
  static const Signal signals[] = {
      {"r_ref", "m", "reference_rthetah", 0}, {"theta_ref", "rad", "reference_rthetah", 1}, {"h_ref", "m", "reference_rthetah", 2},
      {"r", "m", "y_rthetah", 0},             {"theta", "rad", "y_rthetah", 1},             {"h", "m", "y_rthetah", 2},
      {"u_r", "m", "u_rthetah", 0},           {"u_theta", "rad", "u_rthetah", 1},           {"u_h", "m", "u_rthetah", 2},
      {"deviation", "m", "deviation_m", -1}};
  const std::size_t buckets = static_cast<std::size_t>(max_points / 2);
  std::vector<double> t(n);
  for (std::size_t k = 0; k < n; ++k) t[k] = time[k].get<double>();
  json out = json::array();
  for (const Signal& sig : signals) {
    if (!run.contains(sig.key) || !run.at(sig.key).is_array() || run.at(sig.key).size() != n)
      throw std::invalid_argument(std::string("/") + sig.key + ": expected " + std::to_string(n) + " samples");
    const json& a = run.at(sig.key);
    std::vector<double> v(n);
    for (std::size_t k = 0; k < n; ++k) v[k] = (sig.column < 0 ? a[k] : a[k][static_cast<std::size_t>(sig.column)]).get<double>();
    std::vector<double> ts, vs;
    if (n <= static_cast<std::size_t>(max_points)) {
      ts = t;
      vs = v;
    } else {
      for (std::size_t b = 0; b < buckets; ++b) {
        const std::size_t lo = b * n / buckets, hi = (b + 1) * n / buckets;
        std::size_t imin = lo, imax = lo;
        for (std::size_t k = lo; k < hi; ++k) {
          if (v[k] < v[imin]) imin = k;
          if (v[k] > v[imax]) imax = k;
        }
        const std::size_t first = std::min(imin, imax), second = std::max(imin, imax);
        ts.push_back(t[first]);
        vs.push_back(v[first]);
        if (second != first) {
          ts.push_back(t[second]);
          vs.push_back(v[second]);
        }
      }
    }
    out.push_back({{"name", sig.name}, {"unit", sig.unit}, {"time_s", ts}, {"value", vs}});
  }
  return {{"kind", "trace"}, {"samples", n}, {"max_points", max_points}, {"deviation", run.value("deviation", json::object())},
          {"signals", out}};
}

}  // namespace fdtune::server
