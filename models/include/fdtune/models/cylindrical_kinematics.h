#pragma once
// Kinematics of the 3-DOF cylindrical arm of the robotic-arm paper (Section 2, eq. 1-3 and 42).
//
// Joints q = [q1; q2; q3] (rad): q1 = θ rotates about the vertical axis, q2 (shoulder) and q3
// (elbow, 0 ≤ q3 ≤ π) move the tool in the {r, h} plane. Tool position in cylindrical
// coordinates y = [r; θ; h] (m, rad, m); in tool space [x; y; z] (m).
//
//   p1 = [0; l1],  p2 = p1 + l2 [sin q2; -cos q2],  p3 = p2 + l3 [-sin(q2+q3); cos(q2+q3)] = [r; h]
// (the extracted eq. 2c reads cos(q2 + q2); the geometry and eq. 3a require cos(q2 + q3)).

#include <Eigen/Core>

namespace fdtune::models {

/// Link lengths (m): l1 = shoulder height above the base, l2 upper arm, l3 forearm.
struct CylindricalArmGeometry {
  double l1 = 0.30;
  double l2 = 0.35;
  double l3 = 0.35;
  void validate() const;
};

/// y = [r; θ; h] from joint angles q (eq. 1-2).
Eigen::Vector3d forward_kinematics(const CylindricalArmGeometry& g, const Eigen::Vector3d& q);
/// q from y = [r; θ; h] (eq. 3), the unique solution with 0 ≤ q3 ≤ π. Throws
/// std::invalid_argument naming r and h if the point is out of reach.
Eigen::Vector3d inverse_kinematics(const CylindricalArmGeometry& g, const Eigen::Vector3d& y);

/// [x; y; z] = [r cos θ; r sin θ; h] (eq. 42).
Eigen::Vector3d cylindrical_to_cartesian(const Eigen::Vector3d& y);
/// [r; θ; h] = [sqrt(x² + y²); atan2(y, x); z]; throws at the axis (r = 0, θ undefined).
Eigen::Vector3d cartesian_to_cylindrical(const Eigen::Vector3d& p);

}  // namespace fdtune::models
