#include "fdtune/models/hilbert_reference.h"

#include "fdtune/engine/types.h"

#include <cmath>
#include <numbers>
#include <vector>

namespace fdtune::models {

Eigen::MatrixXi hilbert_curve_3d(int order) {
  if (order < 1 || order > 5) throw_invalid("order", "must be in 1..5, got " + std::to_string(order));
  const int n = 3;
  const long count = 1L << (n * order);
  Eigen::MatrixXi out(count, 3);
  for (long index = 0; index < count; ++index) {
    // Hilbert index → transposed form: bit b of coordinate i is bit (b·n + (n−1−i)) of the index.
    unsigned x[3] = {0, 0, 0};
    for (int b = 0; b < order; ++b)
      for (int i = 0; i < n; ++i)
        if (index & (1L << (b * n + (n - 1 - i)))) x[i] |= 1u << b;
    // Skilling (2004), TransposetoAxes.
    const unsigned top = 2u << (order - 1);
    unsigned t = x[n - 1] >> 1;
    for (int i = n - 1; i > 0; --i) x[i] ^= x[i - 1];
    x[0] ^= t;
    for (unsigned q = 2; q != top; q <<= 1) {
      const unsigned p = q - 1;
      for (int i = n - 1; i >= 0; --i) {
        if (x[i] & q) {
          x[0] ^= p;
        } else {
          t = (x[0] ^ x[i]) & p;
          x[0] ^= t;
          x[i] ^= t;
        }
      }
    }
    for (int i = 0; i < n; ++i) out(index, i) = static_cast<int>(x[i]);
  }
  return out;
}

HilbertReference hilbert_reference(const HilbertReferenceOptions& o) {
  for (Eigen::Index i = 0; i < 3; ++i) {
    if (!std::isfinite(o.box_min[i]) || !std::isfinite(o.box_max[i]))
      throw_invalid("box_min/box_max", "must be finite");
    if (!(o.box_max[i] > o.box_min[i]))
      throw_invalid("box_max[" + std::to_string(i) + "]", "must exceed box_min (" + format_number(o.box_min[i]) + "), got " +
                                                            format_number(o.box_max[i]));
  }
  if (!(o.max_speed > 0.0) || !std::isfinite(o.max_speed)) throw_invalid("max_speed", "must be finite and > 0 m/s, got " + format_number(o.max_speed));
  if (!(o.sample_time > 0.0) || !std::isfinite(o.sample_time)) throw_invalid("sample_time", "must be finite and > 0 s, got " + format_number(o.sample_time));
  if (!(o.dwell >= 0.0) || !std::isfinite(o.dwell)) throw_invalid("dwell", "must be finite and ≥ 0 s, got " + format_number(o.dwell));
  // The box in the shell: nearest and farthest points of the xy rectangle from the z axis.
  const double nx = std::max({o.box_min[0], 0.0, -o.box_max[0]}), ny = std::max({o.box_min[1], 0.0, -o.box_max[1]});
  const double near = std::hypot(nx, ny);
  const double far = std::hypot(std::max(std::abs(o.box_min[0]), std::abs(o.box_max[0])),
                                std::max(std::abs(o.box_min[1]), std::abs(o.box_max[1])));
  if (near < o.r_min) throw_invalid("box_min", "the box comes within " + format_number(near) + " m of the base axis (r_min " + format_number(o.r_min) + " m)");
  if (far > o.r_max) throw_invalid("box_max", "the box reaches r = " + format_number(far) + " m (r_max " + format_number(o.r_max) + " m)");
  if (o.box_min[2] < o.h_min || o.box_max[2] > o.h_max)
    throw_invalid("box_min/box_max", "z spans [" + format_number(o.box_min[2]) + ", " + format_number(o.box_max[2]) + "] m, outside h ∈ [" +
                                         format_number(o.h_min) + ", " + format_number(o.h_max) + "] m");

  const Eigen::MatrixXi cube = hilbert_curve_3d(o.order);
  const double cells = static_cast<double>((1 << o.order) - 1);
  HilbertReference ref;
  ref.vertices.resize(cube.rows(), 3);
  for (Eigen::Index v = 0; v < cube.rows(); ++v)
    for (Eigen::Index i = 0; i < 3; ++i)
      ref.vertices(v, i) = o.box_min[i] + (o.box_max[i] - o.box_min[i]) * cube(v, i) / cells;

  std::vector<Eigen::Vector3d> points;
  const Eigen::Index rest = static_cast<Eigen::Index>(std::ceil(o.dwell / o.sample_time));
  for (Eigen::Index t = 0; t < rest; ++t) points.push_back(ref.vertices.row(0).transpose());
  for (Eigen::Index v = 0; v + 1 < ref.vertices.rows(); ++v) {
    const Eigen::Vector3d a = ref.vertices.row(v).transpose(), b = ref.vertices.row(v + 1).transpose();
    const double length = (b - a).norm();
    const double duration = std::numbers::pi * length / (2.0 * o.max_speed);
    const Eigen::Index steps = static_cast<Eigen::Index>(std::ceil(duration / o.sample_time));
    const double period = steps * o.sample_time;  // ≥ duration: the peak speed stays ≤ v_max
    for (Eigen::Index k = 1; k <= steps; ++k) {
      const double s = 0.5 * (1.0 - std::cos(std::numbers::pi * k * o.sample_time / period));
      points.push_back(a + s * (b - a));
    }
  }
  for (Eigen::Index t = 0; t < rest; ++t) points.push_back(ref.vertices.row(ref.vertices.rows() - 1).transpose());

  const Eigen::Index n = static_cast<Eigen::Index>(points.size());
  ref.time.resize(n);
  ref.cartesian.resize(n, 3);
  ref.cylindrical.resize(n, 3);
  for (Eigen::Index t = 0; t < n; ++t) {
    ref.time(t) = t * o.sample_time;
    ref.cartesian.row(t) = points[static_cast<std::size_t>(t)].transpose();
    ref.cylindrical.row(t) = cartesian_to_cylindrical(points[static_cast<std::size_t>(t)]).transpose();
    if (t > 0) ref.max_speed = std::max(ref.max_speed, (points[static_cast<std::size_t>(t)] - points[static_cast<std::size_t>(t - 1)]).norm() / o.sample_time);
  }
  return ref;
}

Eigen::VectorXd tracking_deviation(const Eigen::MatrixXd& ref, const Eigen::MatrixXd& y) {
  if (ref.cols() != 3 || y.cols() != 3) throw_invalid("measured", "expected T × 3 [r, θ, h] for both reference and measurement");
  if (ref.rows() != y.rows())
    throw_invalid("measured", "expected " + std::to_string(ref.rows()) + " samples (as the reference), got " + std::to_string(y.rows()));
  Eigen::VectorXd d(ref.rows());
  for (Eigen::Index t = 0; t < ref.rows(); ++t)
    d(t) = (cylindrical_to_cartesian(ref.row(t).transpose()) - cylindrical_to_cartesian(y.row(t).transpose())).norm();
  return d;
}

}  // namespace fdtune::models
