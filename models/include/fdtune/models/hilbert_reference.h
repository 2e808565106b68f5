#pragma once
// The tracking benchmark of the robotic-arm paper (Section 6, Fig. 9, eq. 41-42): a 3-D Hilbert
// curve through a box inside the working volume, timed for a maximum tool speed, converted to the
// cylindrical coordinates of the control loop, and the deviation δ of a run from it.

#include "fdtune/models/cylindrical_kinematics.h"

#include <Eigen/Core>

namespace fdtune::models {

struct HilbertReferenceOptions {
  int order = 2;                              ///< bits per axis: 2^(3·order) vertices, 1..5
  Eigen::Vector3d box_min{0.20, -0.15, 0.20}; ///< tool-space box corner [x; y; z] (m)
  Eigen::Vector3d box_max{0.50, 0.15, 0.40};  ///< opposite corner (m), > box_min
  double max_speed = 0.1;                     ///< m/s, > 0 (the paper: ≈ 100 mm/s)
  double sample_time = 1e-3;                  ///< s, > 0
  double dwell = 0.5;                         ///< s at rest at the start and the end, ≥ 0
  /// Working volume the box must lie in (cylindrical shell, m).
  double r_min = 0.15, r_max = 0.55, h_min = 0.175, h_max = 0.425;
};

struct HilbertReference {
  Eigen::VectorXd time;         ///< s, T samples from 0
  Eigen::MatrixXd cartesian;    ///< T × 3, [x, y, z] (m)
  Eigen::MatrixXd cylindrical;  ///< T × 3, [r, θ, h] (m, rad, m): the control loop's y_d
  Eigen::MatrixXd vertices;     ///< V × 3, the curve's corners in traversal order (m)
  double max_speed = 0.0;       ///< largest sampled speed |Δp|/Ts (m/s)
};

/// Vertices of the 3-D Hilbert curve of `order` on the integer cube [0, 2^order − 1]^3
/// (Skilling's transpose algorithm): consecutive vertices differ by 1 in exactly one axis.
Eigen::MatrixXi hilbert_curve_3d(int order);

/// The timed reference. Each edge is traversed with the smooth profile s(t) = L(1 − cos(πt/T))/2,
/// T = πL/(2 v_max), so the speed peaks at v_max mid-edge and is zero at the corners. Throws
/// std::invalid_argument naming the option if the box leaves the working volume.
HilbertReference hilbert_reference(const HilbertReferenceOptions& options = {});

/// δ (eq. 41): Euclidean tool-space distance per sample between the measured y = [r; θ; h]
/// (T × 3) and the reference, with [x; y; z] = [r cos θ; r sin θ; h] (eq. 42).
Eigen::VectorXd tracking_deviation(const Eigen::MatrixXd& reference_cylindrical, const Eigen::MatrixXd& measured_cylindrical);

}  // namespace fdtune::models
