#include "fdtune/engine/reduction.h"

#include "fdtune/engine/linalg.h"

#include <Eigen/SVD>

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>

namespace fdtune {
namespace {

struct Realization {
  MatrixXd A, B, C;
};

/// Orthogonal controllability staircase: transforms (A, B, C) by orthogonal U so that
/// Uᵀ A U = [Ac *; 0 Anc], Uᵀ B = [Bc; 0], and returns the controllable part (Ac, Bc, C U₁).
/// Ranks are decided by singular values above tol·max(‖A‖_F, ‖B‖_F).
Realization controllable_part(MatrixXd a, MatrixXd b, MatrixXd c, double tol) {
  const Eigen::Index n = a.rows();
  const double thresh = tol * std::max(a.norm(), b.norm());
  Eigen::Index start = 0, prev_start = 0, prev_size = 0;
  while (start < n) {
    const MatrixXd block = start == 0 ? b : MatrixXd(a.block(start, prev_start, n - start, prev_size));
    if (block.cols() == 0) break;
    Eigen::JacobiSVD<MatrixXd> svd(block, Eigen::ComputeFullU);
    const VectorXd& sv = svd.singularValues();
    Eigen::Index rank = 0;
    while (rank < sv.size() && sv(rank) > thresh) ++rank;
    if (rank == 0) break;
    const Eigen::Index rest = n - start;
    const MatrixXd& u = svd.matrixU();
    a.bottomRows(rest) = u.transpose() * a.bottomRows(rest);
    a.rightCols(rest) = a.rightCols(rest) * u;
    b.bottomRows(rest) = u.transpose() * b.bottomRows(rest);
    c.rightCols(rest) = c.rightCols(rest) * u;
    prev_start = start;
    prev_size = rank;
    start += rank;
  }
  return {a.topLeftCorner(start, start), b.topRows(start), c.leftCols(start)};
}

void check_margin(double margin, bool discrete) {
  if (!std::isfinite(margin) || margin < 0.0)
    throw_invalid("margin", "must be finite and ≥ 0, got " + format_number(margin));
  if (discrete && margin >= 1.0)
    throw_invalid("margin", "must be < 1 for a discrete system (|λ| ≥ 1 - margin is unstable), got " +
                                format_number(margin));
}

/// Hankel singular values (descending, length = stable order) and the SVD pieces of Loᵀ Lc.
struct SquareRootGramians {
  VectorXd hsv;
  MatrixXd lc, lo, u, v;  ///< P = Lc Lcᵀ, Q = Lo Loᵀ, Loᵀ Lc = U diag(σ) Vᵀ (thin)
};

SquareRootGramians square_root_gramians(const StateSpace& stable) {
  SquareRootGramians g;
  const Eigen::Index n = stable.states();
  g.hsv = VectorXd::Zero(n);
  if (n == 0) return g;
  const bool discrete = stable.is_discrete();
  g.lc = linalg::controllability_gramian_factor(stable.A, stable.B, discrete);
  g.lo = linalg::observability_gramian_factor(stable.A, stable.C, discrete);
  if (g.lc.cols() == 0 || g.lo.cols() == 0) return g;
  const MatrixXd h = g.lo.transpose() * g.lc;
  Eigen::JacobiSVD<MatrixXd> svd(h, Eigen::ComputeThinU | Eigen::ComputeThinV);
  const VectorXd& sv = svd.singularValues();
  g.hsv.head(sv.size()) = sv;
  g.u = svd.matrixU();
  g.v = svd.matrixV();
  return g;
}

}  // namespace

StateSpace minimal_realization(const StateSpace& sys, double tol) {
  sys.validate("sys");
  if (!std::isfinite(tol) || tol < 0.0 || tol >= 1.0)
    throw_invalid("tol", "must be in [0, 1), got " + format_number(tol));
  const Realization c = controllable_part(sys.A, sys.B, sys.C, tol);
  // Observability staircase on the dual of the controllable part.
  const Realization o = controllable_part(c.A.transpose(), c.C.transpose(), c.B.transpose(), tol);
  return StateSpace(o.A.transpose(), o.C.transpose(), o.B.transpose(), sys.D, sys.sample_time);
}

StableDecomposition stable_decomposition(const StateSpace& sys, double margin) {
  sys.validate("sys");
  const bool discrete = sys.is_discrete();
  check_margin(margin, discrete);
  const auto is_stable = [&](cd l) { return discrete ? std::abs(l) < 1.0 - margin : l.real() < -margin; };
  linalg::OrderedSchur s;
  try {
    s = linalg::ordered_schur(sys.A, is_stable);
  } catch (const std::invalid_argument& e) {
    throw_invalid("margin", std::string("a complex pole pair straddles the stability margin (") + e.what() +
                                "); margin = " + format_number(margin));
  }
  const Eigen::Index n = sys.states(), ns = s.selected, nu = n - ns;

  // [T11 T12; 0 T22] → diag(T11, T22) by [I X; 0 I] with T11 X − X T22 + T12 = 0.
  const MatrixXd t11 = s.T.topLeftCorner(ns, ns);
  const MatrixXd t12 = s.T.topRightCorner(ns, nu);
  const MatrixXd t22 = s.T.bottomRightCorner(nu, nu);
  MatrixXd x;
  try {
    x = linalg::sylvester(t11, -t22, -t12);
  } catch (const std::invalid_argument& e) {
    throw_invalid("margin", std::string("stable and unstable poles are too close to be separated (") + e.what() +
                                "); margin = " + format_number(margin));
  }
  const MatrixXd bt = s.Q.transpose() * sys.B;
  const MatrixXd ct = sys.C * s.Q;

  StableDecomposition out;
  out.stable = StateSpace(t11, bt.topRows(ns) - x * bt.bottomRows(nu), ct.leftCols(ns), sys.D, sys.sample_time);
  out.unstable = StateSpace(t22, bt.bottomRows(nu), ct.leftCols(ns) * x + ct.rightCols(nu),
                            MatrixXd::Zero(sys.outputs(), sys.inputs()), sys.sample_time);
  return out;
}

VectorXd hankel_singular_values(const StateSpace& sys, double margin) {
  return square_root_gramians(stable_decomposition(sys, margin).stable).hsv;
}

BalancedTruncationResult balanced_truncation(const StateSpace& sys, Eigen::Index order, double margin) {
  sys.validate("sys");
  check_margin(margin, sys.is_discrete());
  const Eigen::Index n = sys.states();
  if (order < 0 || order > n)
    throw_invalid("order", "must be in [0, " + std::to_string(n) + "] (the number of states), got " +
                               std::to_string(order));
  const StableDecomposition dec = stable_decomposition(sys, margin);
  const Eigen::Index nu = dec.unstable.states();
  if (order < nu)
    throw_invalid("order", std::to_string(order) + " is below the number of unstable/integrating states " +
                               std::to_string(nu) + ", which are kept unchanged; use order ≥ " + std::to_string(nu));

  const StateSpace& st = dec.stable;
  const SquareRootGramians g = square_root_gramians(st);
  BalancedTruncationResult out;
  out.hankel_singular_values = g.hsv;
  out.unstable_states = nu;

  // Keep at most the numerically nonzero HSVs: the rest are uncontrollable/unobservable states
  // whose Σ^{-1/2} scaling would be meaningless.
  const double floor = g.hsv.size() > 0 ? static_cast<double>(std::max<Eigen::Index>(st.states(), 10)) *
                                              std::numeric_limits<double>::epsilon() * g.hsv(0)
                                        : 0.0;
  Eigen::Index nonzero = 0;
  while (nonzero < g.u.cols() && g.hsv(nonzero) > floor) ++nonzero;
  const Eigen::Index r = std::min(order - nu, nonzero);
  out.error_bound = 2.0 * g.hsv.tail(g.hsv.size() - r).sum();

  MatrixXd ar(0, 0), br(0, sys.inputs()), cr(sys.outputs(), 0);
  if (r > 0) {
    const VectorXd scale = g.hsv.head(r).cwiseSqrt().cwiseInverse();
    const MatrixXd tl = scale.asDiagonal() * g.u.leftCols(r).transpose() * g.lo.transpose();  // r×ns
    const MatrixXd tr = g.lc * g.v.leftCols(r) * scale.asDiagonal();                          // ns×r
    ar = tl * st.A * tr;
    br = tl * st.B;
    cr = st.C * tr;
  }
  const Eigen::Index total = r + nu;
  MatrixXd a = MatrixXd::Zero(total, total);
  MatrixXd b(total, sys.inputs());
  MatrixXd c(sys.outputs(), total);
  a.topLeftCorner(r, r) = ar;
  a.bottomRightCorner(nu, nu) = dec.unstable.A;
  b.topRows(r) = br;
  b.bottomRows(nu) = dec.unstable.B;
  c.leftCols(r) = cr;
  c.rightCols(nu) = dec.unstable.C;
  out.reduced = StateSpace(a, b, c, sys.D, sys.sample_time);
  return out;
}

}  // namespace fdtune
