// Synthetic frequency-sampled synthesis instances (tests and benchmarks).
#include "fdtune/testing/synthetic.h"

#include <Eigen/SVD>

#include "fdtune/engine/types.h"

#include <cmath>
#include <random>

namespace fdtune::sdp {
namespace {
using cd = std::complex<double>;
constexpr double kPi = 3.14159265358979323846;
}  // namespace

SyntheticInstance make_synthetic_instance(const SyntheticOptions& o) {
  if (o.outputs <= 0) throw_invalid("outputs", "must be positive, got " + std::to_string(o.outputs));
  if (o.points <= 0) throw_invalid("points", "must be positive, got " + std::to_string(o.points));
  if (o.frequencies < 2) throw_invalid("frequencies", "must be >= 2, got " + std::to_string(o.frequencies));
  if (o.chain_order <= 0) throw_invalid("chain_order", "must be positive, got " + std::to_string(o.chain_order));
  if (!(o.sample_time > 0)) throw_invalid("sample_time", "must be positive, got " + format_number(o.sample_time));
  if (!o.h2 && !o.hinf) throw_invalid("h2/hinf", "at least one kind of block is needed");
  const int ny = o.outputs, nu = o.outputs, nc = o.chain_order, e = nc + 1;
  const int r = nu + ny;
  const double Ts = o.sample_time;
  std::mt19937 rng(o.seed);
  std::normal_distribution<double> gauss(0.0, 1.0);

  SyntheticInstance inst;
  // Grid and scheduling values.
  const double wmin = 2 * kPi * 0.5, wmax = 0.9 * kPi / Ts;
  inst.omega.resize(o.frequencies);
  for (int k = 0; k < o.frequencies; ++k)
    inst.omega(k) = wmin * std::pow(wmax / wmin, double(k) / (o.frequencies - 1));
  for (int p = 0; p < o.points; ++p) inst.sigma.push_back(o.points == 1 ? 0.0 : -1.0 + 2.0 * p / (o.points - 1));

  // Plant: low-pass static part + three resonances per output, frequencies shifting with σ.
  Eigen::MatrixXd G0 = Eigen::MatrixXd::Identity(ny, nu);
  for (int i = 0; i < ny; ++i)
    for (int j = 0; j < nu; ++j)
      if (i != j) G0(i, j) = 0.1 * gauss(rng);
  struct Mode {
    double w0, h;
    Eigen::VectorXd v;
  };
  std::vector<Mode> modes;
  const double base_hz[3] = {25.0, 70.0, 160.0};
  for (int out = 0; out < ny; ++out)
    for (double f : base_hz) {
      Mode md;
      md.w0 = 2 * kPi * f * (1 + 0.15 * out);
      md.h = 0.3;
      md.v = Eigen::VectorXd::Unit(ny, out);
      for (int i = 0; i < ny; ++i) md.v(i) += (i == out ? 0 : 0.3 * gauss(rng));
      md.v.normalize();
      modes.push_back(md);
    }
  auto plant = [&](double w, double sigma) {
    const cd s(0, w);
    Eigen::MatrixXcd P = G0.cast<cd>() / (1.0 + s / (2 * kPi * 2.0));
    for (const Mode& md : modes) {
      const double wm = md.w0 * (1 + 0.2 * sigma);
      const cd g = md.h * wm * wm / (s * s + 2 * 0.03 * wm * s + wm * wm);
      P += g * (md.v * md.v.transpose()).cast<cd>();
    }
    return P;
  };

  // Controller basis of eq. 28: bidiagonal chain, poles evenly spread in [0.1, 0.9], B = ones.
  Eigen::MatrixXd A = Eigen::MatrixXd::Zero(nc, nc);
  for (int i = 0; i < nc; ++i) {
    const double alpha = nc == 1 ? 0.5 : 0.1 + 0.8 * i / (nc - 1);
    A(i, i) = alpha;
    if (i + 1 < nc) A(i, i + 1) = 2 * alpha;
  }
  auto beta = [&](cd z) {  // [φ(z); 1], φ = (zI − A)^-1 1
    Eigen::VectorXcd b(e);
    const Eigen::MatrixXcd M = z * Eigen::MatrixXcd::Identity(nc, nc) - A.cast<cd>();
    b.head(nc) = M.partialPivLu().solve(Eigen::VectorXcd::Ones(nc));
    b(nc) = 1.0;
    return b;
  };
  // Orthonormalise [φ; 1] over the whole grid (Cholesky of the real Gram matrix; the first nc
  // new functions stay in span φ, so the LPV lift keeps the controller set of eq. 26).
  Eigen::MatrixXcd Ball(o.points * o.frequencies, e);
  for (int p = 0; p < o.points; ++p)
    for (int k = 0; k < o.frequencies; ++k)
      Ball.row(p * o.frequencies + k) = beta(std::exp(cd(0, inst.omega(k) * Ts))).transpose();
  const Eigen::MatrixXd gram = (Ball.adjoint() * Ball).real();
  const Eigen::LLT<Eigen::MatrixXd> llt(gram);
  const Eigen::MatrixXd R = llt.matrixU();  // gram = R^T R
  const Eigen::MatrixXd Rinv = R.inverse();
  const int d = o.lpv ? e + nc : e;

  FrequencyLmiProblem& prob = inst.problem;
  prob.nu = nu;
  prob.ny = ny;
  prob.column_params.assign(ny, d);
  const int np = num_params(prob);

  // Initial controller Kc = Xc Yc^-1 inside the parametrisation: Xc = k I, Yc = y(z) I with
  // y(z) = c φ_n(z) + 1 = (z − 1)/(z − α_n) for c = −(1 − α_n): integral action, a PI controller.
  const double kgain = 0.12;
  Eigen::VectorXd tX = Eigen::VectorXd::Zero(e), tY = Eigen::VectorXd::Zero(e);
  tX(nc) = kgain;
  tY(nc - 1) = -(1 - A(nc - 1, nc - 1));
  tY(nc) = 1.0;
  const Eigen::VectorXd wX = R * tX, wY = R * tY;  // coefficients in the orthonormal basis
  inst.initial_params = Eigen::VectorXd::Zero(np);
  for (int b = 0; b < ny; ++b) {
    const int off = b * r * d;
    for (int c = 0; c < e; ++c) {
      inst.initial_params(off + b + r * c) = wX(c);         // X row b
      inst.initial_params(off + nu + b + r * c) = wY(c);    // Y row b
    }
  }

  Eigen::MatrixXd lift = Eigen::MatrixXd::Zero(d, e);
  lift.topLeftCorner(e, e).setIdentity();
  const double wb = 2 * kPi * 20.0;
  for (int p = 0; p < o.points; ++p) {
    FrequencyLmiProblem::Point pt;
    const double sigma = inst.sigma[p];
    if (o.lpv) lift.bottomLeftCorner(nc, nc) = sigma * Eigen::MatrixXd::Identity(nc, nc);
    const Eigen::MatrixXcd Bp = Ball.middleRows(p * o.frequencies, o.frequencies) * Rinv;  // rows β'^T
    for (int b = 0; b < ny; ++b) {
      pt.basis.push_back(Bp);
      pt.lift.push_back(lift);
    }
    for (int k = 0; k < o.frequencies; ++k) {
      const double w = inst.omega(k);
      const cd z = std::exp(cd(0, w * Ts));
      const Eigen::MatrixXcd P = plant(w, sigma);
      const cd xs = (Bp.row(k) * wX.cast<cd>())(0), ys = (Bp.row(k) * wY.cast<cd>())(0);
      const Eigen::MatrixXcd Xc = xs * Eigen::MatrixXcd::Identity(nu, ny);
      const Eigen::MatrixXcd Yc = ys * Eigen::MatrixXcd::Identity(ny, ny);
      const Eigen::MatrixXcd G22 = -P;
      const Eigen::MatrixXcd Phic = Yc - G22 * Xc;
      std::vector<LmiBlock> blocks;
      if (o.h2) {
        const double dw = (k == 0 ? inst.omega(1) - inst.omega(0)
                           : k == o.frequencies - 1 ? inst.omega(k) - inst.omega(k - 1)
                                                     : inst.omega(k + 1) - inst.omega(k - 1)) * 0.5;
        const double weight = dw / (wmax - wmin) / o.points;
        const cd Wo = z / (z - 1.0);
        const Eigen::MatrixXcd G11 = Wo * Eigen::MatrixXcd::Identity(ny, ny);
        const Eigen::MatrixXcd G12 = -Wo * P;
        blocks.push_back(make_lmi_block(LmiKind::H2, G11, G12, G22, Phic, weight));
      }
      if (o.hinf) {
        const cd s(0, w);
        const cd W2 = o.hinf_gain * 0.5 * (1.0 + s / wb) / (1.0 + s / (10 * wb));
        const Eigen::MatrixXcd G11 = Eigen::MatrixXcd::Zero(ny, ny);
        const Eigen::MatrixXcd G12 = W2 * P;
        blocks.push_back(make_lmi_block(LmiKind::Hinf, G11, G12, G22, Phic));
      }
      if (o.sensitivity_weight > 0) {
        const Eigen::MatrixXcd G11 = o.sensitivity_weight * Eigen::MatrixXcd::Identity(ny, ny);
        const Eigen::MatrixXcd G12 = -o.sensitivity_weight * P;
        blocks.push_back(make_lmi_block(LmiKind::Hinf, G11, G12, G22, Phic));
      }
      if (o.scale_blocks) {
        const double phic_norm = Eigen::JacobiSVD<Eigen::MatrixXcd>(Phic).singularValues()(0);
        for (LmiBlock& blk : blocks) scale_lmi_block(blk, phic_norm);
      }
      pt.samples.push_back(std::move(blocks));
    }
    prob.points.push_back(std::move(pt));
  }

  if (o.integral_action) {
    // Y(1) = 0 for every σ: Θ^Y_b [β'(1); 0] = 0 and (LPV) Θ^Y_b [0; β'_φ(1)] = 0.
    const Eigen::VectorXd b1 = (beta(cd(1, 0)).transpose() * Rinv.cast<cd>()).real().transpose();
    std::vector<Eigen::VectorXd> vs;
    Eigen::VectorXd v1 = Eigen::VectorXd::Zero(d);
    v1.head(e) = b1;
    vs.push_back(v1);
    if (o.lpv) {
      Eigen::VectorXd v2 = Eigen::VectorXd::Zero(d);
      v2.tail(nc) = b1.head(nc);
      vs.push_back(v2);
    }
    const int neq = ny * ny * static_cast<int>(vs.size());
    prob.A_eq = Eigen::MatrixXd::Zero(neq, np);
    prob.b_eq = Eigen::VectorXd::Zero(neq);
    int row = 0;
    for (int b = 0; b < ny; ++b)
      for (int i = 0; i < ny; ++i)
        for (const Eigen::VectorXd& v : vs) {
          for (int c = 0; c < d; ++c) prob.A_eq(row, b * r * d + nu + i + r * c) = v(c);
          ++row;
        }
  }
  return inst;
}

}  // namespace fdtune::sdp
