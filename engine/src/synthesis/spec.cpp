// Design spec parsing and validation (docs/DESIGN_SPEC.md).
#include "fdtune/engine/synthesis/spec.h"

#include "fdtune/engine/codecs.h"
#include "fdtune/engine/types.h"
#include "fdtune/engine/weights.h"

#include <cmath>
#include <filesystem>
#include <set>

namespace fdtune::synthesis {
namespace {
using nlohmann::json;

std::string type_name(const json& v) { return v.type_name(); }

void check_keys(const json& obj, const std::string& field, const std::set<std::string>& allowed) {
  for (auto it = obj.begin(); it != obj.end(); ++it)
    if (!allowed.count(it.key()))
      throw_invalid(field.empty() ? it.key() : field + "." + it.key(), "unknown key");
}

const json* member(const json& obj, const std::string& key) {
  auto it = obj.find(key);
  return it == obj.end() ? nullptr : &*it;
}

double get_number(const json& obj, const std::string& key, const std::string& field, double dflt, bool required = false) {
  const json* v = member(obj, key);
  if (!v) {
    if (required) throw_invalid(field, "missing");
    return dflt;
  }
  if (!v->is_number()) throw_invalid(field, "expected a number, got " + type_name(*v));
  const double x = v->get<double>();
  if (!std::isfinite(x)) throw_invalid(field, "must be finite");
  return x;
}

int get_int(const json& obj, const std::string& key, const std::string& field, int dflt, int min_value) {
  const json* v = member(obj, key);
  if (!v) return dflt;
  if (!v->is_number_integer()) throw_invalid(field, "expected an integer, got " + (v->is_number() ? std::string("a fraction") : type_name(*v)));
  const long long x = v->get<long long>();
  if (x < min_value || x > 1000000)
    throw_invalid(field, "must be in [" + std::to_string(min_value) + ", 1000000], got " + std::to_string(x));
  return static_cast<int>(x);
}

bool get_bool(const json& obj, const std::string& key, const std::string& field, bool dflt) {
  const json* v = member(obj, key);
  if (!v) return dflt;
  if (!v->is_boolean()) throw_invalid(field, "expected true or false, got " + type_name(*v));
  return v->get<bool>();
}

std::string get_string(const json& obj, const std::string& key, const std::string& field, const std::string& dflt, bool required = false) {
  const json* v = member(obj, key);
  if (!v) {
    if (required) throw_invalid(field, "missing");
    return dflt;
  }
  if (!v->is_string()) throw_invalid(field, "expected a string, got " + type_name(*v));
  return v->get<std::string>();
}

const json& get_object(const json& obj, const std::string& key, const std::string& field) {
  const json* v = member(obj, key);
  if (!v) throw_invalid(field, "missing");
  if (!v->is_object()) throw_invalid(field, "expected an object, got " + type_name(*v));
  return *v;
}

ParametrizationSpec parse_parametrization(const json& j, const std::string& field, ParametrizationSpec dflt) {
  if (!j.is_object()) throw_invalid(field, "expected an object, got " + type_name(j));
  check_keys(j, field, {"order_per_output", "poles"});
  ParametrizationSpec p = dflt;
  p.order_per_output = get_int(j, "order_per_output", field + ".order_per_output", dflt.order_per_output, 1);
  if (p.order_per_output > 60) throw_invalid(field + ".order_per_output", "must be <= 60, got " + std::to_string(p.order_per_output));
  if (const json* poles = member(j, "poles")) {
    if (!poles->is_array()) throw_invalid(field + ".poles", "expected an array, got " + type_name(*poles));
    if (static_cast<int>(poles->size()) != p.order_per_output)
      throw_invalid(field + ".poles", "expected " + std::to_string(p.order_per_output) + " entries (order_per_output), got " +
                                          std::to_string(poles->size()));
    p.poles.clear();
    for (size_t i = 0; i < poles->size(); ++i) {
      const std::string f = field + ".poles[" + std::to_string(i) + "]";
      if (!(*poles)[i].is_number()) throw_invalid(f, "expected a number, got " + type_name((*poles)[i]));
      const double a = (*poles)[i].get<double>();
      if (!(std::abs(a) < 1.0)) throw_invalid(f, "must be inside the unit circle (|alpha| < 1), got " + format_number(a));
      p.poles.push_back(a);
    }
  }
  return p;
}

std::string canonical_channel(const std::string& c) {
  if (c == "T_yd" || c == "S") return "T_yd";
  if (c == "T_yv" || c == "T") return "T_yv";
  if (c == "T_ud" || c == "KS") return "T_ud";
  if (c == "T_eyd") return "T_eyd";
  if (c == "T_yyd") return "T_yyd";
  return "";
}

std::vector<Objective> parse_objectives(const json& arr, const std::string& field, double ts, bool feedforward) {
  if (!arr.is_array()) throw_invalid(field, "expected an array, got " + type_name(arr));
  if (arr.empty()) throw_invalid(field, "needs at least one objective");
  std::vector<Objective> out;
  bool any_h2 = false;
  for (size_t i = 0; i < arr.size(); ++i) {
    const std::string f = field + "[" + std::to_string(i) + "]";
    const json& o = arr[i];
    if (!o.is_object()) throw_invalid(f, "expected an object, got " + type_name(o));
    check_keys(o, f, {"channel", "norm", "weight"});
    Objective ob;
    const std::string ch = get_string(o, "channel", f + ".channel", "", true);
    ob.channel = canonical_channel(ch);
    const bool fb_channel = ob.channel == "T_yd" || ob.channel == "T_yv" || ob.channel == "T_ud";
    if (ob.channel.empty()) {
      if (ch == "SG" || ch == "T_yd_P" || ch == "KSG")
        throw_invalid(f + ".channel", "\"" + ch + "\" ends in P: not expressible with right factors K = X Y^-1 "
                                          "(the LMI needs G21 = I); use T_yd, T_yv or T_ud");
      throw_invalid(f + ".channel", "unknown channel \"" + ch + "\" (feedback: T_yd/S, T_yv/T, T_ud/KS; feedforward: T_eyd, T_yyd)");
    }
    if (feedforward == fb_channel)
      throw_invalid(f + ".channel", "\"" + ch + "\" is a " + (fb_channel ? "feedback" : "feedforward") + " channel, not allowed here");
    const std::string norm = get_string(o, "norm", f + ".norm", "", true);
    if (norm == "H2") ob.norm = Norm::H2;
    else if (norm == "Hinf") ob.norm = Norm::Hinf;
    else throw_invalid(f + ".norm", "expected \"H2\" or \"Hinf\", got \"" + norm + "\"");
    any_h2 = any_h2 || ob.norm == Norm::H2;
    ob.weight_spec = o.contains("weight") ? o["weight"] : json{{"type", "constant"}, {"gain", 1.0}};
    json w = ob.weight_spec;
    if (!w.is_object()) throw_invalid(f + ".weight", "expected an object, got " + type_name(w));
    if (!w.contains("sample_time")) w["sample_time"] = ts;
    ob.weight = make_weight(w, f + ".weight");
    if (ob.weight.sample_time != ts)
      throw_invalid(f + ".weight.sample_time", "must equal the FRF's " + format_number(ts) + " s, got " + format_number(ob.weight.sample_time));
    out.push_back(std::move(ob));
  }
  if (!any_h2) throw_invalid(field, "needs at least one H2 objective (the H-inf entries are constraints)");
  return out;
}
}  // namespace

std::string to_string(Norm norm) { return norm == Norm::H2 ? "H2" : "Hinf"; }

std::string spec_frf_path(const json& j) {
  if (!j.is_object()) throw_invalid("spec", "expected an object, got " + type_name(j));
  return get_string(j, "frf", "frf", "", true);
}

DesignSpec parse_design_spec(const json& j, double ts, const std::string& base_dir) {
  if (!j.is_object()) throw_invalid("spec", "expected an object, got " + type_name(j));
  if (!(ts > 0)) throw_invalid("frf.sample_time", "the design needs sampled data (> 0), got " + format_number(ts));
  check_keys(j, "", {"schema", "frf", "grid", "scheduling", "controller", "objectives", "constraints", "initial_controller",
                     "iterations", "feedforward", "reduction", "plant_unstable_poles", "solver", "description"});
  const std::string schema = get_string(j, "schema", "schema", "", true);
  if (schema != DesignSpec::kSchema) throw_invalid("schema", std::string("expected \"") + DesignSpec::kSchema + "\", got \"" + schema + "\"");
  DesignSpec s;
  s.frf = spec_frf_path(j);

  if (const json* g = member(j, "grid")) {
    if (!g->is_object()) throw_invalid("grid", "expected an object, got " + type_name(*g));
    check_keys(*g, "grid", {"type", "points", "min_rad_s", "max_rad_s", "peak_points", "hinf_margin", "certify", "certify_rounds",
                            "certify_tolerance"});
    s.grid.hinf_margin = get_number(*g, "hinf_margin", "grid.hinf_margin", 0);
    if (!(s.grid.hinf_margin >= 0 && s.grid.hinf_margin < 1))
      throw_invalid("grid.hinf_margin", "must be in [0, 1), got " + format_number(s.grid.hinf_margin));
    s.grid.certify = get_bool(*g, "certify", "grid.certify", s.grid.certify);
    s.grid.certify_rounds = get_int(*g, "certify_rounds", "grid.certify_rounds", s.grid.certify_rounds, 1);
    if (s.grid.certify_rounds > 100) throw_invalid("grid.certify_rounds", "must be <= 100, got " + std::to_string(s.grid.certify_rounds));
    s.grid.certify_tolerance = get_number(*g, "certify_tolerance", "grid.certify_tolerance", s.grid.certify_tolerance);
    if (!(s.grid.certify_tolerance > 0 && s.grid.certify_tolerance <= 0.1))
      throw_invalid("grid.certify_tolerance", "must be in (0, 0.1], got " + format_number(s.grid.certify_tolerance));
    const std::string type = get_string(*g, "type", "grid.type", "measured");
    if (type == "log") {
      s.grid.log = true;
      s.grid.points = get_int(*g, "points", "grid.points", 0, 2);
      if (s.grid.points == 0) throw_invalid("grid.points", "missing (needed for a log grid)");
      s.grid.min_rad_s = get_number(*g, "min_rad_s", "grid.min_rad_s", 0);
      s.grid.max_rad_s = get_number(*g, "max_rad_s", "grid.max_rad_s", 0);
      if (s.grid.min_rad_s < 0 || s.grid.max_rad_s < 0 || (s.grid.max_rad_s > 0 && s.grid.max_rad_s <= s.grid.min_rad_s))
        throw_invalid("grid", "need 0 <= min_rad_s < max_rad_s, got " + format_number(s.grid.min_rad_s) + ", " + format_number(s.grid.max_rad_s));
      s.grid.peak_points = get_int(*g, "peak_points", "grid.peak_points", 10, 0);
    } else if (type != "measured") {
      throw_invalid("grid.type", "expected \"measured\" or \"log\", got \"" + type + "\"");
    }
  }

  if (const json* sc = member(j, "scheduling")) {
    if (!sc->is_object()) throw_invalid("scheduling", "expected an object, got " + type_name(*sc));
    check_keys(*sc, "scheduling", {"variable", "degree", "min", "max"});
    s.scheduling.degree = get_int(*sc, "degree", "scheduling.degree", 1, 0);
    if (s.scheduling.degree > 4) throw_invalid("scheduling.degree", "must be <= 4, got " + std::to_string(s.scheduling.degree));
    s.scheduling.variable = get_string(*sc, "variable", "scheduling.variable", "");
    if (s.scheduling.degree > 0 && s.scheduling.variable.empty()) throw_invalid("scheduling.variable", "missing (degree > 0)");
    if (sc->contains("min") != sc->contains("max")) throw_invalid("scheduling", "give both min and max, or neither");
    if (sc->contains("min")) {
      s.scheduling.has_range = true;
      s.scheduling.min = get_number(*sc, "min", "scheduling.min", 0);
      s.scheduling.max = get_number(*sc, "max", "scheduling.max", 0);
      if (!(s.scheduling.max > s.scheduling.min))
        throw_invalid("scheduling.max", "must exceed min (" + format_number(s.scheduling.min) + "), got " + format_number(s.scheduling.max));
    }
  } else {
    s.scheduling.degree = 0;
  }

  if (const json* c = member(j, "controller")) s.controller = parse_parametrization(*c, "controller", s.controller);

  const json* obj = member(j, "objectives");
  if (!obj) throw_invalid("objectives", "missing");
  s.objectives = parse_objectives(*obj, "objectives", ts, false);

  if (const json* c = member(j, "constraints")) {
    if (!c->is_object()) throw_invalid("constraints", "expected an object, got " + type_name(*c));
    check_keys(*c, "constraints", {"integral_action", "d2_identity"});
    s.integral_action = get_bool(*c, "integral_action", "constraints.integral_action", true);
    s.d2_identity = get_bool(*c, "d2_identity", "constraints.d2_identity", true);
    if (!s.d2_identity) throw_invalid("constraints.d2_identity", "only true is supported (eq. 29 needs D2 invertible)");
  }

  const json& ic = get_object(j, "initial_controller", "initial_controller");
  check_keys(ic, "initial_controller", {"type", "bandwidth_rad_s", "phase_margin_deg", "file", "state_space"});
  const std::string ictype = get_string(ic, "type", "initial_controller.type", "", true);
  if (ictype == "pid") {
    s.initial.pid = true;
    s.initial.bandwidth_rad_s = get_number(ic, "bandwidth_rad_s", "initial_controller.bandwidth_rad_s", 0, true);
    if (!(s.initial.bandwidth_rad_s > 0) || s.initial.bandwidth_rad_s >= M_PI / ts)
      throw_invalid("initial_controller.bandwidth_rad_s", "must be in (0, pi/Ts = " + format_number(M_PI / ts) + "), got " +
                                                              format_number(s.initial.bandwidth_rad_s));
    s.initial.phase_margin_deg = get_number(ic, "phase_margin_deg", "initial_controller.phase_margin_deg", 60);
    if (!(s.initial.phase_margin_deg > 0 && s.initial.phase_margin_deg < 90))
      throw_invalid("initial_controller.phase_margin_deg", "must be in (0, 90), got " + format_number(s.initial.phase_margin_deg));
  } else if (ictype == "state_space") {
    s.initial.pid = false;
    if (ic.contains("state_space")) {
      try {
        s.initial.state_space = state_space_from_json(ic["state_space"]);
      } catch (const std::invalid_argument& e) {
        throw std::invalid_argument(std::string("initial_controller.state_space.") + e.what());
      }
    } else {
      const std::string file = get_string(ic, "file", "initial_controller.file", "", true);
      const std::filesystem::path p = base_dir.empty() || std::filesystem::path(file).is_absolute()
                                          ? std::filesystem::path(file) : std::filesystem::path(base_dir) / file;
      try {
        s.initial.state_space = read_state_space_file(p.string());
      } catch (const std::invalid_argument& e) {
        throw std::invalid_argument(std::string("initial_controller.file: ") + e.what());
      }
    }
    if (s.initial.state_space.sample_time != ts)
      throw_invalid("initial_controller.sample_time", "must equal the FRF's " + format_number(ts) + " s, got " +
                                                          format_number(s.initial.state_space.sample_time));
  } else {
    throw_invalid("initial_controller.type", "expected \"pid\" or \"state_space\", got \"" + ictype + "\"");
  }

  if (const json* it = member(j, "iterations")) {
    if (!it->is_object()) throw_invalid("iterations", "expected an object, got " + type_name(*it));
    check_keys(*it, "iterations", {"max", "relative_tolerance"});
    s.max_iterations = get_int(*it, "max", "iterations.max", 5, 1);
    s.relative_tolerance = get_number(*it, "relative_tolerance", "iterations.relative_tolerance", 1e-3);
    if (!(s.relative_tolerance >= 0)) throw_invalid("iterations.relative_tolerance", "must be >= 0, got " + format_number(s.relative_tolerance));
  }

  if (const json* ff = member(j, "feedforward")) {
    if (!ff->is_object()) throw_invalid("feedforward", "expected an object, got " + type_name(*ff));
    check_keys(*ff, "feedforward", {"enabled", "controller", "objectives", "preview_horizon", "iterations", "static_gain_identity"});
    s.feedforward.enabled = get_bool(*ff, "enabled", "feedforward.enabled", true);
    if (const json* c = member(*ff, "controller"))
      s.feedforward.parametrization = parse_parametrization(*c, "feedforward.controller", s.feedforward.parametrization);
    s.feedforward.preview_horizon = get_int(*ff, "preview_horizon", "feedforward.preview_horizon", 0, 0);
    if (s.feedforward.preview_horizon > 1000)
      throw_invalid("feedforward.preview_horizon", "must be <= 1000 samples, got " + std::to_string(s.feedforward.preview_horizon));
    s.feedforward.iterations = get_int(*ff, "iterations", "feedforward.iterations", 1, 1);
    s.feedforward.static_gain_identity = get_bool(*ff, "static_gain_identity", "feedforward.static_gain_identity", false);
    if (s.feedforward.enabled) {
      const json* fo = member(*ff, "objectives");
      if (!fo) throw_invalid("feedforward.objectives", "missing");
      s.feedforward.objectives = parse_objectives(*fo, "feedforward.objectives", ts, true);
    }
  }

  if (const json* r = member(j, "reduction")) {
    if (!r->is_object()) throw_invalid("reduction", "expected an object, got " + type_name(*r));
    check_keys(*r, "reduction", {"order"});
    s.reduction_order = get_int(*r, "order", "reduction.order", 0, 1);
  }
  s.plant_unstable_poles = get_int(j, "plant_unstable_poles", "plant_unstable_poles", 0, 0);
  if (const json* so = member(j, "solver")) {
    if (!so->is_object()) throw_invalid("solver", "expected an object, got " + type_name(*so));
    check_keys(*so, "solver", {"max_iterations", "threads", "gap_tolerance", "intermediate_gap_tolerance", "feasibility_tolerance"});
    s.solver_max_iterations = get_int(*so, "max_iterations", "solver.max_iterations", 100, 1);
    s.threads = get_int(*so, "threads", "solver.threads", 1, 1);
    for (auto [key, dst] : {std::pair<const char*, double*>{"gap_tolerance", &s.solver_gap_tolerance},
                            {"intermediate_gap_tolerance", &s.solver_intermediate_gap_tolerance},
                            {"feasibility_tolerance", &s.solver_feasibility_tolerance}}) {
      *dst = get_number(*so, key, std::string("solver.") + key, *dst);
      if (!(*dst > 0 && *dst < 1))
        throw_invalid(std::string("solver.") + key, "must be in (0, 1), got " + std::to_string(*dst));
    }
  }
  return s;
}

}  // namespace fdtune::synthesis
