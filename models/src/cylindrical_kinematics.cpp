#include "fdtune/models/cylindrical_kinematics.h"

#include "fdtune/engine/types.h"

#include <algorithm>
#include <cmath>
#include <numbers>

namespace fdtune::models {

void CylindricalArmGeometry::validate() const {
  for (const auto& [name, v] : {std::pair{"l1", l1}, std::pair{"l2", l2}, std::pair{"l3", l3}})
    if (!std::isfinite(v) || v <= 0.0) throw_invalid(std::string("geometry.") + name, "must be positive, got " + format_number(v));
}

Eigen::Vector3d forward_kinematics(const CylindricalArmGeometry& g, const Eigen::Vector3d& q) {
  const double r = g.l2 * std::sin(q[1]) - g.l3 * std::sin(q[1] + q[2]);
  const double h = g.l1 - g.l2 * std::cos(q[1]) + g.l3 * std::cos(q[1] + q[2]);
  return {r, q[0], h};
}

Eigen::Vector3d inverse_kinematics(const CylindricalArmGeometry& g, const Eigen::Vector3d& y) {
  const double a = y[0], b = y[2] - g.l1;  // p31 = p3 - p1
  const double d2 = a * a + b * b;
  const double d = std::sqrt(d2);
  const double reach_max = g.l2 + g.l3, reach_min = std::abs(g.l2 - g.l3);
  if (!std::isfinite(d) || d > reach_max * (1.0 + 1e-12) || d < reach_min * (1.0 - 1e-12) || d == 0.0)
    throw_invalid("position", "r = " + format_number(y[0]) + " m, h = " + format_number(y[2]) +
                                  " m is out of reach: distance from the shoulder " + format_number(d) +
                                  " m must lie in [" + format_number(reach_min) + ", " + format_number(reach_max) + "]");
  const double c3 = std::clamp((g.l3 * g.l3 + g.l2 * g.l2 - d2) / (2.0 * g.l2 * g.l3), -1.0, 1.0);
  const double c2 = std::clamp((g.l2 * g.l2 + d2 - g.l3 * g.l3) / (2.0 * g.l2 * d), -1.0, 1.0);
  const double q3 = std::acos(c3);
  const double q2 = std::acos(c2) + std::atan2(b, a) + std::numbers::pi / 2.0;
  return {y[1], q2, q3};
}

Eigen::Vector3d cylindrical_to_cartesian(const Eigen::Vector3d& y) {
  return {y[0] * std::cos(y[1]), y[0] * std::sin(y[1]), y[2]};
}

Eigen::Vector3d cartesian_to_cylindrical(const Eigen::Vector3d& p) {
  const double r = std::hypot(p[0], p[1]);
  if (!(r > 0.0)) throw_invalid("position", "on the arm's axis (x = y = 0): θ is undefined");
  return {r, std::atan2(p[1], p[0]), p[2]};
}

}  // namespace fdtune::models
