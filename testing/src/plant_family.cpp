// Parametric test plant family (plant_family.h).
#include "fdtune/testing/plant_family.h"

#include "fdtune/engine/discretize.h"
#include "fdtune/engine/types.h"

#include <cmath>
#include <random>

namespace fdtune::synthesis {
namespace {
constexpr double kPi = 3.14159265358979323846;
}

StateSpace plant_at(const PlantFamilyOptions& o, double sigma) {
  if (o.outputs <= 0) throw_invalid("outputs", "must be positive, got " + std::to_string(o.outputs));
  if (!(o.sample_time > 0)) throw_invalid("sample_time", "must be positive, got " + format_number(o.sample_time));
  const int n = o.outputs;
  std::mt19937 rng(o.seed);
  std::normal_distribution<double> gauss(0.0, 1.0);
  MatrixXd G0 = MatrixXd::Identity(n, n);
  for (int i = 0; i < n; ++i)
    for (int j = 0; j < n; ++j)
      if (i != j) G0(i, j) = 0.1 * gauss(rng);
  const double base_hz[3] = {25.0, 70.0, 160.0};
  const int nm = 3 * n, nx = n + 2 * nm;
  MatrixXd A = MatrixXd::Zero(nx, nx), B = MatrixXd::Zero(nx, n), C = MatrixXd::Zero(n, nx), D = MatrixXd::Zero(n, n);
  const double a = 2 * kPi * 2.0;  // low-pass corner of the static part
  A.topLeftCorner(n, n) = -a * MatrixXd::Identity(n, n);
  B.topRows(n) = a * MatrixXd::Identity(n, n);
  C.leftCols(n) = G0;
  int s = n;
  for (int out = 0; out < n; ++out)
    for (double f : base_hz) {
      const double w0 = 2 * kPi * f * (1 + 0.15 * out);
      VectorXd v = VectorXd::Unit(n, out);
      for (int i = 0; i < n; ++i) v(i) += (i == out ? 0 : 0.3 * gauss(rng));
      v.normalize();
      const double wm = w0 * (1 + 0.2 * sigma), h = 0.3;
      A(s, s + 1) = 1;
      A(s + 1, s) = -wm * wm;
      A(s + 1, s + 1) = -2 * o.damping * wm;
      B.row(s + 1) = v.transpose();
      C.col(s) = h * wm * wm * v;
      s += 2;
    }
  return discretize(StateSpace(A, B, C, D), o.sample_time);
}

FrequencyResponseSet plant_family_frf(const PlantFamilyOptions& o, const std::vector<double>& sigmas, int frequencies) {
  if (frequencies < 2) throw_invalid("frequencies", "must be >= 2, got " + std::to_string(frequencies));
  FrequencyResponseSet set;
  set.sample_time = o.sample_time;
  set.frequency_unit = FrequencyUnit::RadPerSecond;
  // Up to the Nyquist frequency: the winding of det(I + P K) (and the Nyquist check) needs the
  // whole half circle; a controller pole can otherwise slip out near z = -1 unseen.
  const double wmin = 2 * kPi * 0.5, wmax = kPi / o.sample_time;
  VectorXd om(frequencies);
  for (int k = 0; k < frequencies; ++k) {
    om(k) = wmin * std::pow(wmax / wmin, double(k) / (frequencies - 1));
    set.frequencies.push_back(om(k));
  }
  for (int i = 0; i < o.outputs; ++i) {
    set.inputs.push_back("u" + std::to_string(i + 1));
    set.outputs.push_back("y" + std::to_string(i + 1));
  }
  for (size_t p = 0; p < sigmas.size(); ++p) {
    OperatingPointResponse op;
    op.point.name = "p" + std::to_string(p);
    op.point.scheduling[o.variable] = family_value(sigmas[p]);
    op.response = frequency_response(plant_at(o, sigmas[p]), om).data;
    set.operating_points.push_back(std::move(op));
  }
  set.validate();
  return set;
}

}  // namespace fdtune::synthesis
