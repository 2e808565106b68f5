// Parameter file of the cylindrical arm: parsing, validation and the kinematic-error function.
#include "fdtune/engine/types.h"
#include "fdtune/models/cylindrical_arm.h"

#include <nlohmann/json.hpp>

#include <cmath>
#include <fstream>
#include <set>
#include <sstream>
#include <stdexcept>

namespace fdtune::models {
namespace {

using nlohmann::json;

constexpr const char* kSchema = "fdtune.cylindrical_arm/1";

void check_keys(const json& j, const std::string& path, const std::set<std::string>& allowed) {
  if (!j.is_object()) throw_invalid(path.empty() ? "document" : path, "must be a JSON object");
  for (const auto& [key, value] : j.items()) {
    if (!key.empty() && key[0] == '_') continue;
    if (!allowed.count(key)) throw_invalid(path.empty() ? key : path + "." + key, "unknown key");
  }
}

const json& member(const json& j, const std::string& path, const std::string& key) {
  const auto it = j.find(key);
  if (it == j.end()) throw_invalid(path.empty() ? key : path + "." + key, "is missing");
  return *it;
}

double number(const json& j, const std::string& path, const std::string& key) {
  const json& v = member(j, path, key);
  const std::string field = path.empty() ? key : path + "." + key;
  if (!v.is_number()) throw_invalid(field, "must be a number, got " + v.dump());
  const double x = v.get<double>();
  if (!std::isfinite(x)) throw_invalid(field, "is not finite");
  return x;
}

double number_or(const json& j, const std::string& path, const std::string& key, double fallback) {
  return j.contains(key) ? number(j, path, key) : fallback;
}

void require_positive(double x, const std::string& field) {
  if (!(x > 0.0) || !std::isfinite(x)) throw_invalid(field, "must be finite and > 0, got " + format_number(x));
}
void require_nonnegative(double x, const std::string& field) {
  if (!(x >= 0.0) || !std::isfinite(x)) throw_invalid(field, "must be finite and ≥ 0, got " + format_number(x));
}

ArmLinkParameters parse_link(const json& j, const std::string& path, bool turret) {
  if (turret)
    check_keys(j, path, {"mass_kg", "inertia_axis_kg_m2", "inertia_transverse_kg_m2"});
  else
    check_keys(j, path,
               {"mass_kg", "com_from_joint_m", "inertia_axis_kg_m2", "inertia_along_kg_m2", "inertia_across_kg_m2"});
  ArmLinkParameters link;
  link.mass = number(j, path, "mass_kg");
  link.inertia_axis = number(j, path, "inertia_axis_kg_m2");
  if (turret) {
    link.inertia_along = link.inertia_across = number(j, path, "inertia_transverse_kg_m2");
  } else {
    link.com_distance = number(j, path, "com_from_joint_m");
    link.inertia_along = number(j, path, "inertia_along_kg_m2");
    link.inertia_across = number(j, path, "inertia_across_kg_m2");
  }
  return link;
}

ArmJointParameters parse_joint(const json& j, const std::string& path) {
  check_keys(j, path,
             {"name", "gear_ratio", "rotor_inertia_kg_m2", "rotor_mass_kg", "stiffness_Nm_per_rad",
              "damping_Nms_per_rad", "motor_friction_Nms_per_rad", "torque_limit_Nm", "joint_encoder_counts_per_rev",
              "motor_encoder_counts_per_rev", "kinematic_error"});
  ArmJointParameters joint;
  const json& name = member(j, path, "name");
  if (!name.is_string()) throw_invalid(path + ".name", "must be a string, got " + name.dump());
  joint.name = name.get<std::string>();
  joint.gear_ratio = number(j, path, "gear_ratio");
  joint.rotor_inertia = number(j, path, "rotor_inertia_kg_m2");
  joint.rotor_mass = number(j, path, "rotor_mass_kg");
  joint.stiffness = number(j, path, "stiffness_Nm_per_rad");
  joint.damping = number(j, path, "damping_Nms_per_rad");
  joint.motor_friction = number_or(j, path, "motor_friction_Nms_per_rad", 0.0);
  joint.torque_limit = number(j, path, "torque_limit_Nm");
  joint.joint_encoder_counts = number(j, path, "joint_encoder_counts_per_rev");
  joint.motor_encoder_counts = number(j, path, "motor_encoder_counts_per_rev");
  if (j.contains("kinematic_error")) {
    const json& list = j.at("kinematic_error");
    if (!list.is_array()) throw_invalid(path + ".kinematic_error", "must be an array");
    for (std::size_t k = 0; k < list.size(); ++k) {
      const std::string hp = path + ".kinematic_error[" + std::to_string(k) + "]";
      check_keys(list[k], hp, {"order_per_motor_rev", "amplitude_motor_rad", "phase_rad"});
      KinematicErrorHarmonic h;
      h.order = number(list[k], hp, "order_per_motor_rev");
      h.amplitude = number(list[k], hp, "amplitude_motor_rad");
      h.phase = number_or(list[k], hp, "phase_rad", 0.0);
      joint.kinematic_error.push_back(h);
    }
  }
  return joint;
}

}  // namespace

void CylindricalArmParameters::validate() const {
  require_positive(l1, "geometry.l1_m");
  require_positive(l2, "geometry.l2_m");
  require_positive(l3, "geometry.l3_m");
  require_nonnegative(gravity, "gravity_m_per_s2");
  require_nonnegative(tool_mass, "bodies.tool_mass_kg");
  const char* link_names[3] = {"turret", "upper_arm", "forearm"};
  for (std::size_t i = 0; i < 3; ++i) {
    const std::string p = std::string("bodies.") + link_names[i];
    const ArmLinkParameters& b = links[i];
    require_positive(b.mass, p + ".mass_kg");
    require_positive(b.inertia_axis, p + ".inertia_axis_kg_m2");
    require_positive(b.inertia_along, p + (i == 0 ? ".inertia_transverse_kg_m2" : ".inertia_along_kg_m2"));
    require_positive(b.inertia_across, p + (i == 0 ? ".inertia_transverse_kg_m2" : ".inertia_across_kg_m2"));
    if (!std::isfinite(b.com_distance)) throw_invalid(p + ".com_from_joint_m", "is not finite");
    // Principal moments of a physical body satisfy the triangle inequality.
    const double a = b.inertia_axis, l = b.inertia_along, c = b.inertia_across;
    if (a > l + c || l > a + c || c > a + l)
      throw_invalid(p, "principal inertias " + format_number(a) + ", " + format_number(l) + ", " + format_number(c) +
                           " kg·m² violate the triangle inequality (no physical body has them)");
  }
  for (std::size_t i = 0; i < 3; ++i) {
    const std::string p = "joints[" + std::to_string(i) + "]";
    const ArmJointParameters& j = joints[i];
    if (j.name.empty()) throw_invalid(p + ".name", "is empty");
    require_positive(j.gear_ratio, p + ".gear_ratio");
    require_positive(j.rotor_inertia, p + ".rotor_inertia_kg_m2");
    require_positive(j.rotor_mass, p + ".rotor_mass_kg");
    require_positive(j.stiffness, p + ".stiffness_Nm_per_rad");
    require_nonnegative(j.damping, p + ".damping_Nms_per_rad");
    require_nonnegative(j.motor_friction, p + ".motor_friction_Nms_per_rad");
    require_positive(j.torque_limit, p + ".torque_limit_Nm");
    require_positive(j.joint_encoder_counts, p + ".joint_encoder_counts_per_rev");
    require_positive(j.motor_encoder_counts, p + ".motor_encoder_counts_per_rev");
    double slope_bound = 0.0;
    for (std::size_t k = 0; k < j.kinematic_error.size(); ++k) {
      const std::string hp = p + ".kinematic_error[" + std::to_string(k) + "]";
      const KinematicErrorHarmonic& h = j.kinematic_error[k];
      require_positive(h.order, hp + ".order_per_motor_rev");
      require_nonnegative(h.amplitude, hp + ".amplitude_motor_rad");
      if (!std::isfinite(h.phase)) throw_invalid(hp + ".phase_rad", "is not finite");
      slope_bound += h.amplitude * h.order;
    }
    // v ↦ v + ε(v) must be strictly increasing so that the gear output is a function of v.
    if (slope_bound >= 1.0)
      throw_invalid(p + ".kinematic_error", "Σ amplitude·order = " + format_number(slope_bound) +
                                                " must be < 1 (the gear output would not be monotonic in v)");
  }
}

CylindricalArmParameters parse_cylindrical_arm(const std::string& json_text) {
  json doc;
  try {
    doc = json::parse(json_text);
  } catch (const json::parse_error& e) {
    throw_invalid("document", std::string("is not valid JSON: ") + e.what());
  }
  check_keys(doc, "", {"schema", "geometry", "gravity_m_per_s2", "bodies", "joints"});
  const json& schema = member(doc, "", "schema");
  if (!schema.is_string() || schema.get<std::string>() != kSchema)
    throw_invalid("schema", std::string("must be \"") + kSchema + "\", got " + schema.dump());
  CylindricalArmParameters p;
  const json& geometry = member(doc, "", "geometry");
  check_keys(geometry, "geometry", {"l1_m", "l2_m", "l3_m"});
  p.l1 = number(geometry, "geometry", "l1_m");
  p.l2 = number(geometry, "geometry", "l2_m");
  p.l3 = number(geometry, "geometry", "l3_m");
  p.gravity = number(doc, "", "gravity_m_per_s2");
  const json& bodies = member(doc, "", "bodies");
  check_keys(bodies, "bodies", {"turret", "upper_arm", "forearm", "tool_mass_kg"});
  p.links[0] = parse_link(member(bodies, "bodies", "turret"), "bodies.turret", true);
  p.links[1] = parse_link(member(bodies, "bodies", "upper_arm"), "bodies.upper_arm", false);
  p.links[2] = parse_link(member(bodies, "bodies", "forearm"), "bodies.forearm", false);
  p.tool_mass = number_or(bodies, "bodies", "tool_mass_kg", 0.0);
  const json& joints = member(doc, "", "joints");
  if (!joints.is_array() || joints.size() != 3)
    throw_invalid("joints", "must be an array of 3 joints (base, shoulder, elbow), got " + joints.dump().substr(0, 40));
  for (std::size_t i = 0; i < 3; ++i) p.joints[i] = parse_joint(joints[i], "joints[" + std::to_string(i) + "]");
  p.validate();
  return p;
}

CylindricalArmParameters load_cylindrical_arm(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw_invalid(path, "cannot open the model file");
  std::ostringstream text;
  text << in.rdbuf();
  try {
    return parse_cylindrical_arm(text.str());
  } catch (const std::invalid_argument& e) {
    throw std::invalid_argument(path + ": " + e.what());
  }
}

double kinematic_error(const ArmJointParameters& joint, double motor_angle) {
  double e = 0.0;
  for (const KinematicErrorHarmonic& h : joint.kinematic_error) e += h.amplitude * std::sin(h.order * motor_angle + h.phase);
  return e;
}

double kinematic_error_slope(const ArmJointParameters& joint, double motor_angle) {
  double d = 0.0;
  for (const KinematicErrorHarmonic& h : joint.kinematic_error)
    d += h.amplitude * h.order * std::cos(h.order * motor_angle + h.phase);
  return d;
}

}  // namespace fdtune::models
